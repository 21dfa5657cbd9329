"""Every tutorial's example runs, as a new user would run it (docs/tutorial-*.md).

Real parts only: the example packages are installed distributions found through their entry
points (scripts/setup.sh installs them), `mail check` runs as a subprocess, the remote
adapter talks to the example HTTP service on a loopback port, and the rollouts are real
MuJoCo rollouts of the embedded suite through the bench API, scored by `mail report`.
"""

from __future__ import annotations

import importlib.metadata as md
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mail_sdk import Cell, Condition, Role, onset_step
from mail_sdk.arms import check_arms, load_arms, parse_arms

ROOT = Path(__file__).resolve().parent.parent
ARMS = ROOT / "examples" / "arms"
MAIL = [sys.executable, "-m", "mail_sdk.cli"]
INSTALL = "pip install -e examples/custom_adapter -e examples/custom_world_model (scripts/setup.sh --tests)"


def mail(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([*MAIL, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=env)


@pytest.fixture(scope="module")
def service():
    """The Tutorial 1 policy service on a free loopback port; yields its URL."""
    proc = subprocess.Popen([sys.executable, "-m", "mail_example_adapter.service", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline().strip()
        assert line.startswith("cube-servo service on http://127.0.0.1:"), line
        yield line.rsplit(" ", 1)[-1]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


# -- the packages are real plugins ------------------------------------------------------------

def test_example_packages_register_through_their_entry_points(manager):
    expect = {("policies", "cube-servo"): "mail-example-adapter",
              ("policies", "cube-servo-http"): "mail-example-adapter",
              ("predictors", "toy-world-model"): "mail-example-world-model",
              ("gates", "world-model-coverage"): "mail-example-world-model"}
    for (kind, name), dist in expect.items():
        reg = manager.registry(kind)
        assert name in reg, f"{name} not registered: {INSTALL}"
        assert reg[name].distribution == dist
    eps = {ep.name for ep in md.entry_points(group="mail_sdk")}
    assert {"example_adapter", "example_world_model"} <= eps


def test_setup_script_installs_the_examples_for_the_tests_only():
    # Installed into .test-plugins/ (on the tests' path), never into the venv a user runs.
    text = (ROOT / "scripts" / "setup.sh").read_text()
    assert "--target .test-plugins" in text
    assert "examples/custom_adapter examples/custom_world_model" in text
    venv = subprocess.run([str(ROOT / ".venv" / "bin" / "mail"), "plugins"], capture_output=True,
                          text=True, env={k: v for k, v in os.environ.items()
                                          if k != "PYTHONPATH"})
    assert venv.returncode == 0, venv.stderr
    assert "example_adapter" not in venv.stdout and "thirdparty_fixture" not in venv.stdout


def test_remote_adapter_is_within_the_line_budget():
    # The bar (issue 9): an adapter for an unfamiliar service in ~120 lines.
    n = len((ROOT / "examples/custom_adapter/mail_example_adapter/remote.py").read_text()
            .splitlines())
    assert n <= 120, n


# -- Tutorial 1: mail check policy ------------------------------------------------------------

CHECKS = ("check_policy_spec", "check_healthy", "check_each_role_missing",
          "check_all_vision_missing", "check_seed_determinism", "check_mask_invariance")


def _all_ok(out: str) -> None:
    for name in CHECKS:
        assert f"ok   {name}" in out, out


def test_mail_check_policy_in_process():
    r = mail("check", "policy", "cube-servo")
    assert r.returncode == 0, r.stdout + r.stderr
    _all_ok(r.stdout)
    assert "policy 'cube-servo': all checks passed" in r.stdout


def test_mail_check_policy_remote(service, tmp_path):
    cfg = tmp_path / "remote.yaml"
    cfg.write_text(yaml.safe_dump({"url": service, "timeout_s": 10}))
    r = mail("check", "policy", "cube-servo-http", "--config", str(cfg))
    assert r.returncode == 0, r.stdout + r.stderr
    _all_ok(r.stdout)


def test_mail_check_names_an_unreachable_service(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = tmp_path / "dead.yaml"
    cfg.write_text(yaml.safe_dump({"url": f"http://127.0.0.1:{port}", "timeout_s": 2,
                                   "retries": 1}))
    r = mail("check", "policy", "cube-servo-http", "--config", str(cfg))
    assert r.returncode == 1
    assert (f"FAIL check_healthy: reset(seed=0) raised: RemotePolicyError: cube-servo service "
            f"http://127.0.0.1:{port}: new session failed after 2 tries") in r.stdout, r.stdout


def test_mail_check_rejects_a_misspelt_config_field(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("noize: 0.0\n")
    r = mail("check", "policy", "cube-servo", "--config", str(cfg))
    assert r.returncode == 1
    assert ("FAIL make: policy 'cube-servo' (plugin 'example_adapter'): invalid config: noize: "
            "unknown field") in r.stdout


def test_remote_adapter_reports_a_refused_request(service):
    from mail_example_adapter.remote import RemoteCubeServo, RemotePolicyError
    from mail_sdk.check import make_observation

    policy = RemoteCubeServo(RemoteCubeServo.Config(url=service))
    policy.session = "no-such-session"
    with pytest.raises(RemotePolicyError, match=r"infer at query 0 refused \(404\): unknown "
                                                r"session no-such-session"):
        policy.act(make_observation(policy.spec.cameras, 9))


def test_both_adapters_encode_a_missing_camera_the_same_way(service):
    # In-process: the view is left out; remote: zero image + camera_ok false. The model must
    # see the same thing either way, for every availability pattern (hard missing, §3.1).
    from mail_example_adapter.inprocess import CubeServoPolicy
    from mail_example_adapter.remote import RemoteCubeServo
    from mail_sdk.check import make_observation

    local = CubeServoPolicy()
    remote = RemoteCubeServo(RemoteCubeServo.Config(url=service))
    try:
        for missing in ((), ("robot0_eye_in_hand",), ("agentview",),
                        ("robot0_eye_in_hand", "agentview")):
            obs = make_observation(local.spec.cameras, 9, missing=missing, seed=3)
            local.reset(11, "lift the red cube")
            remote.reset(11, "lift the red cube")
            a, b = local.act(obs).actions, remote.act(obs).actions
            assert np.array_equal(a, b), missing
            assert a.shape == (16, 7) and np.all(np.abs(a) <= 1)
    finally:
        remote.close()


# -- Tutorial 2: mail check predictor / gate --------------------------------------------------

def test_mail_check_predictor_and_gate():
    r = mail("check", "predictor", "toy-world-model")
    assert r.returncode == 0 and "ok   check_predictor_contract" in r.stdout, r.stdout
    r = mail("check", "gate", "world-model-coverage")
    assert r.returncode == 0 and "ok   check_gate_contract" in r.stdout, r.stdout


def test_coverage_gate_adds_its_check_to_table5():
    # ρ_q (eq:reliability) is the product of every check: Table 5's and the package's own.
    from mail_example_world_model.gate import CoverageGate

    gate = CoverageGate()
    good = {"wrist_consistency": 0.05, "visual_change": 0.01, "moving": 1.0,
            "ood_fraction": 0.0, "valid_fraction": 0.95}
    assert gate.check(good, role=Role.THIRD_PERSON, steps_since_onset=0, generations=1).accept
    v = gate.check({**good, "valid_fraction": 0.5}, role=Role.THIRD_PERSON,
                   steps_since_onset=0, generations=1)
    assert not v.accept and v.failed == ("valid_fraction",)
    v = gate.check({**good, "wrist_consistency": 0.25}, role=Role.THIRD_PERSON,
                   steps_since_onset=0, generations=9)
    assert set(v.failed) == {"wrist_consistency", "generation_cap"}  # Table 5: 0.20, 8 blocks
    strict = CoverageGate(CoverageGate.Config(min_valid_fraction=0.99, generation_cap=2))
    assert strict.check(good, role=Role.THIRD_PERSON, steps_since_onset=0,
                        generations=3).failed == ("generation_cap", "valid_fraction")


def test_toy_world_model_follows_the_commanded_motion():
    # eq. 7: the prediction is conditioned on the executed chunk; the wrist view shifts with
    # the gripper and the auxiliary wrist prediction is compared with the real one (eq. 10).
    from mail_example_world_model.predictor import ToyWorldModelPredictor
    from mail_sdk.check import CHECK_ENV, make_observation

    pred = ToyWorldModelPredictor()
    lost = CHECK_ENV.cameras_of(Role.WRIST)
    history = [make_observation(CHECK_ENV.cameras, 9, seed=s, query=s) for s in range(2)]
    pred.start(lost, history, CHECK_ENV)
    obs = make_observation(CHECK_ENV.cameras, 9, missing={"wrist"}, seed=1, query=2)
    still = pred.predict(obs, np.zeros((8, 7)))
    assert np.array_equal(still.frames["wrist"], history[-1].frames["wrist"].pixels)
    assert still.diagnostics["valid_fraction"] == 1.0 and still.generations == 1
    assert "wrist_consistency" not in still.diagnostics  # no real wrist to compare with
    move = np.zeros((8, 7))
    move[:, 0] = 1.0                                       # +x: 8 steps × 0.01 m
    shifted = pred.predict(obs, move)
    rows = round(348.0 * 0.08 * 64 / 128)                  # the wrist Jacobian at 64²
    assert np.array_equal(shifted.frames["wrist"][rows:], still.frames["wrist"][:-rows])
    assert shifted.diagnostics["valid_fraction"] < 1.0 and shifted.generations == 2


# -- the arms files ---------------------------------------------------------------------------

@pytest.mark.parametrize("path", sorted(ARMS.glob("*.yaml")), ids=lambda p: p.name)
def test_arms_files_validate_against_installed_plugins(path, manager):
    arms = load_arms(path)
    check_arms(arms, manager)
    assert len({a.name for a in arms}) == len(arms)


def test_ablations_repeat_the_standard_arms_exactly():
    # So `mail run ablations.yaml --store <embedded store>` reuses MINT and Missing-view FT.
    std = {a.name: a for a in load_arms(ARMS / "embedded.yaml")}
    new = {a.name: a for a in load_arms(ARMS / "ablations.yaml")}
    for name in ("MINT", "Missing-view FT"):
        assert new[name].digest == std[name].digest
    assert new["MINT (wrist flow only)"].routes.third_person is None
    assert new["MINT (wrist flow only)"].routes.all_vision is None
    strict = new["MINT (strict gates)"].routes
    assert strict.wrist.gate.config["min_tenancy"] < 64            # Table 5: 64 steps
    assert strict.third_person.gate.config["generation_cap"] < 8   # Table 5: 8 blocks


# -- real rollouts through the bench API ------------------------------------------------------

def _arms(path: Path, **policy_config) -> list:
    raw = yaml.safe_load(path.read_text())["arms"]
    for a in raw:
        if a["policy"]["name"] in policy_config:
            a["policy"].setdefault("config", {}).update(policy_config[a["policy"]["name"]])
    return parse_arms(raw, str(path))


@pytest.fixture(scope="module")
def store(service, tmp_path_factory):
    """One frozen Lift scene, each tutorial's arms, the cells each tutorial is about."""
    pytest.importorskip("robosuite")
    from mail_sdk import plugins
    from mail_sdk.bench.execution import SerialExecutor
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore

    m = plugins.PluginManager()
    if "embedded" not in m.registry("suites"):
        pytest.skip("the embedded suite is not registered (mail plugins)")
    path = tmp_path_factory.mktemp("examples") / "examples.sqlite"
    runs = [  # (arms, cells): Tutorial 1 all roles, Tutorial 2 third-person, Tutorial 3 wrist
        (_arms(ARMS / "custom_adapter.yaml", **{"cube-servo-http": {"url": service}}),
         ("W30", "T30", "B30")),
        (load_arms(ARMS / "custom_world_model.yaml")[1:], ("T30",)),
        (load_arms(ARMS / "servo_ablations.yaml"), ("W30",)),
    ]
    ex = SerialExecutor(m)  # one env for every run: the same task throughout
    try:
        with ResultsStore(path) as st:
            for arms, cells in runs:
                check_arms(arms, m)
                run_bench(arms, st, BenchConfig(suite="embedded", tasks=("Lift",), scenes=1,
                                                cells=tuple(Cell.parse(c) for c in cells),
                                                workers=0), manager=m, executor=ex)
    finally:
        ex.shutdown()
    st = ResultsStore(path, readonly=True)
    recs = st.rollouts()
    if recs and all(r.status == "errored" and "no frozen scenes" in (r.error or "")
                    for r in recs):
        pytest.skip(f"the embedded suite's frozen scenes are not built here: {recs[0].error}")
    yield st
    st.close()


def _by(store, arm):
    return {(r.condition.value, r.onset): r for r in store.rollouts([arm])}


@pytest.mark.slow
def test_tutorial1_rollouts_run_and_follow_the_protocol(store):
    recs = _by(store, "cube-servo")
    assert all(r.status == "ok" for r in recs.values()), [r.error for r in recs.values()]
    h = recs[("H", None)]
    assert h.success and h.t_healthy == h.steps
    assert set(recs) == {("H", None), ("W", 0.3), ("T", 0.3), ("B", 0.3)}
    for (cond, f), r in recs.items():
        if cond == "H":
            continue
        assert r.t_f == onset_step(f, h.t_healthy, 150)            # eq. 1, Lift T_max = 150
        lost = Condition(cond).lost_roles
        for q in store.queries(r.key):
            wrist, third = q["frames"]["robot0_eye_in_hand"], q["frames"]["agentview"]
            after = q["step"] >= r.t_f                             # hard missing from q_f
            assert (wrist == "missing") == (after and Role.WRIST in lost)
            assert (third == "missing") == (after and Role.THIRD_PERSON in lost)
        assert r.t_f in [q["step"] for q in store.queries(r.key)]  # q_f is at T_f exactly


@pytest.mark.slow
def test_tutorial1_remote_adapter_equals_in_process(store):
    # The paired design: same scene, same seed, same model ⇒ the same rollout, action for
    # action, whether the policy is called in-process or through its HTTP service.
    a, b = _by(store, "cube-servo"), _by(store, "cube-servo-http")
    assert set(a) == set(b) and len(a) == 4
    for k in a:
        assert b[k].status == "ok", b[k].error
        assert (a[k].success, a[k].steps, a[k].t_f) == (b[k].success, b[k].steps, b[k].t_f)
        assert np.array_equal(store.actions(a[k].key), store.actions(b[k].key)), k


@pytest.mark.slow
def test_tutorial2_world_model_route_is_gated(store):
    # eq. 5: predicted pixels are shown only while c_q = 1; eq. 9: once withdrawn, never again.
    for arm in ("servo + toy world model", "servo + toy world model (coverage gate)"):
        r = _by(store, arm)[("T", 0.3)]
        assert r.status == "ok", r.error
        states = []
        for q in store.queries(r.key):
            if q["step"] < r.t_f:
                assert "routes" not in q and q["frames"]["agentview"] == "camera"
                continue
            route = q["routes"]["third_person"]
            states.append(route["state"])
            shown = q["frames"]["agentview"]
            assert shown == ("predicted" if route["state"] == "accepted" else "missing")
            assert q["frames"]["robot0_eye_in_hand"] == "camera"
            if route["state"] != "off":
                assert {"wrist_consistency", "visual_change", "moving", "ood_fraction"} <= \
                    set(route["diagnostics"])
        first_off = next((i for i, s in enumerate(states) if s != "accepted"), len(states))
        assert all(s == "off" for s in states[first_off + 1:])
        assert states[first_off:first_off + 1] in ([], ["withdrawn"])
    # The Table 5 gate withdraws the toy at its first block (a near-still picture while the
    # robot moves); the arm that relaxes that one threshold keeps it.
    t5 = store.queries(_by(store, "servo + toy world model")[("T", 0.3)].key)
    first = next(q["routes"]["third_person"] for q in t5 if "routes" in q)
    assert first["state"] == "withdrawn" and "visual_change_moving" in first["failed"]
    cov = store.queries(_by(store, "servo + toy world model (coverage gate)")[("T", 0.3)].key)
    assert any(q.get("routes", {}).get("third_person", {}).get("state") == "accepted"
               for q in cov)


@pytest.mark.slow
def test_tutorial2_show_routes_script(store):
    r = subprocess.run([sys.executable, str(ROOT / "examples/custom_world_model/show_routes.py"),
                        str(store.path), "--cell", "T30"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "servo + toy world model: Lift scene 0 T30" in r.stdout
    assert "withdrawn failed=['visual_change_moving']" in r.stdout
    assert "{'agentview': 'predicted'} accepted" in r.stdout


@pytest.mark.slow
def test_tutorial3_flow_gate_keeps_its_minimum_tenancy(store):
    # Table 5 / App. B: the flow route is checked only after 64 control steps; the strict arm
    # checks from the first query.
    for arm, tenancy in (("servo + flow", 64), ("servo + flow (strict)", 0)):
        r = _by(store, arm)[("W", 0.3)]
        assert r.status == "ok", r.error
        for q in store.queries(r.key):
            route = q.get("routes", {}).get("wrist")
            if route and q["step"] - r.t_f < tenancy:
                assert route["state"] == "accepted"
                assert q["frames"]["robot0_eye_in_hand"] == "predicted"
        wd = r.stats["routes"]["wrist"]["withdrawn_step"]
        if wd is not None:
            assert wd - r.t_f >= tenancy
            assert set(r.stats["routes"]["wrist"]["failed"]) <= {
                "flow_confidence", "motion_translation", "motion_rotation"}


@pytest.mark.slow
def test_tutorial3_report_with_paired_intervals(store):
    r = mail("report", str(store.path), "--arms", "servo", "servo + flow",
             "servo + flow (strict)", "--pair", "servo + flow:servo",
             "--pair", "servo + flow (strict):servo", "--resamples", "200", "--no-tasks")
    assert r.returncode == 0, r.stderr
    assert "Bootstrap 95% intervals" in r.stdout
    assert "servo + flow − servo" in r.stdout and "servo + flow (strict) − servo" in r.stdout
    html = store.path.with_suffix(".html")
    r = mail("report", str(store.path), "--format", "html", "-o", str(html), "--resamples",
             "100", "--no-figures")
    assert r.returncode == 0 and html.read_text().lstrip().lower().startswith("<!doctype html")


@pytest.mark.slow
def test_reference_ablation_arm_runs_when_checkpoints_are_shipped(tmp_path, manager):
    from mail_reference import CHECKPOINT_DIR

    if not (CHECKPOINT_DIR / "mvft.pt").is_file():
        pytest.skip(f"reference checkpoints not shipped yet ({CHECKPOINT_DIR}/mvft.pt; "
                    "`mail train`)")
    pytest.importorskip("torch")
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore

    arm = [a for a in load_arms(ARMS / "ablations.yaml") if a.name == "MINT (wrist flow only)"]
    with ResultsStore(tmp_path / "ref.sqlite") as st:
        s = run_bench(arm, st, BenchConfig(suite="embedded", tasks=("Lift",), scenes=1,
                                           cells=(Cell.parse("W30"),), workers=0),
                      manager=manager)
        recs = st.rollouts()
    assert recs and all(r.status == "ok" for r in recs), s.format()
