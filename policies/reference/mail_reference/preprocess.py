"""Image and instruction preprocessing shared by the policy, the trainer and the recorder.

numpy only: the demonstration recorder stores frames already downsampled with the very same
function the policy applies at run time, so training and serving see identical pixels.
"""

from __future__ import annotations

import re
import zlib

import numpy as np


def downsample(image: np.ndarray, size: int) -> np.ndarray:
    """Area-downsample an H×W×3 uint8 image to size×size×3 uint8 (integer factors only).

    Block means with round-half-up, so the result is reproducible bit for bit.

    Raises:
        ValueError: if the image is not uint8 H×W×3 or H, W are not multiples of ``size``.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"downsample: expected a uint8 HxWx3 image, got {a.dtype} {a.shape}")
    h, w, _ = a.shape
    if (h, w) == (size, size):
        return a
    if h % size or w % size:
        raise ValueError(f"downsample: image {h}x{w} is not an integer multiple of {size}x{size}")
    fh, fw = h // size, w // size
    # Strided adds of whole rows, then of whole pixels, in the narrowest exact integer type
    # (~4× faster than a reduction over a length-2 axis); integer sums: exact in any order.
    acc = np.uint16 if fh * fw * 255 < 2 ** 16 else np.uint32
    rows = a[0::fh].astype(acc)
    for i in range(1, fh):
        rows += a[i::fh]
    rows = rows.reshape(size, size, fw, 3)
    s = rows[:, :, 0].copy()
    for j in range(1, fw):
        s += rows[:, :, j]
    n = fh * fw
    s += n // 2
    s //= n
    return s.astype(np.uint8)


_WORD = re.compile(r"[a-z0-9]+")


def instruction_tokens(instruction: str, vocab: int, max_words: int = 16) -> np.ndarray:
    """Hash an instruction's words into ``vocab`` buckets (crc32: stable across processes).

    Returns an int64 array of length ``max_words``, padded with -1.
    """
    words = _WORD.findall(instruction.lower())[:max_words]
    ids = [zlib.crc32(w.encode()) % vocab for w in words]
    out = np.full(max_words, -1, dtype=np.int64)
    out[: len(ids)] = ids
    return out
