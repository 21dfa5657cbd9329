"""GR00T serializers against independently built byte strings; no pickle without opt-in."""

import io
import json
import os

import msgpack
import numpy as np
import pytest

from mail_groot.codec import (CodecError, ModalityConfig, MsgpackSerializer, PickleWarning,
                              TorchSerializer, make_serializer)


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def test_request_bytes_match_an_independent_construction():
    video = np.random.default_rng(0).integers(0, 256, (1, 1, 4, 5, 3), dtype=np.uint8)
    state = np.linspace(0, 1, 9, dtype=np.float32).reshape(1, 1, 9)
    request = {"endpoint": "get_action",
               "data": {"observation": {"video.wrist": video, "state.proprio": state,
                                        "task": ["stack"]}, "options": None},
               "api_token": "t"}
    expected = msgpack.packb({
        "endpoint": "get_action",
        "data": {"observation": {
            "video.wrist": {"__ndarray_class__": True, "as_npy": npy(video)},
            "state.proprio": {"__ndarray_class__": True, "as_npy": npy(state)},
            "task": ["stack"]}, "options": None},
        "api_token": "t"})
    assert MsgpackSerializer().to_bytes(request) == expected
    assert npy(video)[:6] == b"\x93NUMPY"  # the .npy format, header and raw data


def test_arrays_round_trip_with_dtype_and_shape():
    s = MsgpackSerializer()
    msg = {"a32": np.arange(6, dtype=np.float32).reshape(2, 3), "a64": np.array([0.1, 0.2]),
           "img": np.zeros((1, 1, 8, 8, 3), np.uint8), "flag": np.array([[True]]),
           "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3))}
    out = s.from_bytes(s.to_bytes(msg))
    for k, v in msg.items():
        assert out[k].dtype == v.dtype and out[k].shape == v.shape, k
        np.testing.assert_array_equal(out[k], v)
    # a reply built independently (as an upstream server would) decodes to the same arrays
    theirs = msgpack.packb({"action.x": {"__ndarray_class__": True, "as_npy": npy(msg["a32"])}})
    np.testing.assert_array_equal(s.from_bytes(theirs)["action.x"], msg["a32"])


def test_modality_config_in_both_upstream_forms():
    body = {"delta_indices": [0], "modality_keys": ["robot0_eye_in_hand"]}
    n15 = msgpack.packb({"video": {"__ModalityConfig_class__": True, "as_json": json.dumps(body)}})
    n16 = msgpack.packb({"video": {"__ModalityConfig_class__": True,
                                   "as_json": {**body, "sin_cos_embedding_keys": None}}})
    s = MsgpackSerializer()
    for raw in (n15, n16):
        cfg = s.from_bytes(raw)["video"]
        assert isinstance(cfg, ModalityConfig)
        assert cfg.delta_indices == [0] and cfg.modality_keys == ["robot0_eye_in_hand"]
    # and what we send decodes upstream-style (json.loads of the N1.5 string)
    ours = msgpack.unpackb(MsgpackSerializer("n1.5").to_bytes({"v": ModalityConfig(**body)}))
    assert json.loads(ours["v"]["as_json"]) == body
    ours16 = msgpack.unpackb(MsgpackSerializer().to_bytes({"v": ModalityConfig(**body)}))
    assert ours16["v"] == {"__ModalityConfig_class__": True, "as_json": body}


class _Exploit:
    """Unpickling this writes a file: proof that a decoder did (or did not) unpickle."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_object_array_in_npy_is_refused_not_unpickled(tmp_path):
    marker = tmp_path / "pwned"
    evil = np.array([_Exploit(str(marker))], dtype=object)
    buf = io.BytesIO()
    np.save(buf, evil, allow_pickle=True)  # what a malicious server could send
    raw = msgpack.packb({"action.x": {"__ndarray_class__": True, "as_npy": buf.getvalue()}})
    with pytest.raises(CodecError, match="not a plain .npy array.*allow_pickle"):
        MsgpackSerializer().from_bytes(raw)
    assert not marker.exists()


def test_object_array_in_msgpack_numpy_is_refused_not_unpickled(tmp_path):
    import pickle
    marker = tmp_path / "pwned"
    # msgpack-numpy writes object arrays as kind b"O" + pickle bytes (and reads them back so)
    evil = {b"nd": True, b"type": "|O", b"kind": b"O", b"shape": [1],
            b"data": pickle.dumps(np.array([_Exploit(str(marker))], dtype=object))}
    with pytest.raises(CodecError, match="kind b'O'.*refused"):
        MsgpackSerializer("n1.6-msgpack-numpy").from_bytes(msgpack.packb({"action.x": evil}))
    disguised = {**evil, b"kind": b"", b"type": "|O"}
    with pytest.raises(CodecError, match="not object"):
        MsgpackSerializer().from_bytes(msgpack.packb({"action.x": disguised}))
    assert not marker.exists()


def test_torch_pickle_reply_is_refused_by_msgpack_decoder(tmp_path):
    import torch
    marker = tmp_path / "pwned"
    buf = io.BytesIO()
    torch.save({"action.x": _Exploit(str(marker))}, buf)
    with pytest.raises(CodecError, match="not a msgpack message"):
        MsgpackSerializer().from_bytes(buf.getvalue())
    assert not marker.exists()


def test_torch_serializer_requires_explicit_opt_in(tmp_path):
    with pytest.raises(ValueError, match="unpickles bytes from the network.*allow_pickle: true"):
        TorchSerializer()
    with pytest.raises(ValueError, match="allow_pickle"):
        make_serializer("torch")
    with pytest.warns(PickleWarning, match="only talk to peers you trust"):
        t = TorchSerializer(allow_pickle=True)
    msg = {"endpoint": "get_action", "data": {"state.x": np.arange(3.0)}}
    out = t.from_bytes(t.to_bytes(msg))
    np.testing.assert_array_equal(out["data"]["state.x"], np.arange(3.0))
    # with the opt-in the pickle really is executed: the reason it is opt-in
    marker = tmp_path / "ran"
    t.from_bytes(t.to_bytes({"x": _Exploit(str(marker))}))
    assert marker.exists()
    os.remove(marker)


@pytest.mark.parametrize("raw, match", [
    (b"\xc1\xc1", "not a msgpack message"),
    (msgpack.packb({"__ndarray_class__": True, "as_npy": "text"}), "without as_npy bytes"),
    (msgpack.packb({"__ndarray_class__": True, "as_npy": b"\x93NUMPYbroken"}),
     "not a plain .npy array"),
    (msgpack.packb({"__ModalityConfig_class__": True, "as_json": "{not json"}),
     "malformed ModalityConfig"),
    (msgpack.packb({b"nd": True, b"type": "<f4", b"kind": b"", b"shape": [4], b"data": b"x"}),
     "needs 16 bytes, got 1"),
    (msgpack.packb({b"nd": True, b"type": "<f4", b"kind": b""}), "malformed msgpack-numpy"),
])
def test_malformed_messages(raw, match):
    with pytest.raises(CodecError, match=match):
        MsgpackSerializer().from_bytes(raw)
