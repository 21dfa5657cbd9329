"""Camera faults for your own gymnasium eval loop.

``CameraFaultWrapper`` applies any fault schedule (``mail_sdk.schedules``: the nine cells
or the auxiliary operators) to a gymnasium env whose observation is a ``Dict`` with camera
images, under the usual key conventions:

* LeRobot gym envs: ``obs["pixels"][camera]`` (or a single ``obs["pixels"]`` image), and
  LeRobot-processed flat keys ``"observation.images.<camera>"``;
* RoboCasa / GR00T gym envs: ``"video.<camera>"``;
* robosuite's ``GymWrapper(flatten_obs=False)``: ``"<camera>_image"``.

Every env step is a delivery step here (there is no policy-query cadence): ``stale`` delays
and ``burst`` lengths are in env steps. A frame that is not delivered is replaced by a fresh
zero array — never a view of the withheld image — and its availability is 0 in
``obs[availability_key]`` (one entry per camera, ordered as ``wrapper.cameras``) and in
``info["camera_available"]``. The wrapped env still renders every camera (the wrapper cannot
stop it); the guarantee is that withheld pixels never leave the wrapper.

Example:
    >>> env = CameraFaultWrapper(gym.make("gym_aloha/AlohaInsertion-v0", obs_type="pixels"),
    ...                          "missing:wrist@s100")            # doctest: +SKIP
"""

from __future__ import annotations

import copy
from typing import Any, Mapping

import numpy as np

from ..types import Role
from ..schedules import FaultSchedule
from .faults import Delivery, ResolvedSchedule

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover — listed in the test extra
    raise ImportError("CameraFaultWrapper needs gymnasium: pip install 'mail-sdk[gym]'") from e

__all__ = ["CameraFaultWrapper", "find_cameras", "guess_role"]

_PREFIXES = ("observation.images.", "video.")
_SUFFIX = "_image"


def guess_role(camera: str) -> Role:
    """``wrist`` for names with wrist / eye_in_hand / hand, else ``third_person``."""
    n = camera.lower()
    return Role.WRIST if any(k in n for k in ("wrist", "eye_in_hand", "hand")) else \
        Role.THIRD_PERSON


def find_cameras(space: spaces.Dict) -> dict[str, tuple[str, ...]]:
    """Camera name → key path into the observation, by the conventions above."""
    if not isinstance(space, spaces.Dict):
        raise TypeError(f"CameraFaultWrapper needs a Dict observation space, got "
                        f"{type(space).__name__}")
    out: dict[str, tuple[str, ...]] = {}
    for key, sub in space.spaces.items():
        if key == "pixels":
            if isinstance(sub, spaces.Dict):
                out.update({cam: ("pixels", cam) for cam in sub.spaces})
            else:
                out["pixels"] = ("pixels",)
            continue
        pre = next((p for p in _PREFIXES if key.startswith(p)), None)
        if pre is not None:
            out[key[len(pre):]] = (key,)
        elif key.endswith(_SUFFIX):
            out[key[: -len(_SUFFIX)]] = (key,)
    return out


def _get(obs: Mapping, path: tuple[str, ...]) -> Any:
    for p in path:
        obs = obs[p]
    return obs


def _set(obs: dict, path: tuple[str, ...], value: Any) -> None:
    for p in path[:-1]:
        obs = obs[p]
    obs[path[-1]] = value


