"""Demonstrations (``mail_reference.demos`` HDF5) → the trainer's in-memory ``TrainData``."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from .demos import contents, load_files
from .train import TrainData


def train_data_from_demos(paths: Sequence[str | Path], cameras: Sequence[str],
                          tasks: Sequence[str] | None = None, vocab: int = 512,
                          suite: str = "embedded") -> TrainData:
    """Load ``cameras`` of every episode of ``paths``, in file order; roles come from the task
    data of the suite each file was recorded on (``suite`` for a file that does not say).

    Raises:
        ValueError: a camera has different roles in different tasks, or is missing; a task is
            in none of the files.
    """
    from mail_sdk.plugins import make_suite

    specs = {t.name: t for p in paths for t in make_suite(contents(p)[0] or suite).tasks}
    episodes = load_files(paths, tasks=tasks, cameras=cameras)
    roles: dict[str, str] = {}
    for task in sorted({e.task for e in episodes}):
        have = {c.name: c.role for c in specs[task].cameras}
        for cam in cameras:
            role = have.get(cam)
            if role is None:
                raise ValueError(f"camera {cam!r} is not a camera of task {task!r} in suite "
                                 f"{suite!r} (it has {list(have)})")
            if roles.setdefault(cam, role.value) != role.value:
                raise ValueError(f"camera {cam!r} has role {roles[cam]} in one task and "
                                 f"{role.value} in {task!r}")
    eps = [{"images": _stack(e, cameras), "proprio": e.proprio, "actions": e.actions,
            "instruction": e.instruction} for e in episodes]
    return TrainData.from_episodes(eps, tuple(cameras), tuple(roles[c] for c in cameras), vocab)


def _stack(ep, cameras):
    import numpy as np

    return np.stack([ep.images[c] for c in cameras], axis=1)  # (T, C, S, S, 3)
