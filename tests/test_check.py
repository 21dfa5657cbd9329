"""`mail check`: deliberately broken adapters fail with the exact message of the broken check."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mail_sdk import ActionChunk, CameraSpec, PolicySpec, Role, check
from mail_sdk.check import CheckFailed

CAMS = (CameraSpec(name="eye", role=Role.WRIST, height=16, width=16),
        CameraSpec(name="left", role=Role.THIRD_PERSON, height=16, width=16),
        CameraSpec(name="right", role=Role.THIRD_PERSON, height=16, width=16))


class Good:
    """Mean brightness of available cameras → actions; missing cameras contribute nothing."""

    spec = PolicySpec(cameras=CAMS, action_dim=7, horizon=4, proprio_dim=9, supports_masks=True)

    def reset(self, seed, instruction):
        self.rng = np.random.default_rng(seed)

    def act(self, obs):
        lum = [f.pixels.mean() for f in obs.frames.values() if f.available]
        base = np.mean(lum) / 255 if lum else 0.0
        return ActionChunk(actions=np.full((4, 7), base) + self.rng.normal(size=(4, 7)) * 1e-3)


class CrashesWithoutWrist(Good):
    def act(self, obs):
        return ActionChunk(actions=np.zeros((4, 7)) + obs.frames["eye"].pixels.mean())


class Unseeded(Good):
    def reset(self, seed, instruction):
        self.rng = np.random.default_rng()


class LeaksMaskedCamera(Good):
    """Remembers the last pixels of every camera and keeps using them once it is missing."""

    def reset(self, seed, instruction):
        super().reset(seed, instruction)
        self.last = {}

    def act(self, obs):
        for name, f in obs.frames.items():
            if f.available:
                self.last[name] = f.pixels.mean()
        return ActionChunk(actions=np.full((4, 7), sum(self.last.values()) / 255))


class DuplicateCameras(Good):
    spec = PolicySpec(cameras=CAMS + CAMS[:1], action_dim=7, horizon=4)


def results(policy):
    return {r.name: (r.ok, r.message) for r in check.check_policy(policy)}


def test_correct_policy_passes_every_check():
    res = results(Good())
    assert all(ok for ok, _ in res.values()), res
    assert set(res) == {c.__name__ for c in check.POLICY_CHECKS}


def test_missing_camera_crash_is_reported_by_role():
    res = results(CrashesWithoutWrist())
    ok, msg = res["check_each_role_missing"]
    assert not ok
    assert msg == ("act() raised on an observation with ['eye'] missing: AttributeError: "
                   "'NoneType' object has no attribute 'mean'")
    assert not res["check_all_vision_missing"][0]
    assert res["check_healthy"][0]


def test_unseeded_sampling_fails_determinism():
    ok, msg = results(Unseeded())["check_seed_determinism"]
    assert not ok and msg.startswith("reset(seed=7) twice gave different chunks")


def test_mask_leak_is_caught():
    ok, msg = results(LeaksMaskedCamera())["check_mask_invariance"]
    assert not ok
    assert msg.startswith("spec.supports_masks is True but camera 'eye' still matters while "
                          "missing")


class ForksItsRng(Good):
    """Declares Forkable: its state is its RNG."""

    def snapshot(self):
        return json.dumps(self.rng.bit_generator.state).encode()

    def restore(self, snapshot):
        self.rng.bit_generator.state = json.loads(snapshot)


class ForksWithoutItsHistory(ForksItsRng):
    """Declares Forkable but keeps a history (a running mean) its snapshot leaves out."""

    def reset(self, seed, instruction):
        super().reset(seed, instruction)
        self.seen = 0.0

    def act(self, obs):
        self.seen += float(obs.proprio[0])
        chunk = super().act(obs)
        return ActionChunk(actions=chunk.actions + self.seen)


def test_a_forkable_policy_must_restore_exactly():
    assert results(ForksItsRng())["check_policy_fork"] == (True, "")
    ok, msg = results(ForksWithoutItsHistory())["check_policy_fork"]
    assert not ok and msg.startswith("reset(seed=7), restore(snapshot()) and the same "
                                     "observations gave other chunks: the snapshot misses part "
                                     "of the policy's state (its RNG, its history)")


def test_spec_problems_stop_early():
    res = check.check_policy(DuplicateCameras())
    assert [(r.name, r.ok) for r in res] == [("check_policy_spec", False)]
    assert res[0].message == "policy.spec.cameras names cameras more than once: ['eye']"
    with pytest.raises(CheckFailed, match=r"is not a Policy: missing \['spec', 'act'\]"):
        class NoAct:
            def reset(self, seed, instruction): ...
        check.check_policy_spec(NoAct())


def _mail(*args):
    return subprocess.run([sys.executable, "-m", "mail_sdk.cli", *args], capture_output=True,
                          text=True)


def test_cli_check_on_installed_broken_and_good_adapters():
    bad = _mail("check", "policy", "wrong-horizon")
    assert bad.returncode == 1
    assert ("FAIL check_healthy: act() on a healthy observation returned shape (3, 7); spec "
            "declares (horizon, action_dim) = (4, 7)") in bad.stdout
    good = _mail("check", "policy", "hold-still")
    assert good.returncode == 0 and "all checks passed" in good.stdout


def test_cli_check_config_errors_name_the_field(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("horizn: 8\n")
    out = _mail("check", "policy", "hold-still", "--config", str(cfg))
    assert out.returncode == 1
    assert "policy 'hold-still' (plugin 'thirdparty_fixture'): invalid config: horizn" in out.stdout


@pytest.mark.parametrize("text, message", [
    (None, "cannot read config file '{cfg}': No such file or directory"),
    ("horizon: [\n", "config file '{cfg}' is not valid YAML (line 2)"),
    ("- 8\n", "config file '{cfg}' must hold a mapping of config fields, not a list"),
])
def test_cli_check_and_serve_config_file_errors_are_one_line(tmp_path, text, message):
    cfg = tmp_path / "c.yaml"
    if text is not None:
        cfg.write_text(text)
    msg = message.format(cfg=cfg)
    out = _mail("check", "policy", "hold-still", "--config", str(cfg))
    assert out.returncode == 1 and out.stdout.startswith(f"FAIL config: {msg}")
    assert len(out.stdout.splitlines()) == 1 and not out.stderr
    out = _mail("serve", "hold-still", "--protocol", "openpi", "--port", "0", "--config", str(cfg))
    assert out.returncode == 1 and out.stderr.startswith(f"mail serve: {msg}")
    assert len(out.stderr.splitlines()) == 1 and not out.stdout


def test_cli_plugins_lists_distributions_with_versions():
    out = _mail("plugins")
    assert out.returncode == 0, out.stdout + out.stderr
    for line in ("thirdparty_fixture  (mail-thirdparty-fixture 0.0.1)",
                 "openpi  (mail-openpi 0.1.0)", "groot  (mail-groot 0.1.0)",
                 "flow  (mail-flow 0.1.0)", "persistworld  (mail-persistworld 0.1.0)",
                 "gates  (mail-gates 0.1.0)", "robosuite  (mail-robosuite 0.1.0)",
                 "reference  (mail-reference 0.1.0)", "robocasa  (mail-robocasa 0.1.0)"):
        assert line in out.stdout
    assert "policies: hold-still, wrong-horizon" in out.stdout


# -- envs and suites ---------------------------------------------------------------------------

def test_cli_check_suite_runs_every_env_check_on_real_robosuite():
    out = _mail("check", "suite", "embedded", "--tasks", "Lift")
    assert out.returncode == 0, out.stdout + out.stderr
    for name in ("check_suite_contract", "check_env_spec", "check_env_reset", "check_env_render",
                 "check_env_determinism", "check_env_fork"):
        assert f"ok   {name}" in out.stdout
    assert "suite 'embedded' task 'Lift': all checks passed" in out.stdout


def test_cli_check_env_needs_a_scene_and_says_so():
    out = _mail("check", "env", "robosuite", "--suite", "embedded")
    assert out.returncode == 2 and "give --suite SUITE and --tasks TASK (one task)" in out.stdout


def test_cli_check_a_constructor_that_raises_is_one_fail_line(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("checkpoint: nope\n")
    out = _mail("check", "policy", "reference", "--config", str(cfg))
    assert out.returncode == 1 and "Traceback" not in out.stdout + out.stderr
    assert out.stdout.startswith("FAIL make: policy 'reference' (plugin 'reference'): "
                                 "constructor raised FileNotFoundError: reference checkpoint "
                                 "'nope'")


def _broken_env(**over):
    """The toy suite's env with one behaviour broken (each check names that behaviour)."""
    from mail_thirdparty_fixture.toybench import ToySuite

    suite = ToySuite()
    env = suite.make_env("reach")
    for name, fn in over.items():
        setattr(env, name, fn.__get__(env))
    return check.EnvUnderTest(env, suite.scenes("reach")[0], suite.tasks[0])


