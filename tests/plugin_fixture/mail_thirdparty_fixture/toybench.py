"""A tiny deterministic pure-numpy benchmark suite for testing the MAIL-Bench engine.

``toy`` suite: a point gripper must reach a red cube and close. Three synthetic cameras:
``toy_wrist`` (wrist: the cube relative to the gripper, magnified), ``toy_top`` and
``toy_side`` (third person: top and side views of the workspace). Rendering is cheap and
exact, and every rendered frame is stamped in its first row with a signature, the camera and
the control step it was rendered at (``read_stamp``), so a test can tell which frame came from
when. It doubles as the poisoning env: ``env.poison = {camera: steps}`` (a range or set) makes
every frame of that camera rendered at one of those steps carry a POISON marker
(``is_poisoned``) — if the engine ever rendered and delivered an interrupted camera, a plugin
would see the marker.

Policies: ``toy-servo`` (vision: precise from the wrist view, coarse from the third-person
views, dead reckoning when blind; seeded action noise), ``toy-expert`` (privileged: reads the
cube position from ``env.privileged()``; needs ``bind(env)``). Predictor ``toy-hold`` (repeats
the last real frame of each lost camera, shifted by the executed motion for the wrist) and gate
``toy-age`` (accepts while the route is younger than ``max_age`` steps).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import sys
import time
from typing import Container, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict

from mail_sdk import (ActionChunk, CameraSpec, EnvSpec, PolicySpec, Prediction, Role, Scene,
                      TaskSpec, Verdict)
from mail_sdk.hookspecs import hookimpl

SIG = (77, 65, 73)  # "MAI"
POISON = (255, 0, 255)
SIZE = 24
CAMERAS = (CameraSpec(name="toy_wrist", role=Role.WRIST, height=SIZE, width=SIZE),
           CameraSpec(name="toy_top", role=Role.THIRD_PERSON, height=SIZE, width=SIZE),
           CameraSpec(name="toy_side", role=Role.THIRD_PERSON, height=SIZE, width=SIZE))
CAM_ID = {c.name: i for i, c in enumerate(CAMERAS)}
SPEC = EnvSpec(cameras=CAMERAS, action_dim=7, proprio_dim=9,
               proprio_layout={"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)})
TASKS = (TaskSpec(name="reach", horizon=80, category="pick",
                  instruction="reach the red cube and close the gripper"),
         TaskSpec(name="reach-low", horizon=23, category="place",
                  instruction="reach the red cube on the table and close the gripper"))
SPEED = 0.01  # metres per unit action per step
TOL = 0.008
MAG = 200.0  # wrist view: pixels per metre of cube offset (precise, ±6 cm field of view)
XY = (-0.4, 0.4)  # top view x, y range and side view x range (metres)
Z = (0.0, 0.3)  # side view z range


def _px(v: float, rng: tuple[float, float]) -> float:
    return (v - rng[0]) / (rng[1] - rng[0]) * SIZE


def _metres(px: float, rng: tuple[float, float]) -> float:
    return rng[0] + px / SIZE * (rng[1] - rng[0])


def read_stamp(px: np.ndarray) -> tuple[int, int] | None:
    """(camera id, render step) stamped into a toy frame, or None if it carries no stamp."""
    row = np.asarray(px)[0].astype(int)
    if tuple(row[0]) != SIG:
        return None
    step = (row[1, 0] << 16) | (row[1, 1] << 8) | row[1, 2]
    return int(row[2, 0]), int(step)


def is_poisoned(px: np.ndarray) -> bool:
    return tuple(np.asarray(px)[0, 3].astype(int)) == POISON


class ToyEnv:
    """The toy env (Env protocol + ``privileged()``)."""

    def __init__(self, task: TaskSpec, step_delay: float = 0.0, render_log: str | None = None):
        self.task = task
        self.spec = SPEC
        self.step_delay = step_delay
        self.render_log = render_log
        self.poison: dict[str, Container[int]] = {}  # camera → steps whose frames are marked
        self.renders: list[tuple[str, int]] = []  # every (camera, step) ever rendered
        self.closed = False
        self._p = np.zeros(3)
        self._g = 0.0
        self._x = np.zeros(3)
        self._t = 0

    # -- Env protocol ------------------------------------------------------------------
    def reset(self, scene: Scene) -> None:
        rng = np.random.default_rng(scene.seed)
        low = 0.0 if self.task.name == "reach-low" else 0.03
        self._x = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15),
                            rng.uniform(low, low + 0.05)])
        self._p = np.array([0.0, 0.0, 0.2])
        self._g = 0.0
        self._t = 0

    def step(self, action: np.ndarray) -> None:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._p = np.clip(self._p + SPEED * a[:3], [-0.25, -0.25, 0.0], [0.25, 0.25, 0.3])
        self._g = float(np.clip(self._g + (0.25 if a[6] > 0 else -0.25), 0.0, 1.0))
        self._t += 1
        if self.step_delay:
            time.sleep(self.step_delay)
        hold = os.environ.get("MAIL_TOY_HOLD")
        if hold and self._t == 3 and not os.path.exists(hold):
            # Kill tests: the first env to reach step 3 says so and hangs, a target that is
            # provably mid-rollout (a timed kill can land after the run has finished).
            with open(hold, "w") as f:
                f.write(str(os.getpid()))
            time.sleep(120)

    def proprio(self) -> np.ndarray:
        return np.concatenate([self._p, [1.0, 0.0, 0.0, 0.0], [0.04 * (1 - self._g)] * 2])

    def render(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        out = {}
        for name in cameras:
            img = np.full((SIZE, SIZE, 3), 40, np.uint8)
            if name == "toy_wrist":
                d = (self._x - self._p)[:2] * MAG
                self._blob(img, SIZE / 2 + d[0], SIZE / 2 + d[1], (220, 30, 30))
                img[SIZE // 2, SIZE // 2] = (30, 220, 30)
            elif name == "toy_top":
                self._blob(img, _px(self._x[0], XY), _px(self._x[1], XY), (220, 30, 30))
                self._blob(img, _px(self._p[0], XY), _px(self._p[1], XY), (30, 220, 30))
            elif name == "toy_side":
                self._blob(img, _px(self._x[0], XY), _px(self._x[2], Z), (220, 30, 30))
                self._blob(img, _px(self._p[0], XY), _px(self._p[2], Z), (30, 220, 30))
            else:
                raise KeyError(f"toy env has no camera {name!r}")
            img[0, 0] = SIG
            img[0, 1] = (self._t >> 16 & 255, self._t >> 8 & 255, self._t & 255)
            img[0, 2] = (CAM_ID[name], 0, 0)
            if self._t in self.poison.get(name, ()):
                img[0, 3] = POISON
            self.renders.append((name, self._t))
            if self.render_log:  # seen from the parent when this env runs in a child process
                with open(self.render_log, "a") as f:
                    f.write(f"{name} {self._t}\n")
            out[name] = img
        return out

    def success(self) -> bool:
        return bool(np.linalg.norm(self._x - self._p) < TOL and self._g >= 1.0)

    def snapshot(self) -> bytes:
        return pickle.dumps((self._p.copy(), self._g, self._x.copy(), self._t))

    def restore(self, snapshot: bytes) -> None:
        p, g, x, t = pickle.loads(snapshot)
        self._p, self._g, self._x, self._t = p.copy(), g, x.copy(), t

    def state_digest(self) -> str:
        h = hashlib.blake2b(digest_size=8)
        for a in (self._p, np.array([self._g]), self._x, np.array([self._t])):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()

    def close(self) -> None:
        self.closed = True

    # -- scripted experts only --------------------------------------------------------
    def privileged(self) -> dict:
        return {"cube_pos": self._x.copy(), "eef_pos": self._p.copy()}

    @staticmethod
    def _blob(img: np.ndarray, r: float, c: float, color) -> None:
        r0, c0 = int(np.floor(r)), int(np.floor(c))
        for dr in (0, 1):
            for dc in (0, 1):
                rr, cc = r0 + dr, c0 + dc
                if 1 <= rr < SIZE and 0 <= cc < SIZE:
                    img[rr, cc] = color


class ToySuite:
    """The ``toy`` suite: two tasks, 24 bench and 8 train scenes each."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")
        step_delay: float = 0.0
        n_scenes: int = 24
        render_log: str | None = None  # append "camera step" per rendered frame to this file

    live: list[ToyEnv] = []  # every env made in this process, newest last (tests inspect it)

    def __init__(self, config: "ToySuite.Config | None" = None):
        self.config = config or self.Config()
        self.name = "toy"
        self.tasks = TASKS

    def scenes(self, task: str, split: str = "bench") -> list[Scene]:
        n = self.config.n_scenes if split == "bench" else 8
        base = 1000 if split == "bench" else 9000
        return [Scene(suite="toy", task=task, index=i, split=split,
                      seed=base + 97 * i + (7 if task == "reach-low" else 0)) for i in range(n)]

    def make_env(self, task: str) -> ToyEnv:
        spec = next(t for t in self.tasks if t.name == task)
        env = ToyEnv(spec, self.config.step_delay, self.config.render_log)
        ToySuite.live.append(env)
        return env


