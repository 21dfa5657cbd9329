"""The world-model backend contract: one call that generates a block of multi-view frames.

The adapter (:mod:`mail_persistworld.predictor`) owns everything eq. 7 (eq:wm) needs around
the model — view order and resizing, the rollout memory and its history-frame selection, the
action-chunk → state conversion, normalisation and the out-of-domain fraction, diagnostics.
A backend only generates (and may define ``reset()``, called at every ``start``, to restart
its sampling seeds per episode). Its call mirrors Ctrl-World's ``forward_wm``::

    generate(current, history, action_cond, text, available) -> block

- ``current``: (V, H, W, 3) uint8, the memory's newest frame M_{q−1}[−1], views in slot order;
- ``history``: (num_history, V, H, W, 3) uint8, frames picked from memory by ``history_idx``;
- ``action_cond``: (num_history + num_frames, state_dim) float32 in [−1, 1], the normalised
  states of the history frames followed by the block's future states (row ``num_history`` is
  the state at ``current``);
- ``text``: the instruction g, or None when the model is not text-conditioned;
- ``available``: (V,) bool, which slots hold a camera. A slot is absent when the policy does
  not use a camera of that slot's role (the benchmark renders only the policy's cameras); its
  pixels are zeros. Only a backend whose spec sets ``absent_views`` is ever given one;
- returns (num_frames, V, H, W, 3) uint8; frame j is 1/frame_hz·j seconds after ``current``
  (absent slots are ignored).

Slots: a backend may fix the role of each slot (``view_roles``, e.g. Ctrl-World's exterior 1,
exterior 2, wrist = third-person, third-person, wrist); the adapter then fills each slot with
the next camera of that role, in env order, among the cameras the policy is given.

Backends: ``ctrl-world`` (the real PersistWorld / Ctrl-World pipeline, GPU), ``stand-in`` (a
tiny deterministic numpy model exercising the adapter here), ``tiny`` (the small trainable
CPU world model, when its checkpoint is shipped), or any ``"package.module:Class"``. A class
with a nested pydantic ``Config`` receives the validated ``backend_config``.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from mail_sdk.plugins import PluginError, validation_summary
from mail_sdk.types import Role

__all__ = ["BackendSpec", "WorldModelBackend", "BackendUnavailable", "BackendConfigError",
           "BACKENDS", "make_backend"]


class BackendUnavailable(PluginError):
    """The backend's model or its dependencies are not installed here; says what to install."""


class BackendConfigError(PluginError, ValueError):
    """The route's config does not fit its backend (a bad input: also a ValueError)."""


class BackendSpec(BaseModel):
    """What a backend declares: frame size per view, views, history and block length."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    height: int = Field(gt=0, description="per-view frame height the model works at")
    width: int = Field(gt=0)
    num_views: int | None = Field(None, gt=0, description="None: any number of views")
    num_history: int = Field(ge=1, description="history frames per call")
    num_frames: int = Field(ge=1, description="frames generated per call (a block)")
    frame_hz: float = Field(gt=0.0, description="frame rate of a block")
    state_dim: int = Field(7, gt=0)
    state_low: tuple[float, ...] = Field(description="per-dimension 1st percentile (p01)")
    state_high: tuple[float, ...] = Field(description="per-dimension 99th percentile (p99)")
    text_conditioned: bool = False
    view_roles: tuple[Role, ...] | None = Field(
        None, description="role of each slot; None: third-person cameras then the wrist")
    absent_views: bool = Field(False, description="slots may be absent (see `available`)")

    @model_validator(mode="after")
    def _stats(self) -> "BackendSpec":
        if self.view_roles is not None and self.num_views not in (None, len(self.view_roles)):
            raise ValueError(f"backend {self.name!r}: view_roles has {len(self.view_roles)} "
                             f"slots but num_views is {self.num_views}")
        lo, hi = np.asarray(self.state_low), np.asarray(self.state_high)
        if lo.shape != (self.state_dim,) or hi.shape != (self.state_dim,) or np.any(hi <= lo):
            raise ValueError(f"backend {self.name!r}: state_low / state_high must have "
                             f"{self.state_dim} entries with high > low")
        return self


@runtime_checkable
class WorldModelBackend(Protocol):
    """A world model behind the adapter (see the module docstring for the call)."""

    spec: BackendSpec

    def generate(self, current: np.ndarray, history: np.ndarray, action_cond: np.ndarray,
                 text: str | None, available: np.ndarray) -> np.ndarray: ...


BACKENDS: dict[str, str] = {
    "ctrl-world": "mail_persistworld.ctrl_world:CtrlWorldBackend",
    "stand-in": "mail_persistworld.stand_in:StandInBackend",
    "tiny": "mail_persistworld.tiny:TinyWorldModelBackend",
}


def make_backend(name: str, config: dict[str, Any]) -> WorldModelBackend:
    """Instantiate a backend by alias or ``"package.module:Class"`` with its config.

    Raises:
        BackendConfigError: unknown alias, unimportable class or invalid config, naming which.
    """
    target = BACKENDS.get(name, name)
    module, _, attr = target.partition(":")
    if not attr:
        raise BackendConfigError(f"unknown world-model backend {name!r}: use one of "
                         f"{', '.join(sorted(BACKENDS))} or 'package.module:Class'")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise BackendConfigError(f"world-model backend {name!r}: cannot import {target!r}: "
                         f"{type(e).__name__}: {e}") from e
    cfg_model = getattr(cls, "Config", None)
    if isinstance(cfg_model, type) and issubclass(cfg_model, BaseModel):
        try:
            cfg = cfg_model.model_validate(config)
        except ValidationError as e:
            raise BackendConfigError(f"world-model backend {name!r}: invalid backend_config: "
                                     f"{validation_summary(e)}") from None
        backend = cls(cfg)
    else:
        backend = cls(**config)
    if not isinstance(backend, WorldModelBackend) or not isinstance(
            getattr(backend, "spec", None), BackendSpec):
        raise BackendConfigError(
            f"world-model backend {name!r}: {type(backend).__name__} needs a BackendSpec `spec` "
            "and a generate(current, history, action_cond, text, available) method")
    return backend
