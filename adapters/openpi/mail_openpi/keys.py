"""Request keys and presets shared by the openpi client and ``mail serve --protocol openpi``.

An openpi request is a dict: one image per camera under the server's key for it (a flat key
such as LIBERO's ``observation/image``, or a path into nested maps such as ALOHA's
``images/cam_high``), the state (one key, or several keys each holding a slice of it, as
DROID's joint and gripper positions), the prompt; the reply carries ``"actions"`` of shape
(H, D). Which keys a server reads is a *preset* (:data:`PRESETS`: ``libero``, ``droid``,
``aloha``, ``robocasa365``) — plain data, so a layout of your own is the same fields written
in the arm's config (``preset: custom``). MAIL adds two keys an upstream openpi policy
ignores (its ``Inputs`` transform picks only its own keys):

* :data:`~mail_openpi.openpi_transform.AVAILABILITY_KEY` (``"observation/availability"``):
  ``{request image key: np.bool_}``; an unavailable camera also travels as a zero image.
* :data:`EPISODE_KEY` (``"mail/episode"``): ``{"id", "seed", "step", "query",
  "provenance"}``, sent only to a ``mail serve`` server, so it can reset the served policy
  with the benchmark seed and replay a query re-sent after a timeout.
"""

from __future__ import annotations

from typing import Any, Mapping, Union

import numpy as np
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mail_sdk import CameraSpec, Role

from .openpi_transform import AVAILABILITY_KEY

__all__ = ["EPISODE_KEY", "METADATA_KEY", "KeyPath", "StateKey", "OpenPIKeys", "PRESETS",
           "key_name", "write_key", "read_key", "is_parts",
           "LIBERO", "DROID", "ALOHA", "ROBOCASA365", "resize_with_pad", "to_declared_image",
           "mail_keys"]

EPISODE_KEY = "mail/episode"
METADATA_KEY = "mail_sdk"
"""Key of the server metadata entry by which a ``mail serve`` server describes itself."""

KeyPath = Union[str, tuple[str, ...]]
"""A request key: flat (``"observation/image"``; openpi keys contain ``/``), or a path into
nested maps (ALOHA's ``("images", "cam_high")`` is ``request["images"]["cam_high"]``)."""


def _path(key: KeyPath) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def key_name(key: KeyPath) -> str:
    """How a key is named in messages and availability flags: the path joined by ``/``."""
    return "/".join(_path(key))


def write_key(request: dict, key: KeyPath, value: Any) -> None:
    *parents, last = _path(key)
    for p in parents:
        request = request.setdefault(p, {})
    request[last] = value


def read_key(request: Mapping, key: KeyPath) -> Any:
    """``request`` at ``key``; ``KeyError`` naming the key and what was there instead."""
    node: Any = request
    for depth, p in enumerate(_path(key)):
        if not isinstance(node, Mapping) or p not in node:
            where = key_name(_path(key)[:depth]) or "the request"
            have = sorted(map(str, node)) if isinstance(node, Mapping) else type(node).__name__
            raise KeyError(f"request has no {key_name(key)!r} ({where} has {have})")
        node = node[p]
    return node


class StateKey(BaseModel):
    """One state key of the request: ``proprio[start:stop]`` (DROID's joint position and
    gripper position are two such keys)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    key: KeyPath
    start: int = Field(ge=0)
    stop: int

    @model_validator(mode="after")
    def _order(self) -> "StateKey":
        if self.stop <= self.start:
            raise ValueError(f"state {key_name(self.key)!r}: stop {self.stop} must exceed "
                             f"start {self.start}")
        return self


class OpenPIKeys(BaseModel):
    """Where each piece of an observation goes in an openpi request."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    images: dict[str, KeyPath] = Field(description="camera name → request key (or path)")
    state: tuple[StateKey, ...] | KeyPath = Field(
        "observation/state", description="one key for the whole state vector, or several "
        "keys each holding a slice of it")
    prompt: str = "prompt"
    actions: str = "actions"
    availability: str | None = Field(AVAILABILITY_KEY, description="None: send no flags")
    channel_first: bool = Field(False, description="images as (3, H, W), as ALOHA sends them")

    def state_parts(self, dim: int) -> tuple[StateKey, ...]:
        """The state keys, a single key covering all ``dim`` entries."""
        if is_parts(self.state):
            return self.state
        return (StateKey(key=self.state, start=0, stop=dim),)


def is_parts(state: Any) -> bool:
    """``OpenPIKeys.state`` is several :class:`StateKey` (not one key or path)."""
    return isinstance(state, tuple) and bool(state) and isinstance(state[0], StateKey)


