"""The byte format of an exact simulator snapshot: a JSON header plus raw little-endian arrays.

Deliberately not pickle and not ``np.savez``: pickle runs code on load, and a zip archive
stamps the current time into its bytes, so two snapshots of the same state would differ.
Here the same state always gives the same bytes, which is what lets a frozen scene be
content-hashed and two snapshots be compared with ``==``.

Layout::

    b"MAILSNAP" | u8 version | u32 header length | header JSON (sorted keys) | array bytes

The header holds ``meta`` (JSON values: step counter, RNG state, identity of the model) and
``arrays``: ``[name, dtype, shape]`` in storage order; the arrays follow back to back.
"""

from __future__ import annotations

import json
import struct
from typing import Any, Mapping

import numpy as np

from mail_sdk.errors import MailError

MAGIC = b"MAILSNAP"
VERSION = 1
_DTYPES = {"f8": np.float64, "f4": np.float32, "i8": np.int64, "i4": np.int32, "u1": np.uint8,
           "b1": np.bool_}

__all__ = ["SnapshotError", "pack", "unpack"]


class SnapshotError(MailError, ValueError):
    """The bytes are not a snapshot this version can read, or belong to another model."""


def _code(a: np.ndarray) -> str:
    code = a.dtype.str.lstrip("<>|=")
    if code not in _DTYPES:
        raise SnapshotError(f"snapshot arrays must be one of {sorted(_DTYPES)}, got {a.dtype}")
    return code


def pack(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> bytes:
    """Serialise ``meta`` (JSON-able) and named arrays into deterministic snapshot bytes."""
    names = sorted(arrays)
    parts, table = [], []
    for name in names:
        a = np.ascontiguousarray(arrays[name])
        code = _code(a)
        a = a.astype(np.dtype(code).newbyteorder("<"), copy=False)
        table.append([name, code, list(a.shape)])
        parts.append(a.tobytes())
    header = json.dumps({"meta": meta, "arrays": table}, sort_keys=True,
                        separators=(",", ":")).encode()
    return b"".join([MAGIC, struct.pack("<BI", VERSION, len(header)), header, *parts])


def unpack(blob: bytes, where: str = "snapshot") -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Inverse of :func:`pack` → (meta, arrays); arrays are read-only views of ``blob``."""
    if not isinstance(blob, (bytes, bytearray, memoryview)):
        raise SnapshotError(f"{where}: expected bytes, got {type(blob).__name__}")
    blob = bytes(blob)
    head = len(MAGIC) + 5
    if len(blob) < head or blob[: len(MAGIC)] != MAGIC:
        raise SnapshotError(f"{where}: not a MAIL snapshot (bad magic bytes)")
    version, hlen = struct.unpack("<BI", blob[len(MAGIC):head])
    if version != VERSION:
        raise SnapshotError(f"{where}: snapshot format version {version}, this SDK reads "
                            f"{VERSION}")
    try:
        header = json.loads(blob[head:head + hlen])
        arrays, off = {}, head + hlen
        for name, code, shape in header["arrays"]:
            dt = np.dtype(_DTYPES[code]).newbyteorder("<")
            n = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
            if off + n > len(blob):
                raise SnapshotError(f"{where}: truncated at array {name!r}")
            arrays[name] = np.frombuffer(blob, dtype=dt, count=n // dt.itemsize,
                                         offset=off).reshape(shape)
            off += n
    except (KeyError, ValueError, TypeError) as e:
        if isinstance(e, SnapshotError):
            raise
        raise SnapshotError(f"{where}: corrupt snapshot header ({type(e).__name__}: {e})") from e
    if off != len(blob):
        raise SnapshotError(f"{where}: {len(blob) - off} trailing bytes after the last array")
    return header["meta"], arrays
