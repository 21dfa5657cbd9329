"""Isaac-GR00T's wire formats: the msgpack serializer (three revisions), and the legacy
pickle one (opt-in).

msgpack, as Isaac-GR00T has written it over time (maps with *str* keys throughout):

* ``n1.5`` (``gr00t/eval/service.py``) and ``n1.6-npy`` (the first
  ``gr00t/policy/server_client.py``): an array is
  ``{"__ndarray_class__": True, "as_npy": <np.save(allow_pickle=False) bytes>}``; a
  ModalityConfig is ``{"__ModalityConfig_class__": True, "as_json": …}``, ``as_json``
  being a JSON string under N1.5 (pydantic ``model_dump_json``) and a map under N1.6
  (the dataclass' fields).
* ``n1.6-msgpack-numpy`` (the later ``server_client.py``): arrays as msgpack-numpy writes
  them, ``{b"nd": True, b"type": dtype.str, b"kind": b"", b"shape": […], b"data": <raw>}``
  (numpy scalars ``{b"nd": False, b"type", b"data"}``), configs tagged
  ``{"__ModalityConfig__": True, "as_json": <map>}``.

The decoder reads all three, whichever revision it was built for, and records which it
saw (:attr:`MsgpackSerializer.seen`), so a client learns the server's revision from its
replies and a server answers each client in the client's own form. Nothing is ever
unpickled: an object array (``as_npy`` or msgpack-numpy kind ``O``) is refused.

Legacy (early N1.5 ``TorchSerializer``): ``torch.save`` / ``torch.load(weights_only=False)``
of the whole message — unpickling bytes from the network can run arbitrary code, so it
exists only behind an explicit ``allow_pickle=True`` and warns every time it is built.
Written from the format, not from GR00T's code; ``tests/golden`` holds bytes written by
GR00T's own serializers.
"""

from __future__ import annotations

import io
import json
import math
import warnings
from typing import Any, Literal

import msgpack
import numpy as np
from pydantic import BaseModel, ConfigDict

__all__ = ["NDARRAY_TAG", "MODALITY_TAG", "MODALITY_TAG_MNP", "REVISIONS", "Revision",
           "ModalityConfig", "CodecError", "PickleWarning", "MsgpackSerializer",
           "TorchSerializer", "make_serializer"]

NDARRAY_TAG = "__ndarray_class__"
MODALITY_TAG = "__ModalityConfig_class__"
MODALITY_TAG_MNP = "__ModalityConfig__"
Revision = Literal["n1.5", "n1.6-npy", "n1.6-msgpack-numpy"]
REVISIONS: tuple[str, ...] = ("n1.5", "n1.6-npy", "n1.6-msgpack-numpy")
_MNP = (b"nd", b"type", b"kind", b"shape", b"data")


class CodecError(ValueError):
    """Bytes that are not a valid GR00T message."""


class PickleWarning(UserWarning):
    """The pickle-based serializer is in use: only talk to servers you trust."""


class ModalityConfig(BaseModel):
    """GR00T's per-modality sampling config (what ``get_modality_config`` returns).

    ``delta_indices``: time offsets sampled (len = T of (B, T, …) inputs, or the action
    horizon); ``modality_keys``: the keys of that modality. Other fields (N1.6:
    ``sin_cos_embedding_keys``, ``action_configs`` …) are kept as given.
    """

    model_config = ConfigDict(frozen=True, extra="allow")

    delta_indices: list[int]
    modality_keys: list[str]


