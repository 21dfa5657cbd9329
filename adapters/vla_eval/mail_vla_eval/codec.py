"""vla-eval's wire format (``vla_eval/protocol/{messages,numpy_codec,image_codec}.py``, 0.8.0).

A message is one binary websocket frame: a msgpack map (``use_bin_type``) with ``type``
(``hello``, ``observation``, ``action``, ``episode_start``, ``episode_end``, ``error``),
``payload`` (a map), ``seq`` (int) and ``timestamp`` (float seconds). Inside a payload:

- an array is ``{"__ndarray__": True, "data": raw C-order bytes, "dtype": dtype.str,
  "shape": [...]}``; dtype kinds other than bool / int / uint / float are refused;
- an H×W×C uint8 image (C in 1, 3, 4) is ``{"__image__": True, "format": "png" | "jpeg",
  "data": bytes, "shape": [...]}``, or with the sender's format ``raw`` a plain array as
  above (vla-eval's default is PNG); a receiver also decodes ``{"__image__": True,
  "format": "raw", "data", "dtype", "shape"}``;
- numpy scalars travel as plain numbers / booleans.

Tested byte for byte against the ``vla-eval`` package (tests/test_codec.py).
"""

from __future__ import annotations

import io
import time
from typing import Any, Literal

import msgpack
import numpy as np

from mail_sdk import MailError

__all__ = ["CodecError", "PROTOCOL_VERSION", "TYPES", "pack", "unpack"]

PROTOCOL_VERSION = 1
TYPES = ("hello", "observation", "action", "episode_start", "episode_end", "error")
ImageFormat = Literal["raw", "png", "jpeg"]


class CodecError(MailError, ValueError):
    """A frame that is not a vla-eval message."""


def _encoder(image_format: ImageFormat):
    def default(obj: Any) -> Any:
        if isinstance(obj, np.ndarray):
            if obj.dtype.kind not in "biuf":
                raise CodecError(f"cannot send a {obj.dtype} array (bool/int/uint/float only)")
            obj = np.ascontiguousarray(obj)
            if (image_format != "raw" and obj.ndim == 3 and obj.dtype == np.uint8
                    and obj.shape[2] in (1, 3, 4)):
                return _image(obj, image_format)
            return {"__ndarray__": True, "data": obj.tobytes(), "dtype": obj.dtype.str,
                    "shape": list(obj.shape)}
        if isinstance(obj, np.bool_):
            return bool(obj)
        if isinstance(obj, np.generic):
            return obj.item()
        raise CodecError(f"cannot send a {type(obj).__name__}")
    return default


def _image(img: np.ndarray, fmt: ImageFormat) -> dict:
    from PIL import Image

    buf = io.BytesIO()
    if fmt == "jpeg":
        Image.fromarray(img).save(buf, format="JPEG", quality=95)
    else:
        Image.fromarray(img).save(buf, format="PNG")
    return {"__image__": True, "format": fmt, "data": buf.getvalue(), "shape": list(img.shape)}


def _decode(obj: dict) -> Any:
    if "__image__" in obj:
        if obj.get("format") == "raw":
            return _array(obj)
        from PIL import Image

        try:
            return np.array(Image.open(io.BytesIO(obj["data"])))
        except Exception as e:  # noqa: BLE001
            raise CodecError(f"undecodable {obj.get('format')!r} image: {e}") from None
    if "__ndarray__" in obj:
        return _array(obj)
    return obj


def _array(obj: dict) -> np.ndarray:
    try:
        dtype = np.dtype(obj["dtype"])
        if dtype.kind not in "biuf":
            raise CodecError(f"refused dtype {dtype} (bool/int/uint/float only)")
        return np.frombuffer(obj["data"], dtype=dtype).reshape(obj["shape"]).copy()
    except CodecError:
        raise
    except Exception as e:  # noqa: BLE001
        raise CodecError(f"malformed array: {type(e).__name__}: {e}") from None


def pack(type_: str, payload: dict, seq: int, *, timestamp: float | None = None,
         image_format: ImageFormat = "png") -> bytes:
    """One message as vla-eval's ``pack_message`` writes it."""
    if type_ not in TYPES:
        raise CodecError(f"unknown message type {type_!r}; types are {list(TYPES)}")
    raw = {"type": type_, "payload": payload, "seq": seq,
           "timestamp": time.time() if timestamp is None else timestamp}
    return msgpack.packb(raw, default=_encoder(image_format), use_bin_type=True)


def unpack(data: bytes) -> tuple[str, dict, int]:
    """``(type, payload, seq)`` of a message; ``CodecError`` naming what is wrong."""
    if not isinstance(data, (bytes, bytearray)):
        raise CodecError(f"expected a binary frame, got {type(data).__name__}")
    try:
        raw = msgpack.unpackb(data, object_hook=_decode, raw=False)
    except CodecError:
        raise
    except Exception as e:  # noqa: BLE001
        raise CodecError(f"not msgpack ({len(data)} bytes): {e}") from None
    if not isinstance(raw, dict):
        raise CodecError(f"a message is a map, got {type(raw).__name__}")
    missing = [k for k in ("type", "payload", "seq", "timestamp") if k not in raw]
    if missing:
        raise CodecError(f"message lacks {missing} (keys: {sorted(map(str, raw))})")
    if raw["type"] not in TYPES:
        raise CodecError(f"unknown message type {raw['type']!r}")
    if not isinstance(raw["payload"], dict):
        raise CodecError(f"payload must be a map, got {type(raw['payload']).__name__}")
    return raw["type"], raw["payload"], raw["seq"]
