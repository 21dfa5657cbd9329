"""Every shipped checkpoint is what the manifest beside it says (scripts/checkpoints.py verify):
its file and weights digests, and a recipe — command, seed, steps, threads, the demonstrations'
sha256 and the command that recorded them, the training data's digest."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("mail_reference")
pytest.importorskip("mail_persistworld")

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_checkpoints_match_their_manifests():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "checkpoints.py"), "verify"],
                       capture_output=True, text=True, timeout=600)
    lines = [ln for ln in r.stdout.splitlines() if ln and not ln.startswith(" ")]
    assert [ln.split()[0] for ln in lines] == ["reference/base", "reference/clean-ft",
                                                "reference/mvft", "world-model/tiny"]
    assert r.returncode == 0 and all(ln.split()[1] == "ok" for ln in lines), r.stdout + r.stderr


def test_a_recorded_command_is_rerun_with_the_work_folder_swapped_in():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from checkpoints import _with
    finally:
        sys.path.pop(0)
    cmd = "mail world-model train --demos /a.hdf5 --out /x/tiny.pt --steps 3000 --seed 0"
    assert _with(cmd, demos="/b.hdf5", out="/w/tiny.pt") == [
        "mail", "world-model", "train", "--demos", "/b.hdf5", "--out", "/w/tiny.pt",
        "--steps", "3000", "--seed", "0"]
    assert _with("mail train --stage all", demos="/b.hdf5")[-2:] == ["--demos", "/b.hdf5"]
    # Several demonstrations files (one per suite): every --demos is replaced, in order.
    two = "mail train --demos /a.hdf5 --demos /l.hdf5 --stage all"
    assert _with(two, demos=["/w/a.hdf5", "/w/l.hdf5"]) == [
        "mail", "train", "--demos", "/w/a.hdf5", "--demos", "/w/l.hdf5", "--stage", "all"]