def make_slow_suite() -> ToySuite:
    """The ``toy-slow`` suite: 2 ms per control step (for kill/resume tests)."""
    return ToySuite(ToySuite.Config(step_delay=0.002, n_scenes=24))


# -- policies ----------------------------------------------------------------------------

def _estimate(obs, memory: np.ndarray | None) -> tuple[np.ndarray | None, str]:
    """Cube position estimated from whatever frames are available."""
    p = np.asarray(obs.proprio[:3])
    f = obs.frames
    est = None if memory is None else memory.copy()
    src = "memory"
    top, side = f.get("toy_top"), f.get("toy_side")
    if top is not None and top.available and side is not None and side.available:
        rt, ct = _find(top.pixels)
        rs, cs = _find(side.pixels)
        if rt is not None and rs is not None:
            est = np.array([_metres(rt, XY), _metres(ct, XY), _metres(cs, Z)])
            src = "third_person"
    w = f.get("toy_wrist")
    if w is not None and w.available:
        r, c = _find(w.pixels)
        if r is not None and 2 < r < SIZE - 2 and 2 < c < SIZE - 2:  # fully in view
            dxy = np.array([r - SIZE / 2, c - SIZE / 2]) / MAG
            z = est[2] if est is not None else p[2] - 0.1
            est, src = np.array([p[0] + dxy[0], p[1] + dxy[1], z]), "wrist"
    return est, src


