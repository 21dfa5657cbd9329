"""Gate semantics of Table 5 / Appendix B: tenancy, cap, each threshold in both directions.

The gates are pure functions of their inputs (ρ_q, eq:reliability); irreversibility
(c_q = c_{q-1} ∧ ρ_q, eq. 9) is the router's and is not tested here.
"""

from __future__ import annotations

import math

import pytest

from mail_sdk import Role, Verdict
from mail_sdk.cli import main as mail_main
from mail_sdk.constants import TABLE5
from mail_sdk.plugins import PluginError, make_gate
from mail_gates.flow import FlowGate
from mail_gates.world_model import WorldModelGate

W, T = Role.WRIST, Role.THIRD_PERSON
GOOD_FLOW = {"flow_confidence": 0.5, "motion_translation": 0.01, "motion_rotation": 0.01}
GOOD_WM = {"wrist_consistency": 0.05, "visual_change": 0.02, "moving": 1.0, "ood_fraction": 0.0}


def flow(diag, role=W, steps=64, gate=None):
    return (gate or FlowGate()).check(diag, role=role, steps_since_onset=steps, generations=0)


def wm(diag, generations=1, gate=None):
    return (gate or WorldModelGate()).check(diag, role=T, steps_since_onset=0,
                                            generations=generations)


# -- defaults ---------------------------------------------------------------------------------

def test_defaults_are_table5():
    f, w = FlowGate().config, WorldModelGate().config
    assert (f.min_flow_confidence_wrist, f.min_flow_confidence_third_person) == (0.05, 0.08)
    assert (f.wrist_translation_budget, f.wrist_rotation_budget) == (0.15, 0.70)
    assert (f.third_person_translation_budget, f.third_person_rotation_budget) == (0.30, 0.70)
    assert f.min_tenancy == 64
    assert (w.max_wrist_consistency, w.max_visual_change, w.min_visual_change_moving) == \
        (0.20, 0.35, 0.002)
    assert (w.max_ood_fraction, w.generation_cap, w.generation_cap_steps) == (0.35, 8, 64)
    # Gate configs derive from the one place the constants live.
    assert f.model_dump() == TABLE5.flow.model_dump()
    assert w.model_dump() == TABLE5.world_model.model_dump()


# -- flow gate: tenancy -----------------------------------------------------------------------

BAD_FLOW = {"flow_confidence": 0.0, "motion_translation": 5.0, "motion_rotation": 5.0}


@pytest.mark.parametrize("role", [W, T])
@pytest.mark.parametrize("steps", [0, 1, 8, 63])
def test_flow_gate_accepts_unconditionally_during_tenancy(role, steps):
    assert flow(BAD_FLOW, role, steps) == Verdict(accept=True)
    assert flow({}, role, steps).accept  # not even the diagnostics are needed yet


@pytest.mark.parametrize("role", [W, T])
def test_flow_gate_checks_from_min_tenancy_on(role):
    v = flow(BAD_FLOW, role, 64)
    assert not v.accept
    assert v.failed == ("flow_confidence", "motion_translation", "motion_rotation")


def test_flow_gate_has_no_upper_limit():
    assert flow(GOOD_FLOW, W, 10_000).accept
    assert flow(GOOD_FLOW, T, 10_000).accept


def test_flow_gate_tenancy_is_configurable():
    g = FlowGate(FlowGate.Config(min_tenancy=16))
    assert g.check(BAD_FLOW, role=W, steps_since_onset=15, generations=0).accept
    assert not g.check(BAD_FLOW, role=W, steps_since_onset=16, generations=0).accept


# -- flow gate: each threshold, both directions, per role ------------------------------------

@pytest.mark.parametrize("role,key,ok,bad", [
    (W, "flow_confidence", 0.05, 0.0499),
    (T, "flow_confidence", 0.08, 0.0799),
    (W, "motion_translation", 0.15, 0.1501),      # end-effector + base budget
    (T, "motion_translation", 0.30, 0.3001),      # base budget
    (W, "motion_rotation", 0.70, 0.7001),
    (T, "motion_rotation", 0.70, 0.7001),
])
def test_flow_gate_threshold_both_directions(role, key, ok, bad):
    assert flow({**GOOD_FLOW, key: ok}, role) == Verdict(accept=True)
    v = flow({**GOOD_FLOW, key: bad}, role)
    assert v == Verdict(accept=False, failed=(key,))


def test_flow_gate_roles_have_different_budgets():
    # 0.2 m is inside the third-person (base) budget and outside the wrist one.
    d = {**GOOD_FLOW, "motion_translation": 0.2}
    assert flow(d, T).accept and flow(d, W).failed == ("motion_translation",)
    # confidence 0.06 passes the wrist minimum (0.05) but not the third-person one (0.08).
    d = {**GOOD_FLOW, "flow_confidence": 0.06}
    assert flow(d, W).accept and flow(d, T).failed == ("flow_confidence",)


