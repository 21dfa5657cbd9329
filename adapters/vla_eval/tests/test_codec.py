"""mail_vla_eval.codec byte for byte against the `vla-eval` package's own codec (0.8.0)."""

import numpy as np
import pytest

pytest.importorskip("vla_eval.protocol.messages",
                    reason="vla-eval is not installed: pip install --no-deps vla-eval==0.8.0")

from vla_eval.protocol import numpy_codec  # noqa: E402
from vla_eval.protocol.messages import (Message, MessageType, pack_message,  # noqa: E402
                                        unpack_message)

from mail_vla_eval import codec  # noqa: E402

RNG = np.random.default_rng(0)
PAYLOAD = {
    "images": {"agentview": RNG.integers(0, 256, (16, 16, 3), dtype=np.uint8),
               "wrist": RNG.integers(0, 256, (16, 16, 3), dtype=np.uint8)},
    "task_description": "lift the red cube",
    "state": RNG.normal(size=9),
    "flags": np.array([True, False]),
    "scalars": [np.float32(0.5), np.int64(3), np.bool_(True)],
    "chunk": RNG.normal(size=(4, 7)).astype(np.float32),
}


@pytest.fixture(params=["raw", "png", "jpeg"])
def fmt(request):
    before = numpy_codec.get_image_format()
    numpy_codec.set_image_format(request.param)  # vla-eval's module-wide sender setting
    yield request.param
    numpy_codec.set_image_format(before)


def test_pack_is_vla_evals_pack_message_byte_for_byte(fmt):
    ours = codec.pack("observation", PAYLOAD, 5, timestamp=12.5, image_format=fmt)
    theirs = pack_message(Message(type=MessageType.OBSERVATION, payload=PAYLOAD, seq=5,
                                  timestamp=12.5))
    assert ours == theirs


def test_each_side_decodes_the_other(fmt):
    theirs = unpack_message(codec.pack("action", PAYLOAD, 2, image_format=fmt))
    kind, ours, seq = codec.unpack(pack_message(Message(type=MessageType.ACTION,
                                                        payload=PAYLOAD, seq=2)))
    assert (kind, seq, theirs.type, theirs.seq) == ("action", 2, MessageType.ACTION, 2)
    for got in (ours, theirs.payload):
        np.testing.assert_array_equal(got["state"], PAYLOAD["state"])
        np.testing.assert_array_equal(got["chunk"], PAYLOAD["chunk"])
        if fmt != "jpeg":  # lossy
            np.testing.assert_array_equal(got["images"]["wrist"], PAYLOAD["images"]["wrist"])
        assert got["images"]["wrist"].shape == (16, 16, 3)


@pytest.mark.parametrize("data, match", [
    (b"\xc1", "not msgpack"),
    (codec.msgpack.packb([1, 2]), "a message is a map"),
    (codec.msgpack.packb({"type": "action", "payload": {}}), r"lacks \['seq', 'timestamp'\]"),
    (codec.msgpack.packb({"type": "nope", "payload": {}, "seq": 0, "timestamp": 0}),
     "unknown message type 'nope'"),
    (codec.msgpack.packb({"type": "action", "payload": {"a": {
        "__ndarray__": True, "data": b"", "dtype": "|O", "shape": [0]}}, "seq": 0,
        "timestamp": 0}), "refused dtype object"),
])
def test_malformed_frames_are_one_codec_error(data, match):
    with pytest.raises(codec.CodecError, match=match):
        codec.unpack(data)
