"""The vocabulary of MAIL-Bench (paper §3): roles, conditions, cells, frames, observations.

Data only: pydantic models, frozen, ``extra="forbid"``. Arrays are validated for dtype and
shape and stored read-only, so nothing downstream (a predictor, a gate) can edit a frame
that another component will see.
"""

from __future__ import annotations

import enum
import math
import numbers
from fractions import Fraction
from typing import Any, Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "FrozenModel", "ONSETS", "CELLS", "Role", "Condition", "Cell", "Provenance", "CameraSpec", "Frame",
    "Observation", "ActionChunk", "onset_step",
]

ONSETS: tuple[float, ...] = (0.30, 0.45, 0.60)
"""Onset fractions f of the policy's own healthy completion time (§3.1)."""


class FrozenModel(BaseModel):
    """The one base of the SDK's data: frozen, ``extra="forbid"``, numpy fields allowed.

    Plugins derive their configs and records from it too, so every config error reads alike.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class Role(str, enum.Enum):
    """The visual role a camera plays; loss is applied per role, not per device."""

    WRIST = "wrist"
    THIRD_PERSON = "third_person"


class Condition(str, enum.Enum):
    """Availability condition: healthy, wrist / third-person / all vision missing."""

    H = "H"
    W = "W"
    T = "T"
    B = "B"

    @property
    def lost_roles(self) -> frozenset[Role]:
        return {
            Condition.H: frozenset(),
            Condition.W: frozenset({Role.WRIST}),
            Condition.T: frozenset({Role.THIRD_PERSON}),
            Condition.B: frozenset({Role.WRIST, Role.THIRD_PERSON}),
        }[self]


class Cell(FrozenModel):
    """One interruption setting: a condition and an onset fraction (e.g. ``W30``)."""

    condition: Condition
    onset: float

    @model_validator(mode="after")
    def _check(self) -> "Cell":
        if self.condition is Condition.H:
            raise ValueError("the healthy condition is the reference, not an interruption cell")
        if not 0.0 < self.onset < 1.0:
            raise ValueError(f"onset fraction must lie in (0, 1), got {self.onset}")
        return self

    @property
    def name(self) -> str:
        return f"{self.condition.value}{round(self.onset * 100):02d}"

    @classmethod
    def parse(cls, name: str) -> "Cell":
        """``"W30"`` → Cell(W, 0.30)."""
        try:
            return cls(condition=Condition(name[0].upper()), onset=int(name[1:]) / 100)
        except (ValueError, IndexError) as e:
            known = ", ".join(c.name for c in CELLS)
            raise ValueError(f"unknown cell {name!r}; cells are {known}") from e

    def __str__(self) -> str:
        return self.name


CELLS: tuple[Cell, ...] = tuple(
    Cell(condition=c, onset=f) for c in (Condition.W, Condition.T, Condition.B) for f in ONSETS
)
"""The nine interruption settings W30 … B60, in the paper's column order."""


def onset_step(f: float, t_healthy: int, t_max: int) -> int:
    """T_f = min(T_max − 1, ⌊f · T_healthy + 0.5⌋)  (eq. 1).

    Computed in exact rational arithmetic so a product that is exactly x.5 rounds up on
    every platform (0.45 is not representable in binary floating point).

    Args:
        f: onset fraction, in (0, 1].
        t_healthy: completion step T_healthy of the healthy rollout, ≥ 1.
        t_max: the task's horizon T_max, ≥ 1.

    Raises:
        ValueError: an argument is out of range or not finite; the message names it.
    """
    for name, value in (("f", f), ("t_healthy", t_healthy), ("t_max", t_max)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value):
            raise ValueError(f"onset_step: {name} must be a finite number, got {value!r}")
    if not 0 < f <= 1:
        raise ValueError(f"onset_step: onset fraction f must lie in (0, 1], got {f!r}")
    for name, value in (("t_healthy", t_healthy), ("t_max", t_max)):
        if value != int(value) or value < 1:
            raise ValueError(f"onset_step: {name} must be a whole number of steps ≥ 1, "
                             f"got {value!r}")
    exact = Fraction(f).limit_denominator(10_000) * t_healthy + Fraction(1, 2)
    return min(t_max - 1, math.floor(exact))


class Provenance(str, enum.Enum):
    """Where the pixels the policy sees came from."""

    CAMERA = "camera"
    PREDICTED = "predicted"
    MISSING = "missing"


class CameraSpec(FrozenModel):
    """A camera: its name in the environment, its role, its image shape (H, W)."""

    name: str
    role: Role
    height: int = Field(128, gt=0)
    width: int = Field(128, gt=0)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.height, self.width, 3)

    def check_pixels(self, pixels: np.ndarray, where: str = "") -> None:
        """Raise ``ValueError`` naming this camera if ``pixels`` is not a uint8 H×W×3 image."""
        if pixels.dtype != np.uint8 or pixels.shape != self.shape:
            at = f" ({where})" if where else ""
            raise ValueError(
                f"camera {self.name!r}{at}: expected uint8 image of shape {self.shape}, "
                f"got {pixels.dtype} {tuple(pixels.shape)}"
            )