@pytest.mark.parametrize("value", [math.nan, math.inf, None, "high"])
def test_flow_gate_non_finite_or_missing_diagnostic_fails(value):
    d = {**GOOD_FLOW, "flow_confidence": value}
    assert flow(d).failed == ("flow_confidence",)
    d = {k: v for k, v in GOOD_FLOW.items() if k != "motion_rotation"}
    assert flow(d).failed == ("motion_rotation",)


def test_flow_gate_is_pure():
    g = FlowGate()
    assert not flow(BAD_FLOW, gate=g).accept
    assert flow(GOOD_FLOW, gate=g).accept  # a rejection leaves no state behind


def test_flow_gate_bad_inputs_name_the_cause():
    with pytest.raises(ValueError, match="flow gate: unknown role 'elbow'"):
        flow(GOOD_FLOW, role="elbow")
    with pytest.raises(ValueError, match="flow gate: steps_since_onset must be a non-negative"):
        flow(GOOD_FLOW, steps=-1)
    assert flow(GOOD_FLOW, role="third_person").accept  # the role's value works too


# -- world-model gate -------------------------------------------------------------------------

@pytest.mark.parametrize("key,ok,bad,name", [
    ("wrist_consistency", 0.20, 0.2001, "wrist_consistency"),
    ("visual_change", 0.35, 0.3501, "visual_change"),
    ("visual_change", 0.002, 0.0019, "visual_change_moving"),   # moving = 1 in GOOD_WM
    ("ood_fraction", 0.35, 0.3501, "ood_fraction"),
])
def test_world_model_gate_threshold_both_directions(key, ok, bad, name):
    assert wm({**GOOD_WM, key: ok}) == Verdict(accept=True)
    assert wm({**GOOD_WM, key: bad}) == Verdict(accept=False, failed=(name,))


def test_world_model_min_visual_change_applies_only_while_moving():
    still = {**GOOD_WM, "moving": 0.0, "visual_change": 0.0}
    assert wm(still).accept
    assert wm({**still, "moving": 1.0}).failed == ("visual_change_moving",)


def test_world_model_gate_checks_the_first_block():
    # No tenancy: the very first generated block is rejected when it is inconsistent.
    v = WorldModelGate().check({**GOOD_WM, "wrist_consistency": 0.9}, role=T,
                               steps_since_onset=0, generations=1)
    assert v == Verdict(accept=False, failed=("wrist_consistency",))


@pytest.mark.parametrize("blocks,accept", [(1, True), (7, True), (8, True), (9, False),
                                           (50, False)])
def test_world_model_generation_cap(blocks, accept):
    v = wm(GOOD_WM, generations=blocks)
    assert v.accept is accept
    assert v.failed == (() if accept else ("generation_cap",))


def test_world_model_gate_configurable_cap():
    g = WorldModelGate(WorldModelGate.Config(generation_cap=2))
    assert wm(GOOD_WM, 2, gate=g).accept and wm(GOOD_WM, 3, gate=g).failed == ("generation_cap",)


def test_world_model_missing_diagnostics_all_fail():
    v = wm({})
    assert not v.accept
    assert v.failed == ("wrist_consistency", "visual_change", "moving", "ood_fraction")


def test_world_model_config_rejects_an_empty_visual_change_range():
    with pytest.raises(ValueError, match="min_visual_change_moving .* exceeds max_visual_change"):
        WorldModelGate.Config(min_visual_change_moving=0.5)


# -- registration, config through the registry, the checker ----------------------------------

def test_registered_and_configurable_through_the_registry(manager):
    g = make_gate("flow", min_tenancy=32, min_flow_confidence_wrist=0.2)
    assert isinstance(g, FlowGate) and g.config.min_tenancy == 32
    assert not g.check({**GOOD_FLOW, "flow_confidence": 0.1}, role=W, steps_since_onset=32,
                       generations=0).accept
    assert isinstance(make_gate("world-model"), WorldModelGate)
    with pytest.raises(PluginError, match="gate 'flow'.*min_tenancy: Input should be greater"):
        make_gate("flow", min_tenancy=-1)
    with pytest.raises(PluginError, match="gate 'flow'.*tenancy: unknown field"):
        make_gate("flow", tenancy=3)


@pytest.mark.parametrize("name", ["flow", "world-model"])
def test_mail_check_gate_passes(manager, capsys, name):
    assert mail_main(["check", "gate", name]) == 0
    assert "all checks passed" in capsys.readouterr().out
