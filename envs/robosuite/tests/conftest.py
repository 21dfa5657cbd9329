"""Shared helpers for the simulation tests: the embedded suite, one env per module, and
subprocesses for every claim that needs a fresh process (exact restore, scene determinism)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest


def run_py(code: str, *args: str, env: dict[str, str] | None = None, unset: tuple = (),
           timeout: int = 600) -> dict:
    """Run ``code`` in a fresh Python process; its last stdout line must be JSON."""
    full_env = {k: v for k, v in {**os.environ, **(env or {})}.items() if k not in unset}
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True,
                       text=True, timeout=timeout, env=full_env)
    if r.returncode != 0:
        raise AssertionError(f"subprocess failed (rc {r.returncode}):\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def embedded():
    from mail_robosuite.suites import EmbeddedSuite

    return EmbeddedSuite()


@pytest.fixture(scope="module")
def lift_env(embedded):
    env = embedded.make_env("Lift")
    yield env
    env.close()
