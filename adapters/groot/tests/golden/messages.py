"""The messages of the golden GR00T wire samples, as Python values (numpy only).

``make_golden.py`` encodes them with Isaac-GR00T's own ``MsgSerializer`` (one file per
message and wire revision); the tests build the same values here and check that our codec
reads the upstream bytes as these values and writes these values as the upstream bytes.
"""

from __future__ import annotations

import numpy as np

H, W = 4, 6  # tiny frames keep the samples small
HORIZON = 16
CAMERAS = ("robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand")
STATE = {"base_position": 3, "base_rotation": 4, "end_effector_position_relative": 3,
         "end_effector_rotation_relative": 4, "gripper_qpos": 2}
ACTION = {"end_effector_position": 3, "end_effector_rotation": 3, "gripper_close": 1,
          "base_motion": 4, "control_mode": 1}
N15_LANGUAGE = "annotation.human.action.task_description"
N16_LANGUAGE = "annotation.human.task_description"
INSTRUCTION = "pick the apple from the counter and place it in the sink"

REVISIONS = ("n1.5", "n1.6-npy", "n1.6-msgpack-numpy")
"""N1.5 ``gr00t/eval/service.py``; N1.6 ``gr00t/policy/server_client.py`` before and
after its serializer moved to msgpack-numpy."""


def image(i: int, batched: bool = True) -> np.ndarray:
    a = ((np.arange(H * W * 3).reshape(1, H, W, 3) * 7 + 31 * i) % 256).astype(np.uint8)
    return a[None] if batched else a


def state(i: int, d: int, batched: bool = True) -> np.ndarray:
    a = (np.arange(d, dtype=np.float32) * 0.25 - i).reshape(1, d)
    return a[None] if batched else a


def action(i: int, d: int, batched: bool = True) -> np.ndarray:
    a = (np.arange(HORIZON * d, dtype=np.float32).reshape(HORIZON, d) * 0.01 + i)
    return a[None] if batched else a


def modality(rev: str) -> dict[str, dict]:
    """``get_modality_config``'s reply as plain fields per modality (N1.5 lists prefixed
    keys; N1.6 unprefixed ones, and its dataclass carries more fields)."""
    n15 = rev == "n1.5"
    pre = (lambda m: f"{m}.") if n15 else (lambda m: "")
    out = {"video": {"delta_indices": [0], "modality_keys": [pre("video") + k for k in CAMERAS]},
           "state": {"delta_indices": [0], "modality_keys": [pre("state") + k for k in STATE]},
           "action": {"delta_indices": list(range(HORIZON)),
                      "modality_keys": [pre("action") + k for k in ACTION]},
           "language": {"delta_indices": [0],
                        "modality_keys": [N15_LANGUAGE if n15 else N16_LANGUAGE]}}
    if not n15:
        for m, cfg in out.items():
            cfg.update(sin_cos_embedding_keys=None, mean_std_embedding_keys=None,
                       action_configs=None)
        out["action"]["action_configs"] = [
            {"rep": "ABSOLUTE", "type": "NON_EEF", "format": "DEFAULT", "state_key": None}
            for _ in ACTION]
    return out


def messages(rev: str) -> dict[str, object]:
    """Every sample of one revision except the modality config: name → message."""
    out: dict[str, object] = {
        "ping.request": {"endpoint": "ping"},
        "ping.reply": {"status": "ok", "message": "Server is running"},
        "error.reply": {"error": "Unknown endpoint: mail_info"},
    }
    if rev == "n1.5":
        flat = {**{f"video.{k}": image(i) for i, k in enumerate(CAMERAS)},
                **{f"state.{k}": state(i, d) for i, (k, d) in enumerate(STATE.items())},
                N15_LANGUAGE: [INSTRUCTION]}
        single = {**{f"video.{k}": image(i, False) for i, k in enumerate(CAMERAS)},
                  **{f"state.{k}": state(i, d, False) for i, (k, d) in enumerate(STATE.items())},
                  N15_LANGUAGE: np.array(INSTRUCTION)}
        out.update({
            "get_action.request": {"endpoint": "get_action", "data": flat},
            "get_action.request.unbatched": {"endpoint": "get_action", "data": single},
            "get_action.reply": {f"action.{k}": action(i, d)
                                 for i, (k, d) in enumerate(ACTION.items())},
            "get_action.reply.unbatched": {f"action.{k}": action(i, d, False)
                                           for i, (k, d) in enumerate(ACTION.items())},
        })
    else:
        obs = {"video": {k: image(i) for i, k in enumerate(CAMERAS)},
               "state": {k: state(i, d) for i, (k, d) in enumerate(STATE.items())},
               "language": {N16_LANGUAGE: [[INSTRUCTION]]}}
        out.update({
            "get_action.request": {"endpoint": "get_action",
                                   "data": {"observation": obs, "options": None}},
            "get_action.reply": [{k: action(i, d) for i, (k, d) in enumerate(ACTION.items())},
                                 {}],
            "reset.request": {"endpoint": "reset", "data": {"options": None}},
            "reset.reply": {},
        })
    return out