class Frame(FrozenModel):
    """One camera's input at one policy query.

    A missing frame carries no pixels (``None``), never a black or frozen image: how a
    given backbone encodes absence is its adapter's business.
    """

    camera: str
    pixels: np.ndarray | None
    provenance: Provenance
    step: int = Field(ge=0)

    @field_validator("pixels", mode="before")
    @classmethod
    def _pixels(cls, v: Any, info) -> np.ndarray | None:
        if v is None:
            return None
        a = np.asarray(v)
        cam = info.data.get("camera", "?")
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"camera {cam!r}: pixels must be uint8 HxWx3, got {a.dtype} {a.shape}")
        return _readonly(a)

    @model_validator(mode="after")
    def _missing_has_no_pixels(self) -> "Frame":
        if (self.provenance is Provenance.MISSING) != (self.pixels is None):
            raise ValueError(
                f"camera {self.camera!r}: a missing frame carries no pixels and every other "
                f"frame does (provenance={self.provenance.value}, "
                f"pixels={'None' if self.pixels is None else self.pixels.shape})"
            )
        return self

    @property
    def available(self) -> bool:
        """The availability flag m̄ the policy sees (eq. 5): 1 for real or predicted pixels."""
        return self.pixels is not None

    @classmethod
    def missing(cls, camera: str, step: int) -> "Frame":
        return cls(camera=camera, pixels=None, provenance=Provenance.MISSING, step=step)


class Observation(FrozenModel):
    """What a policy receives at a query: frames by camera, proprioception, instruction."""

    frames: dict[str, Frame]
    proprio: np.ndarray
    instruction: str
    step: int = Field(ge=0, description="control step of the query")
    query: int = Field(ge=0, description="query index q")
    proprio_path: np.ndarray | None = Field(
        None, description="proprio after each control step since the previous query, "
                          "(k, proprio_dim), its last row this query's ``proprio``; None where "
                          "the runtime did not record it")

    @field_validator("proprio", mode="before")
    @classmethod
    def _proprio(cls, v: Any) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.ndim != 1:
            raise ValueError(f"proprio must be a 1-D vector, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"proprio must be finite; non-finite at indices {bad}")
        return _readonly(a)

    @field_validator("proprio_path", mode="before")
    @classmethod
    def _proprio_path(cls, v: Any) -> np.ndarray | None:
        # Motion budgets integrate the path at control rate, not the chord between queries.
        if v is None:
            return None
        a = np.asarray(v, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] == 0:
            raise ValueError(f"proprio_path must be (k ≥ 1, proprio_dim), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("proprio_path must be finite")
        return _readonly(a)

    @model_validator(mode="after")
    def _frames_keyed_by_camera(self) -> "Observation":
        for key, frame in self.frames.items():
            if key != frame.camera:
                raise ValueError(f"frames[{key!r}] holds a frame of camera {frame.camera!r}")
        if self.proprio_path is not None and self.proprio_path.shape[1] != self.proprio.shape[0]:
            raise ValueError(f"proprio_path rows have {self.proprio_path.shape[1]} entries, "
                             f"proprio has {self.proprio.shape[0]}")
        return self

    def availability(self) -> dict[str, bool]:
        return {name: f.available for name, f in self.frames.items()}

    def proprio_at(self, indices: "tuple[int, ...] | list[int] | None") -> np.ndarray:
        """``proprio[indices]`` in that order (all of it for ``None``): how an adapter's
        ``state_indices`` pick a backbone's state. ``ValueError`` if one is out of range."""
        if indices is None:
            return self.proprio
        if indices and max(indices) >= self.proprio.shape[0]:
            raise ValueError(f"state_indices reach {max(indices)} but proprio has "
                             f"{self.proprio.shape[0]} entries")
        return self.proprio[list(indices)]

    def check(self, cameras: "tuple[CameraSpec, ...] | list[CameraSpec]") -> None:
        """Raise ``ValueError`` unless the frames are exactly ``cameras`` with their shapes."""
        want = {c.name for c in cameras}
        if set(self.frames) != want:
            raise ValueError(
                f"observation cameras {sorted(self.frames)} differ from declared {sorted(want)}"
            )
        for c in cameras:
            px = self.frames[c.name].pixels
            if px is not None:
                c.check_pixels(px, f"query {self.query}")


class ActionChunk(FrozenModel):
    """A chunk of ``h`` actions, shape (h, action_dim), finite floats, plus metadata."""

    actions: np.ndarray
    metadata: Mapping[str, Any] = Field(default_factory=dict)

    @field_validator("actions", mode="before")
    @classmethod
    def _actions(cls, v: Any) -> np.ndarray:
        a = np.asarray(v)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"actions must be numeric, got dtype {a.dtype}")
        a = a.astype(np.float64, copy=False)
        if a.ndim != 2 or a.shape[0] == 0:
            raise ValueError(f"actions must have shape (h, action_dim) with h ≥ 1, got {a.shape}")
        if not np.all(np.isfinite(a)):
            rows = sorted(set(np.argwhere(~np.isfinite(a))[:, 0].tolist()))
            raise ValueError(f"actions must be finite; NaN/inf in rows {rows}")
        return _readonly(a)

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[0])