def _find(px: np.ndarray) -> tuple[float | None, float | None]:
    """Centre of the red blob in image coordinates (row 0 holds the stamp: skipped)."""
    red = (px[1:, :, 0] > 200) & (px[1:, :, 1] < 60)
    if not red.any():
        return None, None
    rr, cc = np.nonzero(red)
    return float(rr.mean()) + 1.0, float(cc.mean())


class ToyServo:
    """Vision policy for the toy suite; seeded Gaussian action noise (paired via reset(seed))."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")
        horizon: int = 16
        noise: float = 0.05
        gain: float = 4.0


    def __init__(self, config: "ToyServo.Config | None" = None):
        self.config = config or self.Config()
        self.spec = PolicySpec(cameras=CAMERAS, action_dim=7, horizon=self.config.horizon,
                               proprio_dim=9, supports_masks=True)
        self.rng = np.random.default_rng(0)
        self.memory = None

    def reset(self, seed: int, instruction: str) -> None:
        self.rng = np.random.default_rng(seed)
        self.memory = None

    # Forkable: its RNG and its history (the last cube estimate).
    def snapshot(self) -> bytes:
        memory = None if self.memory is None else self.memory.tolist()
        return json.dumps({"rng": self.rng.bit_generator.state, "memory": memory}).encode()

    def restore(self, snapshot: bytes) -> None:
        d = json.loads(snapshot)
        self.rng.bit_generator.state = d["rng"]
        self.memory = None if d["memory"] is None else np.array(d["memory"])

    def target(self, obs) -> np.ndarray | None:
        est, _ = _estimate(obs, self.memory)
        self.memory = est
        return est

    def act(self, obs) -> ActionChunk:
        goal = self.target(obs)
        p = np.asarray(obs.proprio[:3]).copy()
        acts = np.zeros((self.config.horizon, 7))
        for i in range(self.config.horizon):
            if goal is None:
                a = np.zeros(3)
            else:
                a = np.clip((goal - p) / SPEED / self.config.gain * 2.0, -1, 1)
            a = a + self.rng.normal(0.0, self.config.noise, 3)
            close = goal is not None and np.linalg.norm(goal - p) < TOL * 0.8
            acts[i, :3] = a
            acts[i, 6] = 1.0 if close else -1.0
            p = p + SPEED * np.clip(a, -1, 1)
        return ActionChunk(actions=acts)


class ToyExpert(ToyServo):
    """Scripted expert reading the cube position from simulator state (privileged)."""

    def __init__(self, config: "ToyServo.Config | None" = None):
        super().__init__(config)
        self.env = None

    def bind(self, env) -> None:
        self.env = env

    def target(self, obs) -> np.ndarray:
        if self.env is None:
            raise RuntimeError("toy-expert reads simulator state: call bind(env) before reset")
        return self.env.privileged()["cube_pos"]


class ToyBatched(ToyServo):
    """``toy-servo`` that is ``mail_sdk.Batched``: each query answered by its own instance,
    so a batch equals the lone calls bit for bit. ``batches`` records every batch's size."""

    batches: list[int] = []

    def act_batch(self, queries) -> list[ActionChunk]:
        ToyBatched.batches.append(len(queries))
        return [policy.act_one(obs) for policy, obs in queries]

    def act_one(self, obs) -> ActionChunk:
        return ToyServo.act(self, obs)

    def act(self, obs) -> ActionChunk:
        return self.act_batch([(self, obs)])[0]


