"""Demonstrations (``mail_reference.demos`` HDF5) → the trainer's in-memory ``TrainData``."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from .demos import load_demos
from .train import TrainData


def train_data_from_demos(path: str | Path, suite: str, cameras: Sequence[str],
                          tasks: Sequence[str] | None = None, vocab: int = 512) -> TrainData:
    """Load ``cameras`` of every episode; roles come from the suite's task data.

    Raises:
        ValueError: a camera has different roles in different tasks, or is missing.
    """
    from mail_sdk.plugins import make_suite

    specs = {t.name: t for t in make_suite(suite).tasks}
    episodes = load_demos(path, tasks=tasks, cameras=cameras)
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
