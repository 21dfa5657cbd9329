"""OpenBLAS's kernel is pinned before numpy loads (mail_sdk/_blas.py): frozen scenes and rollout
digests must not depend on which kernel OpenBLAS would pick for the CPU at hand."""

import os
import subprocess
import sys

import pytest

from mail_sdk._blas import cpu_flags

AVX2 = {"avx2", "fma"} <= cpu_flags()


def load_numpy(**env: str) -> tuple[str, str]:
    """(OPENBLAS_CORETYPE seen by the process, the kernel OpenBLAS reports loading)."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS_")}
    r = subprocess.run([sys.executable, "-c", "import os, mail_sdk, numpy; "
                        "print(os.environ.get('OPENBLAS_CORETYPE'))"],
                       env={**base, "OPENBLAS_VERBOSE": "2", **env}, capture_output=True,
                       text=True, check=True)
    core = next((ln.split(":", 1)[1].strip() for ln in r.stdout.splitlines() + r.stderr.splitlines()
                 if ln.startswith("Core:")), "")
    return r.stdout.strip().splitlines()[-1], core


@pytest.mark.skipif(not AVX2, reason="the pin applies to x86-64 CPUs with AVX2 and FMA")
def test_importing_the_sdk_pins_the_haswell_kernel_before_numpy_loads():
    assert load_numpy() == ("Haswell", "Haswell")


def test_a_kernel_the_user_chose_is_kept():
    seen, core = load_numpy(OPENBLAS_CORETYPE="Prescott")
    assert seen == "Prescott" and core in ("Prescott", "")  # "" where numpy has no OpenBLAS