class ToyStall(ToyServo):
    """``toy-servo`` that hangs (sleeps for an hour) when made, in ``reset``, or in ``act`` from
    query ``at_query`` on (``stall_in``: make, reset, act), or cannot be made at all
    (``broken``): the hung or broken plugin."""

    class Config(ToyServo.Config):
        stall_in: str = "act"
        at_query: int = 2
        broken: bool = False

    def __init__(self, config: "ToyStall.Config | None" = None):
        config = config or self.Config()
        if config.broken:
            raise FileNotFoundError("checkpoint 'nope' not found")
        if config.stall_in == "make":
            time.sleep(3600)
        super().__init__(config)

    def reset(self, seed: int, instruction: str) -> None:
        if self.config.stall_in == "reset":
            time.sleep(3600)
        super().reset(seed, instruction)

    def act(self, obs) -> ActionChunk:
        if self.config.stall_in == "act" and obs.query >= self.config.at_query:
            time.sleep(3600)
        return super().act(obs)


# -- a route -----------------------------------------------------------------------------

class ToyHold:
    """Predicts each lost camera as its last real frame (the wrist shifted by the executed
    motion); diagnostics: ``age`` (steps since start) and ``motion`` (metres executed)."""

    def start(self, lost, history, env) -> None:
        self.lost = tuple(lost)
        self.last = {}
        for obs in history:
            for c in self.lost:
                f = obs.frames.get(c.name)
                if f is not None and f.available:
                    self.last[c.name] = f.pixels
        self.t0 = history[-1].step if history else 0
        self.motion = np.zeros(3)
        self.generations = 0

    def predict(self, observation, executed) -> Prediction:
        ex = np.asarray(executed)
        if len(ex):
            self.motion += SPEED * np.clip(ex[:, :3], -1, 1).sum(axis=0)
        frames = {}
        for c in self.lost:
            px = self.last.get(c.name)
            if px is None:
                px = np.full(c.shape, 40, np.uint8)
            px = np.array(px)
            if c.role is Role.WRIST:
                shift = np.round(-self.motion[:2] * MAG).astype(int)
                body = np.roll(px[1:], tuple(shift), axis=(0, 1))
                px = np.concatenate([px[:1], body], axis=0)
            frames[c.name] = px
        self.generations += 1
        return Prediction(frames=frames, diagnostics={
            "age": float(observation.step - self.t0),
            "motion": float(np.linalg.norm(self.motion))}, generations=self.generations)


