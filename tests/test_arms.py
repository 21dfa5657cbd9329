"""Arms files (YAML → pydantic): schema, and errors that name the arm and the field."""

from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict

from mail_sdk import Role
from mail_sdk.arms import ArmsError, check_arms, load_arms, parse_arms
from mail_sdk.hookspecs import hookimpl

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "arms" / "embedded.yaml"


def test_example_file_declares_the_four_standard_arms():
    arms = load_arms(EXAMPLE)
    assert [a.name for a in arms] == ["Base", "Clean FT + prediction", "Missing-view FT", "MINT"]
    ckpt = {a.name: a.policy.config["checkpoint"] for a in arms}
    assert ckpt == {"Base": "base", "Clean FT + prediction": "clean-ft",
                    "Missing-view FT": "mvft", "MINT": "mvft"}
    mint = arms[3]
    assert mint.query_interval == 8 and mint.horizon == 16  # Table 5
    assert mint.routes.for_role(Role.WRIST).label == "flow/flow"
    assert mint.routes.for_role(Role.THIRD_PERSON).label == "tiny-world-model/world-model"
    assert mint.routes.all_vision.label == "flow/flow"
    assert arms[0].routes.items() == [] and arms[2].routes.items() == []


def arm(**over):
    base = {"name": "MINT", "policy": {"name": "p"}}
    base.update(over)
    return base


@pytest.mark.parametrize("raw, message", [
    (arm(routes={"wrist": {"predictor": {"name": "flow"}, "gate": {"nme": "flow"}}}),
     "arm 'MINT': routes.wrist.gate.nme: unknown field"),
    (arm(routes={"wrist": {"predictor": {"name": "flow"}}}),
     "arm 'MINT': routes.wrist.gate: required field is missing"),
    (arm(routes={"elbow": None}), "arm 'MINT': routes.elbow: unknown field"),
    (arm(query_interval=0), "arm 'MINT': query_interval: Input should be greater than 0"),
    (arm(horizon="long"), "arm 'MINT': horizon: Input should be a valid integer"),
    ({"policy": {"name": "p"}}, "arm #1: name: required field is missing"),
    (arm(faults=["blackout:elbow@0.3"]),
     "arm 'MINT': faults: fault operator 'blackout:elbow@0.3': unknown role 'elbow'"),
])
def test_schema_errors_name_the_arm_and_the_field(raw, message):
    with pytest.raises(ArmsError) as e:
        parse_arms({"arms": [raw]}, "arms.yaml")
    assert str(e.value).startswith(f"arms.yaml: {message}")


def test_file_level_errors(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text("arms:\n  - name: A\n    policy: {name: p}\n  - name: A\n    policy: {name: q}\n")
    with pytest.raises(ArmsError, match=r"a.yaml: arm 'A': name is used by arm #1 too"):
        load_arms(p)
    p.write_text("arm: []\n")
    with pytest.raises(ArmsError, match=r"unknown top-level key\(s\) \['arm'\]; expected 'arms:'"):
        load_arms(p)
    p.write_text("arms: [\n")
    with pytest.raises(ArmsError, match="not valid YAML"):
        load_arms(p)
    with pytest.raises(ArmsError, match="cannot read arms file"):
        load_arms(tmp_path / "missing.yaml")
    p.write_bytes("arms:\n  - name: Caf\xe9\n".encode("latin-1"))  # not UTF-8
    with pytest.raises(ArmsError, match=rf"^{p}: not UTF-8 text \(byte 19: invalid "):
        load_arms(p)


def test_faults_are_canonicalised_and_digest_tracks_outcome_relevant_fields():
    a = parse_arms([arm(faults=["blackout:wrist@0.3", "stale:all@0.45:delay=16"])])[0]
    assert a.faults == ("blackout:wrist@0.30", "stale:all@0.45:delay=16")
    b = parse_arms([arm(faults=["blackout:wrist@0.3", "stale:all@0.45:delay=16"],
                        description="same arm, other words")])[0]
    c = parse_arms([arm(faults=["blackout:wrist@0.3", "stale:all@0.45:delay=16"],
                        policy={"name": "p", "config": {"checkpoint": "mvft"}})])[0]
    assert a.digest == b.digest != c.digest


class Cfg(BaseModel):
    model_config = ConfigDict(extra="forbid")
    threshold: float = 0.1


class Plugin:
    @hookimpl
    def register_policies(register):
        register("ref", lambda: None, config=Cfg)

    @hookimpl
    def register_predictors(register):
        register("flow", lambda: None)

    @hookimpl
    def register_gates(register):
        register("flow", lambda: None, config=Cfg)


def test_plugin_names_and_configs_are_checked(bare_manager):
    bare_manager.register(Plugin, name="inline")
    ok = parse_arms([arm(policy={"name": "ref"},
                         routes={"wrist": {"predictor": {"name": "flow"},
                                           "gate": {"name": "flow",
                                                    "config": {"threshold": 0.2}}}})])
    check_arms(ok, bare_manager)  # no error
    bad_gate = parse_arms([arm(policy={"name": "ref"},
                               routes={"wrist": {"predictor": {"name": "flow"},
                                                 "gate": {"name": "flw"}}})])
    with pytest.raises(ArmsError) as e:
        check_arms(bad_gate, bare_manager)
    assert str(e.value).startswith(
        "arm 'MINT': routes.wrist.gate.name: unknown gate 'flw'. Did you mean 'flow'?")
    bad_cfg = parse_arms([arm(policy={"name": "ref", "config": {"treshold": 1}})])
    with pytest.raises(ArmsError) as e:
        check_arms(bad_cfg, bare_manager)
    assert str(e.value) == "arm 'MINT': policy.config.treshold: unknown field"
    bad_pred = parse_arms([arm(policy={"name": "ref"},
                               routes={"all_vision": {"predictor": {"name": "flaw"},
                                                      "gate": {"name": "flow"}}})])
    with pytest.raises(ArmsError, match=r"^arm 'MINT': routes.all_vision.predictor.name: "
                                        r"unknown predictor 'flaw'"):
        check_arms(bad_pred, bare_manager)