def mail_keys(cameras: tuple[CameraSpec, ...]) -> OpenPIKeys:
    """The key scheme of ``mail serve``: ``observation/<camera name>`` per camera."""
    return OpenPIKeys(images={c.name: f"observation/{c.name}" for c in cameras})


# A preset is data: the fields of OpenPIPolicy.Config it sets (any of them may be overridden
# in the arm's config; preset: custom gives them all there).

LIBERO = {
    "cameras": (CameraSpec(name="agentview", role=Role.THIRD_PERSON, height=256, width=256),
                CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST, height=256, width=256)),
    "keys": OpenPIKeys(images={"agentview": "observation/image",
                               "robot0_eye_in_hand": "observation/wrist_image"}),
    # eef position (3), axis-angle (3), gripper qpos (2), as openpi's LIBERO client builds it
    "state_dim": 8,
    "action_dim": 7,
    "image_size": 224,
    "replan_steps": 5,  # openpi's examples/libero replan_steps
}
"""``libero``: openpi's ``pi0_libero`` / ``pi05_libero`` servers (``LiberoInputs``)."""

DROID = {
    "cameras": (CameraSpec(name="exterior_image_1_left", role=Role.THIRD_PERSON,
                           height=180, width=320),
                CameraSpec(name="wrist_image_left", role=Role.WRIST, height=180, width=320)),
    "keys": OpenPIKeys(images={"exterior_image_1_left": "observation/exterior_image_1_left",
                               "wrist_image_left": "observation/wrist_image_left"},
                       state=(StateKey(key="observation/joint_position", start=0, stop=7),
                              StateKey(key="observation/gripper_position", start=7, stop=8))),
    "state_dim": 8,
    "action_dim": 8,  # joint velocities (7) + gripper position (DroidOutputs: first 8)
    "image_size": 224,
    "replan_steps": 8,  # openpi's examples/droid open_loop_horizon
}
"""``droid``: openpi's ``pi0_fast_droid`` / ``pi05_droid`` servers (``DroidInputs``)."""

_ALOHA_CAMERAS = {"cam_high": Role.THIRD_PERSON, "cam_low": Role.THIRD_PERSON,
                  "cam_left_wrist": Role.WRIST, "cam_right_wrist": Role.WRIST}
ALOHA = {
    "cameras": tuple(CameraSpec(name=n, role=r, height=480, width=640)
                     for n, r in _ALOHA_CAMERAS.items()),
    "keys": OpenPIKeys(images={n: ("images", n) for n in _ALOHA_CAMERAS}, state="state",
                       channel_first=True),
    "state_dim": 14,  # both arms: joints (6) + gripper (1) each
    "action_dim": 14,
    "image_size": 224,
    "replan_steps": 25,  # openpi's examples/aloha_real action_horizon
}
"""``aloha``: openpi's ``pi0_aloha*`` servers (``AlohaInputs``: nested ``images``, (3, H, W))."""

# RoboCasa365 (PandaOmron), as the RoboCasa benchmark's pi0.5 client and policy transforms
# build it: robocasa-benchmark/openpi @ 5a6beda9ff99da30b4e1b59320f6a32971d7c397,
# examples/robocasa/main.py and src/openpi/policies/robocasa_policy.py (the fork whose
# pi05_pretrain_human300 checkpoint the paper cites; see the preset's docstring for how each
# convention was established).
# The env's proprio is the dataset state (base_pos 0:3, base_quat 3:7, eef_pos_rel 7:10,
# eef_quat_rel 10:14, gripper_qpos 14:16); the client sends
# [eef_pos_rel, eef_quat_rel, base_pos, base_quat, gripper_qpos].
_ROBOCASA365_STATE = (7, 8, 9, 10, 11, 12, 13, 0, 1, 2, 3, 4, 5, 6, 14, 15)