class CameraFaultWrapper(gym.Wrapper):
    """Applies a fault schedule to the camera images of a gymnasium env.

    Args:
        env: a gymnasium env with a ``Dict`` observation holding images.
        schedule: a ``FaultSchedule`` or its text, e.g. ``"missing:wrist@0.3"``,
            ``"stale:third_person@s20:delay=4+blackout:wrist@s60"``.
        t_healthy: the healthy completion time, needed for onset fractions (eq. 1).
        max_steps: T_max for eq. 1's clamp (default: the env spec's ``max_episode_steps``).
        roles: camera → role; missing entries are guessed from the name (``guess_role``).
        seed: seed of the burst pattern (``reset(seed=…)`` overrides it per episode).
        availability_key: observation key for the per-camera availability flags
            (``None``: only ``info["camera_available"]``).
    """

    def __init__(self, env: gym.Env, schedule: FaultSchedule | str, *,
                 t_healthy: int | None = None, max_steps: int | None = None,
                 roles: Mapping[str, Role | str] | None = None, seed: int = 0,
                 availability_key: str | None = "camera_available"):
        super().__init__(env)
        self.schedule = FaultSchedule.parse(schedule) if isinstance(schedule, str) else schedule
        self.paths = find_cameras(env.observation_space)
        if not self.paths:
            raise ValueError(f"no camera images found in observation keys "
                             f"{list(env.observation_space.spaces)}; expected 'pixels', "
                             f"'observation.images.<cam>', 'video.<cam>' or '<cam>_image'")
        roles = dict(roles or {})
        unknown = sorted(set(roles) - set(self.paths))
        if unknown:
            raise ValueError(f"roles name unknown cameras {unknown}; cameras are "
                             f"{sorted(self.paths)}")
        self.cameras = tuple(self.paths)
        self.roles = {c: Role(roles[c]) if c in roles else guess_role(c) for c in self.cameras}
        spec_max = getattr(getattr(env, "spec", None), "max_episode_steps", None)
        self.t_max = max_steps or spec_max or 2**31 - 1
        self.t_healthy = t_healthy
        self._seed = seed
        self.availability_key = availability_key
        self._resolved = self.schedule.resolve(t_healthy, self.t_max, seed)  # validates now
        if availability_key is not None:
            if availability_key in env.observation_space.spaces:
                raise ValueError(f"observation already has a key {availability_key!r}; pass "
                                 "another availability_key")
            self.observation_space = spaces.Dict({
                **env.observation_space.spaces,
                availability_key: spaces.MultiBinary(len(self.cameras))})
        self._t = 0
        self._last: dict[str, np.ndarray] = {}
        self._buffer: dict[str, list[tuple[int, np.ndarray]]] = {}

    @property
    def resolved(self) -> ResolvedSchedule:
        return self._resolved

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._resolved = self.schedule.resolve(self.t_healthy, self.t_max,
                                               self._seed if seed is None else seed)
        self._t = 0
        self._last.clear()
        self._buffer.clear()
        return self._apply(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        obs, info = self._apply(obs, info)
        return obs, reward, terminated, truncated, info

    def _apply(self, obs: Mapping, info: dict) -> tuple[dict, dict]:
        out = copy.copy(dict(obs))
        if "pixels" in out and isinstance(out["pixels"], Mapping):
            out["pixels"] = dict(out["pixels"])
        t = self._t
        avail: dict[str, bool] = {}
        kinds: dict[str, str] = {}
        for cam in self.cameras:
            raw = np.asarray(_get(obs, self.paths[cam]))
            kind, delay, _ = self._resolved.delivery(self.roles[cam], t)
            if kind in (Delivery.FRESH, Delivery.STALE):
                buf = self._buffer.setdefault(cam, [])
                buf.append((t, raw.copy()))
                horizon = max((w[2] for w in self._resolved.stale_windows(self.roles[cam])),
                              default=0)
                if len(buf) > horizon + 1:
                    del buf[: len(buf) - horizon - 1]
            px: np.ndarray | None
            if kind is Delivery.FRESH:
                px = raw
            elif kind is Delivery.STALE:
                older = [p for s, p in self._buffer.get(cam, []) if s <= t - delay]
                px = older[-1].copy() if older else None
            elif kind is Delivery.BLACK:
                px = np.zeros_like(raw)
            elif kind is Delivery.FROZEN:
                px = self._last[cam].copy() if cam in self._last else None
            else:
                px = None
            if px is None:
                _set(out, self.paths[cam], np.zeros_like(raw))
                avail[cam] = False
            else:
                self._last[cam] = np.array(px, copy=True)
                _set(out, self.paths[cam], px)
                avail[cam] = True
            kinds[cam] = kind.name.lower()
        if self.availability_key is not None:
            out[self.availability_key] = np.array([avail[c] for c in self.cameras], np.int8)
        info = dict(info)
        info["camera_available"] = avail
        info["camera_delivery"] = kinds
        return out, info