class MsgpackSerializer:
    """GR00T's ``MsgSerializer`` in one of its revisions (how this end *writes*).

    Args:
        revision: the form written; every form is read.
        both_tags: tag ModalityConfigs for both N1.6 revisions at once (a map under
            ``__ModalityConfig_class__`` and ``__ModalityConfig__``), so one reply serves
            either N1.6 client; not for N1.5 (its clients want a JSON string).
    """

    name = "msgpack"

    def __init__(self, revision: Revision = "n1.6-npy", *, both_tags: bool = False) -> None:
        if revision not in REVISIONS:
            raise ValueError(f"unknown GR00T wire revision {revision!r}; use one of {REVISIONS}")
        self.revision = revision
        self.both_tags = both_tags and revision != "n1.5"
        self.seen: set[str] = set()
        """What the last decoded message used: ``npy`` / ``msgpack-numpy`` arrays,
        ``modality-json`` (N1.5 config strings), ``modality-map``, ``modality-mnp-tag``."""

    def _encode(self, obj: Any) -> Any:
        mnp = self.revision == "n1.6-msgpack-numpy"
        if isinstance(obj, ModalityConfig):
            body = obj.model_dump()
            if self.revision == "n1.5":  # pydantic's model_dump_json: compact separators
                return {MODALITY_TAG: True, "as_json": json.dumps(body, separators=(",", ":"))}
            if self.both_tags:
                return {MODALITY_TAG: True, MODALITY_TAG_MNP: True, "as_json": body}
            return {MODALITY_TAG_MNP if mnp else MODALITY_TAG: True, "as_json": body}
        if isinstance(obj, np.ndarray):
            _check_plain(obj.dtype)
            if mnp:
                return dict(zip(_MNP, (True, obj.dtype.str, b"", obj.shape,
                                       np.ascontiguousarray(obj).tobytes())))
            buf = io.BytesIO()
            np.save(buf, obj, allow_pickle=False)
            return {NDARRAY_TAG: True, "as_npy": buf.getvalue()}
        if isinstance(obj, (np.bool_, np.number)) and mnp:
            return {b"nd": False, b"type": obj.dtype.str, b"data": obj.tobytes()}
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"cannot serialize {type(obj).__name__} in a GR00T message")

    def _decode(self, obj: Any) -> Any:
        if not isinstance(obj, dict):
            return obj
        if MODALITY_TAG in obj or MODALITY_TAG_MNP in obj:
            body = obj.get("as_json", obj.get(b"as_json"))
            self.seen.add("modality-mnp-tag" if MODALITY_TAG not in obj else
                          "modality-json" if isinstance(body, (str, bytes)) else "modality-map")
            try:
                body = json.loads(body) if isinstance(body, (str, bytes)) else body
                return ModalityConfig.model_validate(body)
            except Exception as e:  # noqa: BLE001
                raise CodecError(f"malformed ModalityConfig: {type(e).__name__}: {e}") from None
        if NDARRAY_TAG in obj:
            self.seen.add("npy")
            data = obj.get("as_npy")
            if not isinstance(data, (bytes, bytearray)):
                raise CodecError(f"{NDARRAY_TAG} map without as_npy bytes "
                                 f"(got {type(data).__name__})")
            try:
                return np.load(io.BytesIO(data), allow_pickle=False)
            except Exception as e:  # noqa: BLE001 — object arrays land here, unpickled never
                raise CodecError(f"as_npy is not a plain .npy array: {type(e).__name__}: "
                                 f"{e}") from None
        if b"nd" in obj:
            self.seen.add("msgpack-numpy")
            return _mnp_array(obj)
        return obj

    def to_bytes(self, data: Any) -> bytes:
        return msgpack.packb(data, default=self._encode)

    def from_bytes(self, data: bytes) -> Any:
        self.seen = set()
        try:
            return msgpack.unpackb(data, object_hook=self._decode)
        except CodecError:
            raise
        except Exception as e:  # noqa: BLE001 — msgpack raises several unrelated types
            raise CodecError(f"not a msgpack message ({type(e).__name__}: {e})") from None


def _check_plain(dt: np.dtype) -> np.dtype:
    if dt.kind in "OVc" or dt.hasobject:
        raise CodecError(f"GR00T arrays here carry plain numbers, bools or strings, not {dt} "
                         f"(kind {dt.kind!r}); msgpack-numpy would pickle it")
    return dt


def _mnp_array(obj: dict) -> Any:
    """A msgpack-numpy array or scalar map, read without pickle."""
    try:
        if obj.get(b"kind", b"") not in (b"", ""):
            raise CodecError(f"msgpack-numpy array of kind {obj[b'kind']!r} (pickled object "
                             "or structured dtype) refused")
        spec = obj[b"type"]
        dt = _check_plain(np.dtype(spec.decode() if isinstance(spec, bytes) else spec))
        data = obj[b"data"]
        if obj[b"nd"] is not True:
            return np.frombuffer(data, dtype=dt)[0]
        shape = tuple(int(s) for s in obj[b"shape"])
        if len(data) != math.prod(shape) * dt.itemsize:
            raise CodecError(f"msgpack-numpy array of shape {shape} and dtype {dt} needs "
                             f"{math.prod(shape) * dt.itemsize} bytes, got {len(data)}")
        return np.ndarray(buffer=data, dtype=dt, shape=shape)
    except CodecError:
        raise
    except Exception as e:  # noqa: BLE001
        raise CodecError(f"malformed msgpack-numpy array map: {type(e).__name__}: {e}") from None


class TorchSerializer:
    """The legacy ``torch.save`` / ``torch.load(weights_only=False)`` format. Unsafe.

    Args:
        allow_pickle: must be True: this format unpickles whatever the peer sends.
    """

    name = "torch"
    seen: frozenset[str] = frozenset()  # one format only: nothing to learn from a reply

    def __init__(self, *, allow_pickle: bool = False) -> None:
        if not allow_pickle:
            raise ValueError("the 'torch' serializer unpickles bytes from the network (arbitrary "
                             "code execution by the peer); set allow_pickle: true only for a "
                             "server you trust, or use serializer: msgpack")
        warnings.warn("GR00T 'torch' serializer in use: pickle from the network is "
                      "deserialized; only talk to peers you trust", PickleWarning, stacklevel=3)
        import torch  # the format needs torch on both ends

        self._torch = torch

    def to_bytes(self, data: Any) -> bytes:
        buf = io.BytesIO()
        self._torch.save(data, buf)
        return buf.getvalue()

    def from_bytes(self, data: bytes) -> Any:
        try:
            return self._torch.load(io.BytesIO(data), weights_only=False)
        except Exception as e:  # noqa: BLE001
            raise CodecError(f"not a torch.save message ({type(e).__name__}: {e})") from None


def make_serializer(name: str, *, allow_pickle: bool = False, revision: Revision = "n1.6-npy",
                    both_tags: bool = False):
    if name == "msgpack":
        return MsgpackSerializer(revision, both_tags=both_tags)
    if name == "torch":
        return TorchSerializer(allow_pickle=allow_pickle)
    raise ValueError(f"unknown GR00T serializer {name!r}; use 'msgpack' or 'torch'")
