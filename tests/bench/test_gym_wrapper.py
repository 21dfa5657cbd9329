"""CameraFaultWrapper: any fault schedule on a gymnasium env with image observations, under
the LeRobot, RoboCasa/GR00T and robosuite key conventions."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from mail_sdk import Role
from mail_sdk.schedules import FaultError
from mail_sdk.bench.gym_wrapper import CameraFaultWrapper, find_cameras


class Cams(gym.Env):
    """A tiny gymnasium env whose camera images encode (camera index, step) in their pixels."""

    metadata = {"render_modes": []}

    def __init__(self, layout="lerobot", names=("top", "wrist")):
        self.names, self.layout = names, layout
        img = spaces.Box(0, 255, (4, 4, 3), np.uint8)
        if layout == "lerobot":
            obs = {"pixels": spaces.Dict({n: img for n in names}),
                   "agent_pos": spaces.Box(-1, 1, (2,), np.float32)}
        elif layout == "flat":
            obs = {f"observation.images.{n}": img for n in names}
            obs["observation.state"] = spaces.Box(-1, 1, (2,), np.float32)
        elif layout == "video":
            obs = {f"video.{n}": img for n in names}
        else:
            obs = {f"{n}_image": img for n in names}
            obs["robot0_eef_pos"] = spaces.Box(-1, 1, (2,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.t = 0

    def _obs(self):
        imgs = {n: np.full((4, 4, 3), (i + 1, self.t % 256, 7), np.uint8)
                for i, n in enumerate(self.names)}
        state = np.zeros(2, np.float32)
        if self.layout == "lerobot":
            return {"pixels": imgs, "agent_pos": state}
        if self.layout == "flat":
            return {**{f"observation.images.{n}": v for n, v in imgs.items()},
                    "observation.state": state}
        if self.layout == "video":
            return {f"video.{n}": v for n, v in imgs.items()}
        return {**{f"{n}_image": v for n, v in imgs.items()}, "robot0_eef_pos": state}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 50, {}


def image(obs, layout, cam):
    key = {"lerobot": None, "flat": f"observation.images.{cam}", "video": f"video.{cam}",
           "robosuite": f"{cam}_image"}[layout]
    return obs["pixels"][cam] if key is None else obs[key]


def rollout(env, n=20):
    obs, info = env.reset(seed=3)
    out = [(obs, info)]
    for _ in range(n):
        obs, _, _, _, info = env.step(env.action_space.sample() * 0)
        out.append((obs, info))
    return out


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")
@pytest.mark.parametrize("layout", ["lerobot", "flat", "video", "robosuite"])
def test_key_conventions_and_hard_missing(layout):
    names = ("robot0_agentview_left", "robot0_eye_in_hand") if layout != "lerobot" else \
        ("top", "wrist")
    env = CameraFaultWrapper(Cams(layout, names), "missing:wrist@s5")
    wrist, third = names[1], names[0]
    assert env.cameras == names
    assert env.roles == {third: Role.THIRD_PERSON, wrist: Role.WRIST}
    check_env(env, skip_render_check=True)
    for t, (obs, info) in enumerate(rollout(env)):
        lost = t >= 5
        assert info["camera_available"] == {third: True, wrist: not lost}
        assert list(obs["camera_available"]) == [1, int(not lost)]
        w = image(obs, layout, wrist)
        # a withheld frame is an all-zero placeholder, never the rendered image
        assert (not w.any()) if lost else (w[0, 0, 1] == t)
        assert image(obs, layout, third)[0, 0, 1] == t


def test_auxiliary_operators_in_a_gym_loop():
    env = CameraFaultWrapper(Cams(), "freeze:wrist@s4:duration=4+stale:third_person@s6:delay=3"
                                     "+blackout:wrist@s12:duration=2", seed=0)
    steps = rollout(env)
    w = [int(o["pixels"]["wrist"][0, 0, 1]) if o["camera_available"][1] else None
         for o, _ in steps]
    # freeze 4–7 repeats the step-3 frame; blackout 12–13 is black with the flag still 1
    assert w[:8] == [0, 1, 2, 3, 3, 3, 3, 3] and w[8] == 8
    assert [steps[t][0]["pixels"]["wrist"].any() for t in (12, 13, 14)] == [False, False, True]
    assert all(steps[t][1]["camera_available"]["wrist"] for t in (12, 13))
    top = [int(o["pixels"]["top"][0, 0, 1]) for o, _ in steps]
    assert top[:6] == list(range(6)) and top[6:12] == [3, 4, 5, 6, 7, 8]  # 3 steps old
    assert steps[12][1]["camera_delivery"] == {"top": "stale", "wrist": "black"}


def test_loss_with_recovery_and_seeded_bursts():
    env = CameraFaultWrapper(Cams(), "loss:all@s2:duration=3")
    av = [tuple(o["camera_available"]) for o, _ in rollout(env, 8)]
    assert av == [(1, 1)] * 2 + [(0, 0)] * 3 + [(1, 1)] * 4
    burst = "burst:wrist@s0:p=0.3:length=2"
    a = [o["camera_available"][1] for o, _ in rollout(CameraFaultWrapper(Cams(), burst), 40)]
    b = [o["camera_available"][1] for o, _ in rollout(CameraFaultWrapper(Cams(), burst), 40)]
    assert a == b and 0 < sum(a) < 41  # reset(seed=3) fixes the pattern


def test_fraction_onsets_and_bad_setups_fail_clearly():
    env = CameraFaultWrapper(Cams(), "missing:wrist@0.5", t_healthy=10, max_steps=50)
    assert [o["camera_available"][1] for o, _ in rollout(env, 6)] == [1] * 5 + [0] * 2
    with pytest.raises(FaultError, match="needs the healthy completion time"):
        CameraFaultWrapper(Cams(), "missing:wrist@0.5")
    with pytest.raises(ValueError, match=r"roles name unknown cameras \['side'\]"):
        CameraFaultWrapper(Cams(), "missing:wrist@s1", roles={"side": "wrist"})

    class NoImages(Cams):
        def __init__(self):
            super().__init__()
            self.observation_space = spaces.Dict({"state": spaces.Box(-1, 1, (2,))})

    with pytest.raises(ValueError, match="no camera images found"):
        CameraFaultWrapper(NoImages(), "missing:wrist@s1")
    assert find_cameras(Cams("video", ("a",)).observation_space) == {"a": ("video.a",)}
