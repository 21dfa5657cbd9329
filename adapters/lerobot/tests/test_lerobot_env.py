"""The bar, from the harness's environment: a LeRobot policy in its own environment
(.venv-lerobot, made by `bash adapters/lerobot/setup.sh`) behind `mail serve`, reached over
openpi's protocol, passes `mail check policy` and runs the Lift task of the embedded suite
with examples/arms/lerobot-act.yaml. Skipped only when .venv-lerobot is absent."""

import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mail_sdk import PluginError, make_policy
from mail_sdk.check import check_policy

ROOT = Path(__file__).resolve().parents[3]
VENV = ROOT / ".venv-lerobot"
ACT = ROOT / "examples/lerobot/act-tiny.yaml"
ARMS = ROOT / "examples/arms/lerobot-act.yaml"

needs_venv = pytest.mark.skipif(
    not (VENV / "bin/python").exists(),
    reason=f"no {VENV.name}: run `bash adapters/lerobot/setup.sh` to build the LeRobot "
           "environment these tests use")


@pytest.mark.slow
@needs_venv
def test_in_process_tests_pass_inside_the_lerobot_environment():
    r = subprocess.run([str(VENV / "bin/python"), "-m", "pytest", "-q", "-p",
                        "no:cacheprovider", str(Path(__file__).with_name("test_policy.py"))],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    tail = r.stdout[-3000:] + r.stderr[-2000:]
    assert r.returncode == 0, tail
    assert re.search(r"\d+ passed", r.stdout) and "skipped" not in r.stdout, tail


@pytest.fixture(scope="module")
def server():
    """`mail serve lerobot --protocol openpi` started with .venv-lerobot's interpreter."""
    proc = subprocess.Popen(
        [str(VENV / "bin/mail"), "serve", "lerobot", "--protocol", "openpi", "--port", "0",
         "--sessions", "1", "--config", str(ACT)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline, line = time.monotonic() + 180, ""
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("serving ") or not line and proc.poll() is not None:
            break
    m = re.search(r":(\d+)$", line.strip())
    if m is None:
        proc.kill()
        pytest.fail(f"mail serve lerobot did not start: {line!r}\n{proc.stdout.read()}")
    yield int(m.group(1))
    proc.terminate()
    proc.wait(timeout=30)


@pytest.mark.slow
@needs_venv
def test_served_lerobot_act_passes_mail_check_policy(server):
    p = make_policy("openpi", port=server)  # preset auto: spec from the server
    try:
        assert [c.name for c in p.spec.cameras] == ["robot0_eye_in_hand", "agentview",
                                                    "sideview"]
        assert (p.spec.horizon, p.spec.action_dim, p.spec.supports_masks) == (16, 7, False)
        assert p.spec.weights.startswith("random-init:")
        results = check_policy(p)
    finally:
        p.close()
    assert all(r.ok for r in results), [(r.name, r.message) for r in results if not r.ok]


@pytest.mark.slow
@needs_venv
def test_lift_runs_with_the_example_arms_file(server, tmp_path):
    arms = yaml.safe_load(ARMS.read_text())
    arms["arms"][0]["policy"]["config"]["port"] = server  # the example's port, chosen free
    path = tmp_path / "arms.yaml"
    path.write_text(yaml.safe_dump(arms))
    r = subprocess.run([sys.executable, "-m", "mail_sdk.cli", "run", str(path), "--tasks",
                        "Lift", "--scenes", "1", "--workers", "1", "--store",
                        str(tmp_path / "run.sqlite")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "arm 'lerobot-act'" in out and "1 rollouts run" in out, out[-3000:]
    assert "errored" not in out, out[-3000:]


def test_without_lerobot_here_the_policy_says_where_it_lives(manager):
    pytest.importorskip("mail_lerobot", reason="mail-lerobot is not installed here")
    if importlib.util.find_spec("lerobot") is not None:
        pytest.skip("lerobot is importable here")
    with pytest.raises(PluginError, match=r"lerobot cannot be imported in this environment .*"
                       r"bash adapters/lerobot/setup.sh.*mail serve lerobot --protocol openpi"):
        make_policy("lerobot", **yaml.safe_load(ACT.read_text()))