ROBOCASA365 = {
    "cameras": (
        CameraSpec(name="robot0_agentview_left", role=Role.THIRD_PERSON, height=256, width=256),
        CameraSpec(name="robot0_agentview_right", role=Role.THIRD_PERSON, height=256,
                   width=256),
        CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST, height=256, width=256),
    ),
    "keys": OpenPIKeys(images={"robot0_agentview_left": "observation/image",
                               "robot0_agentview_right": "observation/right_image",
                               "robot0_eye_in_hand": "observation/wrist_image"}),
    "state_indices": _ROBOCASA365_STATE,
    "state_dim": 16,
    # The reply's actions[:, :12] are in the env's order (robocasa's ACTION_KEY_ORDERING_HDF5:
    # eef_pos 0:3, eef_rot 3:6, gripper 6, base 7:10, torso 10, mode 11), used as they are;
    # gripper and control mode are thresholded at 0.5 to -1/+1, as robocasa's gym wrapper
    # (PandaOmronKeyConverter.unmap_action) does.
    "action_dim": 12,
    "action_indices": tuple(range(12)),
    "binary_actions": (6, 11),
    "action_horizon": 50,  # pi0.5's h (Table 5); the arm's query_interval (8) decides replanning
    "image_size": 224,
}
"""The ``robocasa365`` preset: the RoboCasa benchmark's pi0.5 (``pi05_pretrain_human300``).

Each convention and where it comes from (upstream: robocasa-benchmark/openpi @ 5a6beda9ff99,
``examples/robocasa/main.py`` (client) and ``src/openpi/policies/robocasa_policy.py``):

* images: 256² renders (the gym wrapper's camera size) resized-with-pad to 224;
  ``observation/image`` = left agentview, ``observation/right_image`` = right agentview,
  ``observation/wrist_image`` = eye-in-hand (the client's keys).
* ``observation/state`` (16): ``robot0_base_to_eef_pos``, ``robot0_base_to_eef_quat``,
  ``robot0_base_pos``, ``robot0_base_quat``, ``robot0_gripper_qpos`` (the client's
  concatenation order), i.e. proprio[7:14] + proprio[0:7] + proprio[14:16].
* actions: ``actions[:, :12]`` in env order, no permutation; gripper (6) and control mode
  (11) mapped to +1 where >= 0.5, else -1 (robocasa's ``unmap_action``). The benchmark
  client replans every 5 of the 50 actions; MAIL-Bench's arms query every 8 (Table 5).

The upstream repository could not be read from this project's machines (it is not in the
code index); the state and action order were taken from three independent public readings of
those two files that agree (each quoting the commit) and from the issue that reported the bug;
the threshold, image size and env action order are checked against robocasa 1.0.1 itself
(envs/robocasa/tests/test_presets_upstream.py).
"""

PRESETS: dict[str, dict] = {"libero": LIBERO, "droid": DROID, "aloha": ALOHA,
                            "robocasa365": ROBOCASA365}
"""Every preset by name (``preset:`` in an arm's policy config)."""


def resize_with_pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize keeping the aspect ratio, then zero-pad to (height, width) — as openpi does.

    Bilinear (PIL), the resized image centred; the result equals
    ``openpi_client.image_tools.resize_with_pad`` for one uint8 H×W×3 image.
    """
    h, w = image.shape[:2]
    if (h, w) == (height, width):
        return image
    ratio = max(w / width, h / height)
    rh, rw = int(h / ratio), int(w / ratio)
    resized = np.asarray(Image.fromarray(image).resize((rw, rh), resample=Image.BILINEAR))
    out = np.zeros((height, width) + image.shape[2:], dtype=image.dtype)
    top, left = max(0, int((height - rh) / 2)), max(0, int((width - rw) / 2))
    out[top:top + rh, left:left + rw] = resized[:height - top, :width - left]
    return out


def to_declared_image(image: Any, cam: CameraSpec, where: str) -> np.ndarray:
    """What openpi's own servers accept, as the camera declares it: uint8 (H, W, 3).

    Float images in [0, 1] become ``uint8(255 * x)`` and (3, H, W) becomes (H, W, 3), as
    openpi's robot Inputs transforms do; a frame of another size (a client's
    :func:`resize_with_pad` to 224², say) has the padding for the declared aspect ratio
    cropped and is resized (bilinear) to the declared size.
    """
    a = np.asarray(image)
    if a.ndim != 3 or 3 not in (a.shape[0], a.shape[-1]):
        raise ValueError(f"{where}: an image is (H, W, 3) or (3, H, W), got {a.shape}")
    if a.dtype.kind == "f":
        a = (255 * a).astype(np.uint8)
    elif a.dtype != np.uint8:
        raise ValueError(f"{where}: image dtype {a.dtype}; openpi images are uint8 or float")
    if a.shape[-1] != 3:
        a = np.ascontiguousarray(a.transpose(1, 2, 0))
    h, w = a.shape[:2]
    if (h, w) == (cam.height, cam.width):
        return a
    ratio = max(cam.width / w, cam.height / h)  # resize_with_pad's placement, inverted
    rh, rw = int(cam.height / ratio), int(cam.width / ratio)
    top, left = max(0, int((h - rh) / 2)), max(0, int((w - rw) / 2))
    inner = a[top:top + rh, left:left + rw]
    return np.asarray(Image.fromarray(inner).resize((cam.width, cam.height),
                                                    resample=Image.BILINEAR))
