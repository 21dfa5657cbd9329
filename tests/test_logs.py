"""Library chatter goes to the run's log, not over the progress bar (issue 20): a real
robosuite import in a fresh process, with and without MAIL_SDK_LOG."""

import os
import subprocess
import sys

import pytest

pytest.importorskip("robosuite")

CODE = ("import mail_sdk, robosuite, logging; "
        "logging.getLogger('robosuite_logs').error('a real error stays visible')")


def _run(env_extra):
    env = {k: v for k, v in os.environ.items() if k != "MAIL_SDK_LOG"}
    env.update(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **env_extra)
    return subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True,
                          env=env, timeout=300)


def test_robosuite_warnings_go_to_the_log_and_errors_stay_visible(tmp_path):
    log = tmp_path / "runs" / "demo.log"
    log.parent.mkdir()
    p = _run({"MAIL_SDK_LOG": str(log)})
    assert p.returncode == 0, p.stderr
    assert "No private macro file" not in p.stderr and "robosuite_models" not in p.stderr
    assert "a real error stays visible" in p.stderr
    text = log.read_text()
    assert "[robosuite_logs WARNING] No private macro file found!" in text
    assert "Could not import robosuite_models" in text and "mink" in text
    assert "a real error stays visible" in text  # and kept in the log too


def test_without_the_variable_robosuite_prints_as_usual():
    p = _run({})
    assert "No private macro file found!" in p.stderr  # what the CLI spares the reader


def test_route_library_logs_is_inherited_by_child_processes(tmp_path):
    # What `mail run` does: route in the driver, then spawned workers import robosuite.
    log = tmp_path / "r" / "x.log"
    parent = ("import os, subprocess, sys; from mail_sdk.logs import route_library_logs\n"
              f"with route_library_logs({str(log)!r}):\n"
              f"    subprocess.run([sys.executable, '-c', {CODE!r}], check=True)\n"
              "assert 'MAIL_SDK_LOG' not in os.environ  # the process is as it was\n")
    env = {k: v for k, v in os.environ.items() if k != "MAIL_SDK_LOG"}
    p = subprocess.run([sys.executable, "-c", parent], capture_output=True, text=True, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "No private macro file" not in p.stderr and "No private macro" in log.read_text()