def test_env_rendering_a_camera_not_asked_for_fails():
    t = _broken_env(render=lambda self, cams: {c.name: np.zeros(c.shape, np.uint8)
                                               for c in self.spec.cameras})
    r = {x.name: x for x in check.run_checks(t, check.ENV_CHECKS)}
    assert not r["check_env_render"].ok
    assert "render([]) returned images: an env renders only the cameras asked for" in \
        r["check_env_render"].message


def test_env_whose_reset_is_not_exact_fails_determinism():
    from mail_thirdparty_fixture.toybench import ToyEnv

    counter = iter(range(10**6))
    t = _broken_env(state_digest=lambda self: f"{ToyEnv.state_digest(self)}-{next(counter)}")
    r = {x.name: x for x in check.run_checks(t, check.ENV_CHECKS)}
    assert not r["check_env_determinism"].ok
    assert "two resets to reach/bench/0000 gave different states" in \
        r["check_env_determinism"].message


def test_a_plugin_that_raises_inside_a_check_is_a_fail_not_a_crash():
    class RaisingGate:
        def check(self, diagnostics, *, role, steps_since_onset, generations):
            raise KeyError("flow_confidence")

    (res,) = check.run_checks(RaisingGate(), [check.check_gate_contract])
    assert not res.ok and res.message == "raised KeyError: 'flow_confidence'"


