"""A privileged scripted expert for LIBERO's "pick up A and place it on B" tasks.

It exists so that the whole MAIL-Bench ladder (healthy → nine cells → scores → report) runs on
real LIBERO scenes on a CPU; it is never a policy under test. It reads ground truth from the
env's exact snapshot (``LiberoEnv`` puts the objects' world positions in its header), so it
works on an env in this process and on one behind the env boundary (``.venv-libero``) alike:
it needs only the ``Env`` and ``Forkable`` protocols.

The script is a phase machine — above the grasp point, descend, close, lift, carry above the
target, lower, open, retreat — with proportional OSC_POSE deltas and the gripper kept
pointing down. A bowl is grasped by its rim (the fingers close along world y across the rim
wall). Chunks are planned closed-loop: the script runs on the env for ``h`` steps, the exact
snapshot is restored, and at the next query it continues from its state after the steps that
were actually executed.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from pydantic import Field

from mail_robosuite import snapshot as snap
from mail_sdk.protocols import Forkable, PolicySpec
from mail_sdk.types import ActionChunk, FrozenModel, Observation

from .env import PROPRIO_LAYOUT

__all__ = ["LiberoExpert", "PICK_PLACE"]

POS_SCALE = 0.05  # m of OSC goal offset per unit action (robosuite 1.4 default OSC_POSE)
OPEN, CLOSE = -1.0, 1.0

PICK_PLACE = {
    # task → (object, target, grasp offset from the object's origin, release height above
    # the target's origin)
    "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate":
        ("akita_black_bowl_1", "plate_1", (0.0, 0.045, 0.03), 0.08),
}
"""The tasks the script solves, with where to grasp (a bowl: on its rim, 4.5 cm off centre)."""


class LiberoExpert:
    """The scripted expert as a privileged ``Policy``: ``bind(env)`` before ``reset``.

    It reads no camera (``spec.cameras`` is empty), so a harness renders nothing for it.
    """

    class Config(FrozenModel):
        chunk: int = Field(8, ge=1, description="actions per chunk (spec.horizon), planned "
                           "closed-loop on the env and restored")

    def __init__(self, config: "LiberoExpert.Config | None" = None, **kwargs: Any):
        self.config = config or self.Config(**kwargs)
        self.spec = PolicySpec(cameras=(), action_dim=7, horizon=self.config.chunk,
                               proprio_dim=12)
        self.env = None
        self._task: tuple | None = None
        self._mem: dict = {}
        self._plan: tuple[int, list[dict]] | None = None
        self._steps = 0

    def bind(self, env) -> None:
        """Attach the env whose ground truth the script reads (any Forkable LIBERO env)."""
        if not isinstance(env, Forkable):
            raise TypeError(f"LiberoExpert reads ground truth from snapshots; "
                            f"{type(env).__name__} is not Forkable")
        self.env = env

    def reset(self, seed: int, instruction: str) -> None:
        if self.env is None:
            raise RuntimeError("LiberoExpert.reset: call bind(env) first (a privileged policy "
                               "reads the simulator)")
        meta, _ = snap.unpack(self.env.snapshot())
        task = meta["task"]
        if task not in PICK_PLACE:
            raise KeyError(f"LiberoExpert has no script for task {task!r}; scripted tasks: "
                           f"{', '.join(PICK_PLACE)}")
        obj, target, offset, release = PICK_PLACE[task]
        objects = {k: np.array(v) for k, v in meta["objects"].items()}
        grasp = objects[obj] + offset
        place = objects[target] + [offset[0], offset[1], release]
        self._task = (grasp, place)
        self._mem, self._plan, self._steps = {"phase": 0, "t": 0}, None, 0

    def _control(self, proprio: np.ndarray) -> np.ndarray:
        grasp, place = self._task
        eef = proprio[slice(*PROPRIO_LAYOUT["eef_pos"])]
        m = self._mem
        high = 0.12
        targets = [  # (position, gripper, steps to hold once there / max steps)
            (grasp + [0, 0, high], OPEN), (grasp, OPEN), (grasp, CLOSE),
            (grasp + [0, 0, high], CLOSE), (place + [0, 0, high - 0.05], CLOSE),
            (place, CLOSE), (place, OPEN), (place + [0, 0, 0.1], OPEN)]
        if m["phase"] >= len(targets):
            return np.array([0, 0, 0, 0, 0, 0, OPEN], dtype=np.float64)
        pos, grip = targets[m["phase"]]
        err = pos - eef
        hold = m["phase"] in (2, 6)  # gripper closing / opening: wait for the fingers
        m["t"] += 1
        if (hold and m["t"] >= 15) or (not hold and (np.linalg.norm(err) < 0.01 or m["t"] > 80)):
            m["phase"], m["t"] = m["phase"] + 1, 0
        d = 2.0 * err / POS_SCALE
        n = float(np.max(np.abs(d)))
        if n > 1.0:
            d /= n
        return np.concatenate([d, np.zeros(3), [grip]])

    def act(self, observation: Observation) -> ActionChunk:
        env = self.env
        if self._task is None:
            raise RuntimeError("LiberoExpert.act: call reset first")
        step = observation.step
        if self._plan is not None:
            start, mems = self._plan
            k = step - start
            if not 0 <= k < len(mems):
                raise RuntimeError(f"LiberoExpert: the env moved {k} steps since the last "
                                   f"query; a chunk covers {len(mems) - 1}")
            self._mem = copy.deepcopy(mems[k])
        h = self.spec.horizon
        actions, mems = [], [copy.deepcopy(self._mem)]
        start = env.snapshot() if h > 1 else None
        for j in range(h):
            a = self._control(env.proprio())
            actions.append(a)
            if j < h - 1:
                env.step(a)
            mems.append(copy.deepcopy(self._mem))
        if start is not None:
            env.restore(start)
        self._plan = (step, mems)
        return ActionChunk(actions=np.clip(np.stack(actions), -1.0, 1.0),
                           metadata={"phase": int(mems[0]["phase"])})
