"""Arms files: benchmark arms declared as data, not code (paper §5, DESIGN.md "Arms").

An arms file is YAML::

    arms:
      - name: MINT
        policy: {name: reference, config: {checkpoint: mvft}}
        query_interval: 8          # control steps between queries (Table 5)
        horizon: 16                # optional: action horizon h the policy must declare
        seed: 0                    # optional: overrides the run seed for this arm
        routes:                    # optional; no route for a role = the role stays missing
          wrist:        {predictor: {name: flow}, gate: {name: flow}}
          third_person: {predictor: {name: persistworld}, gate: {name: world-model}}
          all_vision:   {predictor: {name: flow}, gate: {name: flow}}   # each role under B
        faults: ["blackout:wrist@0.3"]   # optional auxiliary schedules (diagnostic)
        deadlines: {policy: 120, predictor: 120, gate: 30, env: 120}   # optional, seconds

Every error names the arm and the field, e.g.
``arm 'MINT': routes.wrist.gate.name: unknown gate 'flw'. Did you mean 'flow'?``
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError, field_validator

from .errors import MailError
from .plugins import validation_summary
from .schedules import FaultSchedule
from .types import FrozenModel, Role

__all__ = ["ArmsError", "PluginRef", "RouteSpec", "Routes", "Deadlines", "Arm", "load_arms",
           "parse_arms", "check_arms", "plugin_refs"]


class ArmsError(MailError, ValueError):
    """An arms file is invalid; the message names the file, the arm and the field."""


class PluginRef(FrozenModel):
    """A registered plugin and its keyword config."""

    name: str = Field(min_length=1)
    config: dict[str, Any] = Field(default_factory=dict)


class RouteSpec(FrozenModel):
    """One route: a predictor and its gate (thresholds go in the gate's config)."""

    predictor: PluginRef
    gate: PluginRef

    @property
    def label(self) -> str:
        return f"{self.predictor.name}/{self.gate.name}"


class Routes(FrozenModel):
    """Routes per visual role; ``all_vision`` serves each lost role under condition B."""

    wrist: RouteSpec | None = None
    third_person: RouteSpec | None = None
    all_vision: RouteSpec | None = None

    def for_role(self, role: Role) -> RouteSpec | None:
        return getattr(self, role.value)

    def items(self):
        return [(k, getattr(self, k)) for k in ("wrist", "third_person", "all_vision")
                if getattr(self, k) is not None]


class Deadlines(FrozenModel):
    """Seconds one call of a plugin may take during a rollout (``null``: no limit).

    A call that overruns errors its rollout with a message naming the plugin, the call and
    the deadline, and the worker that ran it is replaced; the run goes on. Outcomes do not
    depend on deadlines, so they are not part of the arm's digest.

    Attributes:
        policy: ``reset``, ``act`` (a remote policy's first query may compile: be generous).
        predictor: ``start``, ``predict``.
        gate: ``check``.
        env: ``reset``, ``step``, ``render`` and the env's other calls.
    """

    policy: float | None = Field(120.0, gt=0)
    predictor: float | None = Field(120.0, gt=0)
    gate: float | None = Field(30.0, gt=0)
    env: float | None = Field(120.0, gt=0)


class Arm(FrozenModel):
    """One benchmark arm: a policy configuration plus its routes and serving cadence.

    Attributes:
        name: the reporting key (unique within a file).
        policy: the registered policy and its config (e.g. the checkpoint).
        query_interval: control steps between policy queries (Table 5: 8).
        horizon: the action horizon h the policy must declare (``None``: whatever it declares).
        seed: run seed for this arm; ``None`` uses the run's seed. Paired comparisons need
            arms that share a seed.
        routes: route per role.
        faults: auxiliary fault schedules to run for this arm besides the nine cells.
        deadlines: how long each plugin call may take (a hung plugin errors its rollout).
        cameras: per task, policy camera name → the env camera that feeds it, for suites
            whose tasks name their cameras differently (``{PickPlaceCan: {sideview:
            frontview}}``); see ``mail_sdk.bench.cameras``.
        description: free text for reports.
    """

    name: str = Field(min_length=1)
    policy: PluginRef
    query_interval: int = Field(8, gt=0)
    horizon: int | None = Field(None, gt=0)
    seed: int | None = None
    routes: Routes = Field(default_factory=Routes)
    faults: tuple[str, ...] = ()
    deadlines: Deadlines = Field(default_factory=Deadlines)
    cameras: dict[str, dict[str, str]] = Field(default_factory=dict)
    description: str = ""

    @field_validator("faults")
    @classmethod
    def _faults(cls, v: tuple[str, ...]) -> tuple[str, ...]:

        return tuple(FaultSchedule.parse(s).name for s in v)

    @property
    def digest(self) -> str:
        """A hash of everything that affects this arm's outcomes (checked on resume)."""
        d = self.model_dump(mode="json", exclude={"description", "deadlines"})
        return hashlib.blake2b(json.dumps(d, sort_keys=True).encode(), digest_size=8).hexdigest()


def parse_arms(data: Any, source: str = "<arms>") -> list[Arm]:
    """Validate arms from already-parsed YAML (a mapping with ``arms:`` or a list)."""
    if isinstance(data, dict):
        extra = sorted(set(data) - {"arms"})
        if extra:
            raise ArmsError(f"{source}: unknown top-level key(s) {extra}; expected 'arms:'")
        data = data.get("arms")
    if not isinstance(data, list) or not data:
        raise ArmsError(f"{source}: expected a non-empty list of arms under 'arms:'")
    arms: list[Arm] = []
    seen: dict[str, int] = {}
    for i, raw in enumerate(data):
        named = isinstance(raw, dict) and isinstance(raw.get("name"), str)
        label = f"arm {raw['name']!r}" if named else f"arm #{i + 1}"
        if not isinstance(raw, dict):
            raise ArmsError(f"{source}: {label}: expected a mapping, got {type(raw).__name__}")
        try:
            arm = Arm.model_validate(raw)
        except ValidationError as e:
            raise ArmsError(f"{source}: {label}: {validation_summary(e)}") from None
        if arm.name in seen:
            raise ArmsError(f"{source}: {label}: name is used by arm #{seen[arm.name] + 1} too")
        seen[arm.name] = i
        arms.append(arm)
    return arms


def load_arms(path: str | Path) -> list[Arm]:
    """Load and validate an arms file (schema only; see ``check_arms`` for plugin names).

    Raises:
        ArmsError: naming the file, the arm and the field.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ArmsError(f"cannot read arms file {str(p)!r}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ArmsError(f"{p}: not UTF-8 text (byte {e.start}: {e.reason}); save the arms file "
                        "as UTF-8") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ArmsError(f"{p}: not valid YAML: {e}") from None
    return parse_arms(data, str(p))


def check_arms(arms: list[Arm], manager=None) -> None:
    """Check that every named plugin is registered and every config validates.

    Raises:
        ArmsError: e.g. ``arm 'MINT': routes.wrist.gate.name: unknown gate 'flw'. Did you
            mean 'flow'?``
    """
    from .plugins import PluginError, get_manager

    m = manager or get_manager()

    def check(arm: Arm, where: str, kind: str, ref: PluginRef) -> None:
        try:
            entry = m.get(kind, ref.name)
        except PluginError as e:
            raise ArmsError(f"arm {arm.name!r}: {where}.name: {e}") from None
        try:
            model = entry.config_model()
        except PluginError as e:
            raise ArmsError(f"arm {arm.name!r}: {where}.name: {e}") from None
        if model is None:
            return
        try:
            model.model_validate(ref.config)
        except ValidationError as e:
            raise ArmsError(f"arm {arm.name!r}: "
                            f"{validation_summary(e, prefix=f'{where}.config.')}") from None

    for arm in arms:
        for where, kind, ref in plugin_refs(arm):
            check(arm, where, kind, ref)


def plugin_refs(arm: Arm) -> list[tuple[str, str, PluginRef]]:
    """(field, kind, ref) of every plugin an arm names, policy first."""
    refs = [("policy", "policies", arm.policy)]
    for role, spec in arm.routes.items():
        refs += [(f"routes.{role}.predictor", "predictors", spec.predictor),
                 (f"routes.{role}.gate", "gates", spec.gate)]
    return refs