class ToyStallHold(ToyHold):
    """``toy-hold`` whose ``predict`` hangs (sleeps for an hour): the hung predictor."""

    def predict(self, observation, executed) -> Prediction:
        time.sleep(3600)
        return super().predict(observation, executed)


class ToyAge:
    """Accepts while the route is younger than ``max_age`` steps and has moved < ``max_motion``."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")
        max_age: int = 24
        max_motion: float = 1.0

    def __init__(self, config: "ToyAge.Config | None" = None):
        self.config = config or self.Config()

    def check(self, diagnostics, *, role, steps_since_onset, generations) -> Verdict:
        failed = []
        if steps_since_onset > self.config.max_age:
            failed.append("age")
        if diagnostics.get("motion", 0.0) > self.config.max_motion:
            failed.append("motion")
        return Verdict(accept=not failed, failed=tuple(failed))


@hookimpl
def register_suites(register):
    register("toy", "mail_thirdparty_fixture.toybench:ToySuite",
             description="pure-numpy test suite with stamped (poisonable) synthetic cameras")
    register("toy-slow", "mail_thirdparty_fixture.toybench:make_slow_suite",
             description="toy suite at 2 ms per control step (kill/resume tests)")
    register("toy-elsewhere", "mail_thirdparty_fixture.toybench:ToySuite", python=sys.executable,
             description="the toy suite declaring its own interpreter (this one): served by a "
                         "child process")


@hookimpl
def register_policies(register):
    register("toy-servo", "mail_thirdparty_fixture.toybench:ToyServo",
             description="toy vision policy (wrist precise, third-person coarse)")
    register("toy-expert", "mail_thirdparty_fixture.toybench:ToyExpert",
             description="toy scripted expert (PRIVILEGED: reads simulator state)")
    register("toy-batched", "mail_thirdparty_fixture.toybench:ToyBatched",
             description="toy-servo answering batches (mail_sdk.Batched; tests)")
    register("toy-stall", "mail_thirdparty_fixture.toybench:ToyStall",
             description="toy-servo that hangs in reset or act, or cannot be made (tests)")


@hookimpl
def register_predictors(register):
    register("toy-hold", "mail_thirdparty_fixture.toybench:ToyHold",
             description="toy route: last real frame, wrist shifted by executed motion")
    register("toy-stall-hold", "mail_thirdparty_fixture.toybench:ToyStallHold",
             description="toy-hold whose predict hangs (tests)")


@hookimpl
def register_gates(register):
    register("toy-age", "mail_thirdparty_fixture.toybench:ToyAge",
             description="toy gate: route age and motion budgets")


class InlineToyPolicies:
    """Not an entry point: a plugin a test registers inline on its own manager, which pool
    workers must rebuild (run_bench(manager=…) is honoured in every worker process)."""

    @hookimpl
    def register_policies(self, register):
        register("toy-inline-servo", ToyServo, description="toy-servo, registered inline")
