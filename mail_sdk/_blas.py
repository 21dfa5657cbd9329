"""Deterministic BLAS across machines (imported first by ``mail_sdk``)."""

import os


def pin_blas_kernel() -> None:
    """Pin OpenBLAS's x86 kernel before numpy loads it (``OPENBLAS_CORETYPE``; a value already
    set is kept). OpenBLAS picks kernels by CPU, and another kernel rounds robosuite's
    controller matmuls differently (~1e-20): enough to change a frozen scene's bytes and a
    rollout's digests from one machine to the next, where the benchmark promises the same
    rollout for the same scene and seed. Haswell's (AVX2 + FMA) run on every x86-64 CPU of the
    last decade; without AVX2 (and off Linux) OpenBLAS chooses as before."""
    if "OPENBLAS_CORETYPE" in os.environ:
        return
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln.split(":", 1)[1].split() for ln in f if ln.startswith("flags")), [])
    except OSError:
        return
    if "avx2" in flags and "fma" in flags:
        os.environ["OPENBLAS_CORETYPE"] = "Haswell"  # inherited by every child and worker


pin_blas_kernel()
