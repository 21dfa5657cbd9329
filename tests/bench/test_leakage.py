"""Leakage guard (§3.2): frames of an interrupted role are never rendered and never reach the
policy or any predictor — proven with the poisoning toy env across all nine cells and the
auxiliary operators. The env stamps every frame it renders for an interrupted camera at a
withheld step with a POISON marker; spies on the policy, the predictors and the gates count
every marker they receive."""

import collections

import pytest

from mail_sdk import CELLS, Provenance, Role
from mail_sdk.bench.engine import Worker
from mail_sdk.bench.faults import Delivery
from mail_sdk.schedules import FaultSchedule
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import (CAMERAS, ToyAge, ToyHold, ToyServo, is_poisoned,
                                              read_stamp)

SEEN = collections.Counter()  # frames inspected / poisoned, by plugin
STALE = []  # (camera, delivery step, stamp step) of every frame the policy got


def _inspect(who, frame_or_px, step=None, cam=None):
    px = frame_or_px.pixels if hasattr(frame_or_px, "pixels") else frame_or_px
    if px is None:
        return
    SEEN[f"{who}:frames"] += 1
    if is_poisoned(px):
        SEEN[f"{who}:poisoned"] += 1
    if step is not None and read_stamp(px) is not None:
        STALE.append((cam, step, read_stamp(px)[1]))


class SpyPolicy(ToyServo):
    def act(self, obs):
        for name, f in obs.frames.items():
            _inspect("policy", f, obs.step if f.provenance is Provenance.CAMERA else None, name)
        return super().act(obs)


class SpyHold(ToyHold):
    def start(self, lost, history, env):
        for h in history:
            for f in h.frames.values():
                _inspect("predictor", f)
        super().start(lost, history, env)

    def predict(self, observation, executed):
        for f in observation.frames.values():
            _inspect("predictor", f)
        pred = super().predict(observation, executed)
        for px in pred.frames.values():
            _inspect("prediction", px)
        return pred


class SpyGate(ToyAge):
    def check(self, diagnostics, *, role, steps_since_onset, generations):
        # a gate only ever gets numbers
        assert all(isinstance(v, float) for v in diagnostics.values())
        SEEN["gate:calls"] += 1
        return super().check(diagnostics, role=role, steps_since_onset=steps_since_onset,
                             generations=generations)


class Plugin:
    @hookimpl
    def register_policies(register):
        register("spy-servo", lambda: SpyPolicy())

    @hookimpl
    def register_predictors(register):
        register("spy-hold", lambda: SpyHold())

    @hookimpl
    def register_gates(register):
        register("spy-gate", lambda: SpyGate(ToyAge.Config(max_age=40)))


AUX = ["blackout:wrist@0.30", "freeze:third_person@0.45", "stale:all@0.30:delay=5",
       "burst:all@0.30:p=0.25:length=6", "loss:wrist@0.30:duration=9",
       "blackout:third_person@0.45+loss:wrist@0.3:duration=12+freeze:wrist@0.6"]


def withheld(schedule, t_healthy, t_max, seed):
    """camera → steps at which it must not deliver a fresh frame (missing, black, frozen)."""
    r = schedule.resolve(t_healthy, t_max, seed)
    return {c.name: {t for t in range(t_max)
                     if r.delivery(c.role, t)[0] in (Delivery.MISSING, Delivery.BLACK,
                                                     Delivery.FROZEN)}
            for c in CAMERAS}


@pytest.mark.parametrize("task", ["reach", "reach-low"])
def test_no_poisoned_frame_reaches_any_plugin_in_any_cell(toy, kit, task):
    toy.register(Plugin, name="leak-test")
    route = {"predictor": {"name": "spy-hold"}, "gate": {"name": "spy-gate"}}
    arm = kit.arm("spy", "spy-servo", routes={"wrist": route, "third_person": route,
                                              "all_vision": route})
    worker = Worker(toy)
    per_cell = collections.Counter()
    for scene in range(3):
        h = worker.run(kit.job(arm, task, scene))
        if not h.record.success:
            continue
        t_h, t_max = h.record.steps, kit.job(arm, task).task.horizon
        jobs = [kit.job(arm, task, scene, c.condition.value, c.onset, t_healthy=t_h)
                for c in CELLS]
        jobs += [kit.job(arm, task, scene, FaultSchedule.parse(f).condition.value,
                         FaultSchedule.parse(f).onset, fault=FaultSchedule.parse(f).name,
                         t_healthy=t_h) for f in AUX]
        for job in jobs:
            env = worker.env("toy", task)
            env.poison = withheld(job.schedule, t_h, t_max, job.seed)
            env.renders.clear()
            SEEN.clear()
            STALE.clear()
            res = worker.run(job)
            assert res.record.status == "ok", res.record.error
            name = job.fault or f"{job.condition.value}{round(job.onset * 100)}"
            # 0 poisoned frames at the policy, the predictors, and in predictions
            assert SEEN["policy:poisoned"] == SEEN["predictor:poisoned"] == 0, name
            assert SEEN["prediction:poisoned"] == 0, name
            assert SEEN["policy:frames"] > 0
            # and the interrupted cameras were not even rendered at withheld steps
            assert not [(c, t) for c, t in env.renders if t in env.poison[c]], name
            # stale delivery: every frame the policy got is at least `delay` steps old
            if job.fault.startswith("stale"):
                r = job.schedule.resolve(t_h, t_max, job.seed)
                for cam, step, stamp in STALE:
                    kind, delay, _ = r.delivery(Role.WRIST if cam == "toy_wrist"
                                                else Role.THIRD_PERSON, step)
                    assert stamp == (step - delay if kind is Delivery.STALE else step)
            per_cell[name] += SEEN["predictor:frames"]
            env.poison = {}
    worker.close()
    assert len(per_cell) == len(CELLS) + len(AUX)
    # predictors did run and inspect frames in the cells where a role is lost and routed
    assert all(per_cell[c.name] > 0 for c in CELLS)


def test_the_detector_sees_poison_when_frames_do_leak(toy, kit):
    # Negative control: the same poisoning but no fault schedule (a harness that ignored the
    # interruption) — the spy must report poisoned frames, so 0 above means something.
    toy.register(Plugin, name="leak-test")
    arm = kit.arm("spy", "spy-servo")
    worker = Worker(toy)
    h = worker.run(kit.job(arm, "reach", 0))
    env = worker.env("toy", "reach")
    env.poison = withheld(FaultSchedule.parse("missing:wrist@0.3"), h.record.steps, 80, 0)
    SEEN.clear()
    worker.run(kit.job(arm, "reach", 0))
    assert SEEN["policy:poisoned"] > 0
    worker.close()


def test_predicted_frames_are_what_the_policy_sees_during_the_route(toy, kit):
    toy.register(Plugin, name="leak-test")
    route = {"predictor": {"name": "spy-hold"}, "gate": {"name": "spy-gate"}}
    arm = kit.arm("spy", "spy-servo", routes={"wrist": route})
    worker = Worker(toy)
    h = worker.run(kit.job(arm, "reach", 0))
    res = worker.run(kit.job(arm, "reach", 0, "W", 0.3, t_healthy=h.record.steps))
    wr = [q["frames"]["toy_wrist"] for q in res.queries if q["step"] >= res.record.t_f]
    assert wr and set(wr) <= {"predicted", "missing"} and wr[0] == "predicted"
    assert res.record.stats["routes"]["wrist"]["predicted_queries"] == wr.count("predicted")
    worker.close()
