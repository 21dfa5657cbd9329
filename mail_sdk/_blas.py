"""Deterministic BLAS across machines (imported first by ``mail_sdk``)."""

import os
import sys


def cpu_flags() -> set[str]:
    """The CPU's feature flags from /proc/cpuinfo (empty off Linux)."""
    try:
        with open("/proc/cpuinfo") as f:
            return set(next((ln.split(":", 1)[1].split() for ln in f if ln.startswith("flags")),
                            []))
    except OSError:
        return set()


def pin_blas_kernel() -> None:
    """Pin OpenBLAS's x86 kernel before numpy loads it (``OPENBLAS_CORETYPE``; a value already
    set is kept). OpenBLAS picks kernels by CPU, and another kernel rounds robosuite's
    controller matmuls differently (~1e-20): enough to change a frozen scene's bytes and a
    rollout's digests from one machine to the next, where the benchmark promises the same
    rollout for the same scene and seed. Haswell's (AVX2 + FMA) run on every x86-64 CPU of the
    last decade; without AVX2 (and off Linux) OpenBLAS chooses as before."""
    if "OPENBLAS_CORETYPE" in os.environ or not {"avx2", "fma"} <= cpu_flags():
        return
    os.environ["OPENBLAS_CORETYPE"] = "Haswell"  # inherited by every child and worker
    if "numpy" in sys.modules:  # too late for this process: say so rather than differ silently
        import warnings

        warnings.warn("numpy was imported before mail_sdk, so this process keeps the BLAS "
                      "kernel OpenBLAS chose for this CPU and its rollouts may differ from other "
                      "machines' at ~1e-20; import mail_sdk first or export "
                      "OPENBLAS_CORETYPE=Haswell (docs/concepts.md, 'Across machines')",
                      stacklevel=3)


pin_blas_kernel()
