"""``mail scenes``: list, verify (and refuse a tampered store by file name), build."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from mail_robosuite.scenes import SceneStore


def mail(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mail_sdk.cli", "scenes", *args],
                          capture_output=True, text=True, timeout=600)


def test_list_shows_tasks_horizons_and_cameras():
    r = mail("list", "embedded")
    assert r.returncode == 0, r.stderr
    assert "25 bench + 100 train scenes/task" in r.stdout
    assert "PickPlaceCan" in r.stdout and "frontview=third_person" in r.stdout
    assert "robot0_eye_in_hand=wrist" in r.stdout


def test_verify_the_shipped_store():
    r = mail("verify", "embedded")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "embedded: all 500 scenes verified" in r.stdout


def test_verify_names_the_tampered_file(tmp_path):
    shutil.copytree(SceneStore.packaged_root("embedded"), tmp_path / "embedded")
    victim = tmp_path / "embedded" / "Door" / "bench.bin.gz"
    raw = bytearray(victim.read_bytes())
    raw[100] ^= 1
    victim.write_bytes(bytes(raw))
    r = mail("verify", "embedded", "--scenes-dir", str(tmp_path))
    assert r.returncode == 1
    assert f"FAIL {victim}: content hash" in r.stdout and "refusing to run" in r.stdout


def test_unknown_suite_lists_the_valid_ones():
    r = mail("verify", "embeded")
    assert r.returncode == 2
    assert "Did you mean 'embedded'" in r.stderr and "robocasa365-atomic-seen" in r.stderr


def test_build_refuses_to_overwrite(tmp_path):
    shutil.copytree(SceneStore.packaged_root("embedded"), tmp_path / "embedded")
    r = mail("build", "embedded", "--out", str(tmp_path))
    assert r.returncode == 1 and "scenes are written once — pass --force" in r.stderr


@pytest.mark.slow
def test_verify_rebuild_refreezes_and_compares():
    r = mail("verify", "embedded", "--rebuild", "--task", "Door")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Door: re-froze 25 bench scenes" in r.stdout