# -- a policy against every task of a suite (issue 20), on the installed toy suite ----------

def _toy():
    from mail_thirdparty_fixture.toybench import SIZE, ToyServo, ToySuite

    class Front(ToyServo):
        """Calls its second third-person camera toy_front (the env calls it toy_side)."""

        def __init__(self, proprio_dim=9):
            super().__init__()
            cams = tuple(c if c.name != "toy_side" else CameraSpec(
                name="toy_front", role=Role.THIRD_PERSON, height=SIZE, width=SIZE)
                for c in self.spec.cameras)
            self.spec = self.spec.model_copy(update={"cameras": cams,
                                                     "proprio_dim": proprio_dim})

    return ToyServo, Front, ToySuite()


def test_suite_check_names_the_task_and_the_camera():
    ToyServo, Front, suite = _toy()
    assert [(r.name, r.ok) for r in check.check_suite(ToyServo(), suite)] == [
        ("check_task[reach]", True), ("check_task[reach-low]", True)]
    res = check.check_suite(Front(), suite, cameras={"reach": {"toy_front": "toy_side"}})
    assert res[0].ok and not res[1].ok
    assert res[1].message.startswith("policy expects camera 'toy_front' but the env has "
                                     "['toy_side', 'toy_top', 'toy_wrist']")
    bad = check.check_suite(Front(proprio_dim=12), suite, tasks=["reach"], render=False,
                            cameras={"reach": {"toy_front": "toy_side"}})
    assert bad[0].message.startswith("policy proprio_dim 12 ≠ env proprio_dim 9")
    typo = check.check_suite(Front(), suite, cameras={"reach": {"toy_front": "toy_sid"}},
                             tasks=["reach"])
    assert "map 'toy_front' to env camera 'toy_sid', which the env does not have" \
        in typo[0].message
    unknown = check.check_suite(ToyServo(), suite, tasks=["rech"])
    assert unknown[0].message == "suite 'toy' has no task 'rech'; tasks: reach, reach-low"


def test_cli_check_against_a_suite_with_an_arms_camera_mapping(tmp_path):
    ok = _mail("check", "policy", "toy-servo", "--suite", "toy")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "ok   check_task[reach]" in ok.stdout and "ok   check_task[reach-low]" in ok.stdout
    arms = tmp_path / "arms.yaml"
    arms.write_text("arms:\n  - name: swapped\n    policy: {name: toy-servo}\n"
                    "    cameras:\n      reach: {toy_top: toy_side, toy_side: toy_top}\n")
    out = _mail("check", "policy", "toy-servo", "--suite", "toy", "--arm", f"{arms}:swapped")
    # Two cameras of the same role swapped pass every check: only a tap can tell (below).
    assert out.returncode == 0 and "all checks passed" in out.stdout
    bad = _mail("check", "policy", "toy-servo", "--suite", "toy", "--arm", f"{arms}:nope")
    assert bad.returncode == 1 and f"{arms} has no arm 'nope'; arms: swapped" in bad.stderr


def test_tap_records_what_the_policy_received(tmp_path, monkeypatch, manager):
    # The swap of test_cli_check_…: the tap shows toy_top fed by toy_side, digest for digest.
    from mail_sdk import tap
    from mail_sdk.arms import parse_arms
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore
    from mail_thirdparty_fixture.toybench import ToyEnv

    _, _, suite = _toy()
    path = tmp_path / "tap.jsonl"
    monkeypatch.setenv(tap.ENV, str(path))
    arm = parse_arms([{"name": "swapped", "policy": {"name": "toy-servo"},
                       "cameras": {"reach": {"toy_top": "toy_side", "toy_side": "toy_top"}}}])
    with ResultsStore(tmp_path / "s.sqlite") as store:
        run_bench(arm, store, BenchConfig(suite="toy", tasks=("reach",), scenes=1, cells=(),
                                          workers=0), manager=manager)
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    first = lines[0]
    assert first["rollout"] == "swapped/reach/0/H" and first["query"] == 0
    assert first["cameras"]["toy_top"]["source"] == "toy_side"
    assert first["cameras"]["toy_wrist"] == {**first["cameras"]["toy_wrist"],
                                             "source": "toy_wrist", "available": True,
                                             "provenance": "camera", "shape": [24, 24, 3]}
    env = ToyEnv(suite.tasks[0])
    env.reset(suite.scenes("reach")[0])
    px = env.render(["toy_side", "toy_top"])
    assert first["cameras"]["toy_top"]["digest"] == tap.digest(px["toy_side"])
    assert first["cameras"]["toy_side"]["digest"] == tap.digest(px["toy_top"])
    assert first["proprio"]["digest"] == tap.digest(env.proprio())
    assert len(lines) > 1 and all(x["rollout"] == "swapped/reach/0/H" for x in lines)
