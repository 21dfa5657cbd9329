"""How an observation maps onto GR00T modality keys, and ``action.*`` back onto a vector.

GR00T names inputs by modality and key: ``video.<key>`` (uint8 (B, T, H, W, 3)),
``state.<key>`` ((B, T, d)), a language key (N1.5 flat: ``[instruction]`` per batch item;
N1.6 nested: ``{"language": {key: [[instruction]]}}``), and answers ``action.<key>``
((B, H, d), or (H, d) unbatched). A :class:`GrootLayout` says which camera is which video
key, which slice of proprio is which state key, and in which order the ``action.*`` parts
are concatenated into the environment's flat action vector.

Missing cameras: a zero image plus the flag under ``availability.<video key>`` (bool
(B, T); nested: ``{"availability": {key: …}}``), read by a MINT-patched server or
``mail serve``.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from mail_sdk import CameraSpec, FrozenModel, PolicySpec, Role

__all__ = ["StateSlice", "ActionPart", "GrootLayout", "ROBOCASA365", "ROBOCASA365_CAMERAS",
           "AVAILABILITY", "EPISODE_KEY", "mail_layout"]

AVAILABILITY = "availability"
"""Modality name of the per-camera availability flags."""
EPISODE_KEY = "mail.episode"
"""Flat key (N1.5 requests) / ``options["mail"]`` (N1.6) of episode info for `mail serve`."""


class StateSlice(FrozenModel):
    """State key ``key`` is ``proprio[start:stop]`` (``stop=None``: to the end)."""

    key: str
    start: int = Field(0, ge=0)
    stop: int | None = None

    @model_validator(mode="after")
    def _order(self) -> "StateSlice":
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(f"state {self.key!r}: stop {self.stop} must exceed start {self.start}")
        return self


class ActionPart(FrozenModel):
    """``action.<key>`` contributes ``dim`` consecutive entries of the flat action."""

    key: str
    dim: int = Field(gt=0)
    binary: bool = Field(False, description="+1 where >= 0.5, else -1: a binary-normalised "
                         "command (RoboCasa's gripper and control mode)")


class GrootLayout(FrozenModel):
    """Camera → video key, proprio slices → state keys, ``action.*`` order and dims."""

    video: dict[str, str] = Field(description="camera name → video key (no 'video.' prefix)")
    state: tuple[StateSlice, ...]
    action: tuple[ActionPart, ...] = Field(description="in the env's action order")
    language: str = "annotation.human.action.task_description"
    horizon: int = Field(16, gt=0, description="chunk length H the server returns")

    @property
    def action_dim(self) -> int:
        return sum(p.dim for p in self.action)


ROBOCASA365_CAMERAS = tuple(  # 256²: robocasa's gym wrapper's renders
    CameraSpec(name=n, role=r, height=256, width=256)
    for n, r in (("robot0_agentview_left", Role.THIRD_PERSON),
                 ("robot0_agentview_right", Role.THIRD_PERSON),
                 ("robot0_eye_in_hand", Role.WRIST)))

ROBOCASA365 = GrootLayout(
    video={c.name: c.name for c in ROBOCASA365_CAMERAS},
    # 16-D proprio in RoboCasa365 dataset order (PandaOmron_modality.json "state").
    state=(StateSlice(key="base_position", start=0, stop=3),
           StateSlice(key="base_rotation", start=3, stop=7),
           StateSlice(key="end_effector_position_relative", start=7, stop=10),
           StateSlice(key="end_effector_rotation_relative", start=10, stop=14),
           StateSlice(key="gripper_qpos", start=14, stop=16)),
    # The env (the Kitchen's PandaOmron controller) steps [eef_pos(3), eef_rot(3), gripper(1),
    # base(3), torso(1), mode(1)]; base_motion is base + torso.
    action=(ActionPart(key="end_effector_position", dim=3),
            ActionPart(key="end_effector_rotation", dim=3),
            ActionPart(key="gripper_close", dim=1, binary=True),
            ActionPart(key="base_motion", dim=4),
            ActionPart(key="control_mode", dim=1, binary=True)),
    language="annotation.human.task_description",
    horizon=16,  # GR00T N1.5's h (Table 5)
)
"""The ``robocasa365`` preset: GR00T N1.5 / N1.6 fine-tuned on RoboCasa365 (PandaOmron).

Conventions and their source (robocasa 1.0.1, as installed by envs/robocasa/setup.sh):
video, state and action keys and the state slices are those of
``robocasa/models/assets/groot_dataset_assets/PandaOmron_modality.json``; the language key is
``annotation.human.task_description`` (the modality file's annotation and
``robocasa/wrappers/gym_wrapper.py``, which GR00T's RoboCasa evaluation drives); the action
parts are joined in the env's order and ``gripper_close`` / ``control_mode`` -- binary-
normalised in every N1.5 PandaOmron data config -- become -1 below 0.5 and +1 otherwise, as
``PandaOmronKeyConverter.unmap_action`` does (0 would mean "hold" to the env's gripper).
Stock N1.5 servers have no ``reset`` endpoint, and the client calls none there.
Checked against that code in envs/robocasa/tests/test_presets_upstream.py.
"""


def mail_layout(spec: PolicySpec) -> GrootLayout:
    """The layout ``mail serve`` uses for an SDK policy: cameras by name, one state key
    ``proprio``, one action key ``vector``, language key ``task``."""
    return GrootLayout(video={c.name: c.name for c in spec.cameras},
                       state=(StateSlice(key="proprio", start=0, stop=spec.proprio_dim),),
                       action=(ActionPart(key="vector", dim=spec.action_dim),),
                       language="task", horizon=spec.horizon)
