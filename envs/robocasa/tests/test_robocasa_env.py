"""The bar, from the harness's environment: RoboCasaEnv in RoboCasa's own environment
(.venv-robocasa, made by `bash envs/robocasa/setup.sh`) passes test_robocasa_real.py against
robocasa 1.0.1 itself -- all 18 Atomic-Seen tasks construct, the 16-D state equals robosuite's
observables, the action order is the Kitchen controller's. Skipped only when .venv-robocasa is
absent."""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
VENV = ROOT / ".venv-robocasa"


@pytest.mark.slow
@pytest.mark.skipif(not (VENV / "bin/python").exists(),
                    reason=f"no {VENV.name}: run `bash envs/robocasa/setup.sh` to build the "
                           "RoboCasa environment these tests use")
def test_in_process_tests_pass_inside_the_robocasa_environment():
    r = subprocess.run([str(VENV / "bin/python"), "-m", "pytest", "-q", "-p",
                        "no:cacheprovider", str(Path(__file__).with_name("test_robocasa_real.py"))],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    tail = r.stdout[-3000:] + r.stderr[-2000:]
    assert r.returncode == 0, tail
    assert re.search(r"\d+ passed", r.stdout) and "skipped" not in r.stdout, tail
