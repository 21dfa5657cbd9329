"""The rollout engine on the toy suite: query cadence, chunk discard at T_f (q_f), hard
missing, rendering only what is delivered, termination, determinism, errored rollouts."""

import socket
import threading

import numpy as np
import pytest

from mail_sdk import ActionChunk, Provenance, onset_step
from mail_sdk.bench.engine import Worker
from mail_sdk.bench.faults import query_plan
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import CAMERAS, ToyServo, ToySuite


class Spy(ToyServo):
    """The toy servo, logging every observation it gets and every chunk it returns."""

    def reset(self, seed, instruction):
        super().reset(seed, instruction)
        self.log = []

    def act(self, obs):
        chunk = super().act(obs)
        self.log.append((obs, chunk.actions.copy()))
        return chunk


SPY = Spy()


class Plugin:
    @hookimpl
    def register_policies(register):
        register("spy", lambda: SPY)
        register("idle", lambda: Idle())
        register("broken", Broken, config=Broken.Config)
        register("wrong-camera", lambda: WrongCamera())


class Idle(ToyServo):
    def act(self, obs):
        return ActionChunk(actions=np.zeros((16, 7)))


class Broken(ToyServo):
    from pydantic import BaseModel as _B

    class Config(_B):
        mode: str
        at_query: int = 1

    def __init__(self, config):
        super().__init__(ToyServo.Config())
        self.mode, self.at = config.mode, config.at_query

    def reset(self, seed, instruction):
        super().reset(seed, instruction)
        self.q = 0

    def act(self, obs):
        chunk = super().act(obs)
        self.q += 1
        if self.q <= self.at:
            return chunk
        if self.mode == "raise":
            raise RuntimeError("CUDA out of memory")
        if self.mode == "nan":
            a = chunk.actions.copy()
            a[3, 2] = np.nan
            return ActionChunk(actions=a)  # ActionChunk itself rejects NaN
        if self.mode == "shape":
            return ActionChunk(actions=chunk.actions[:, :6])
        if self.mode == "type":
            return chunk.actions
        raise AssertionError(self.mode)


class WrongCamera(ToyServo):
    def __init__(self):
        super().__init__()
        from mail_sdk import CameraSpec, PolicySpec, Role

        self.spec = PolicySpec(cameras=(CameraSpec(name="agentview", role=Role.THIRD_PERSON,
                                                   height=24, width=24),),
                               action_dim=7, horizon=16)


@pytest.fixture
def worker(toy):
    toy.register(Plugin, name="engine-test")
    w = Worker(toy)
    yield w
    w.close()


def healthy(worker, kit, arm, task="reach", scene=0):
    res = worker.run(kit.job(arm, task, scene))
    assert res.record.status == "ok", res.record.error
    return res


def test_cadence_and_chunk_discard_at_onset(worker, kit):
    arm = kit.arm("spy", "spy")
    h = healthy(worker, kit, arm, scene=3)
    t_h = h.record.steps
    assert h.record.success and h.record.t_healthy == t_h
    # healthy: a query every 8 steps, 8 actions of each 16-action chunk executed
    assert [q["step"] for q in h.queries] == query_plan(80, 8)[: len(h.queries)]
    for (obs, chunk), nxt in zip(SPY.log, [o.step for o, _ in SPY.log[1:]] + [t_h]):
        assert kit.same(h.actions[obs.step:nxt], chunk[: nxt - obs.step])
    for f in (0.30, 0.45, 0.60):
        res = worker.run(kit.job(arm, "reach", 3, "W", f, t_healthy=t_h))
        t_f = onset_step(f, t_h, 80)  # eq. 1
        assert res.record.t_f == t_f and res.record.t_healthy == t_h
        steps = [o.step for o, _ in SPY.log]
        assert t_f in steps  # q_f happens exactly at T_f
        i = steps.index(t_f)
        prev_obs, prev_chunk = SPY.log[i - 1]
        # before T_f the previous chunk was executed; at T_f its rest is discarded and the
        # fresh chunk of q_f starts
        assert kit.same(res.actions[prev_obs.step:t_f], prev_chunk[: t_f - prev_obs.step])
        assert kit.same(res.actions[t_f], SPY.log[i][1][0])
        if t_f % 8:
            assert not kit.same(res.actions[t_f], prev_chunk[t_f - prev_obs.step])
        # hard missing from q_f to the end, every other camera delivered
        for obs, _ in SPY.log:
            lost = obs.step >= t_f
            assert obs.frames["toy_wrist"].available is (not lost)
            assert obs.frames["toy_wrist"].provenance is \
                (Provenance.MISSING if lost else Provenance.CAMERA)
            assert obs.frames["toy_top"].available and obs.frames["toy_side"].available
        assert [q["frames"]["toy_wrist"] for q in res.queries] == \
            ["missing" if q["step"] >= t_f else "camera" for q in res.queries]


def test_only_delivered_cameras_are_rendered_and_only_at_queries(worker, kit):
    arm = kit.arm()
    h = healthy(worker, kit, arm, scene=5)
    env = ToySuite.live[-1]
    env.renders.clear()
    res = worker.run(kit.job(arm, "reach", 5, "B", 0.45, t_healthy=h.record.steps))
    t_f = res.record.t_f
    qsteps = [q["step"] for q in res.queries]
    expected = {(c.name, s) for s in qsteps if s < t_f for c in CAMERAS}
    assert set(env.renders) == expected and len(env.renders) == len(expected)
    assert res.record.stats["renders"] == len(expected)
    env.renders.clear()
    res = worker.run(kit.job(arm, "reach", 5, "T", 0.30, t_healthy=h.record.steps))
    t_f = res.record.t_f
    assert {(c, s) for c, s in env.renders if s >= t_f} == \
        {("toy_wrist", q["step"]) for q in res.queries if q["step"] >= t_f}


def test_episode_ends_at_success_or_horizon(worker, kit):
    h = healthy(worker, kit, kit.arm(), task="reach-low", scene=1)
    assert h.record.success and h.record.steps < 23
    idle = worker.run(kit.job(kit.arm("idle", "idle"), "reach-low", 1))
    assert idle.record.status == "ok" and not idle.record.success
    assert idle.record.steps == 23 and idle.record.t_healthy is None  # T_max of reach-low


def test_same_job_same_rollout_in_a_fresh_worker(toy, kit):
    route = {"predictor": {"name": "toy-hold"}, "gate": {"name": "toy-age"}}
    arm = kit.arm(routes={"wrist": route, "all_vision": route})
    a, b = Worker(toy), Worker(toy)
    ha = a.run(kit.job(arm, "reach", 2))
    a.run(kit.job(arm, "reach-low", 4))  # history in worker a must not matter
    jobs = [kit.job(arm, "reach", 2, "W", 0.3, t_healthy=ha.record.steps),
            kit.job(arm, "reach", 2, fault="burst:all@0.3:p=0.3:length=6",
                    t_healthy=ha.record.steps)]
    for job in jobs:
        ra, rb = a.run(job), b.run(job)
        assert ra.record.status == "ok"
        assert kit.outcome(ra.record) == kit.outcome(rb.record)
        assert kit.same(ra.actions, rb.actions)
        assert kit.strip(ra.queries) == kit.strip(rb.queries)
        assert ra.trace == rb.trace
        # the route ran (its per-query records are part of what must be reproduced)
        assert any(q.get("routes", {}).get("wrist", {}).get("state") == "accepted"
                   for q in ra.queries)
    a.close(), b.close()


@pytest.mark.parametrize("mode, message", [
    ("raise", "policy.act at query 2 (step 16): RuntimeError: CUDA out of memory"),
    ("nan", "policy.act at query 2 (step 16): ValidationError: 1 validation error for "
            "ActionChunk\nactions\n  Value error, actions must be finite; NaN/inf in rows [3]"),
    ("shape", "policy.act at query 2 (step 16): returned actions of shape (16, 6); the policy "
              "declares (horizon, action_dim) = (16, 7)"),
    ("type", "policy.act at query 2 (step 16): returned ndarray, not ActionChunk"),
])
def test_policy_errors_make_errored_rollouts_and_the_worker_goes_on(worker, kit, mode, message):
    res = worker.run(kit.job(kit.arm("b", "broken", {"mode": mode, "at_query": 2}), "reach", 7))
    rec = res.record
    assert rec.status == "errored" and not rec.success
    assert rec.error.startswith(message)
    assert healthy(worker, kit, kit.arm(), scene=7).record.success  # the worker is fine


def test_contract_mismatches_are_named(worker, kit):
    res = worker.run(kit.job(kit.arm("w", "wrong-camera")))
    assert res.record.status == "errored"
    assert "policy expects camera 'agentview' but the env has ['toy_side', 'toy_top', " \
           "'toy_wrist']" in res.record.error
    res = worker.run(kit.job(kit.arm(horizon=8)))
    assert res.record.error.endswith("arm 'servo': horizon is 8 but the policy declares an "
                                     "action horizon of 16")


def test_privileged_expert_is_bound_and_marked(worker, kit):
    res = worker.run(kit.job(kit.arm("expert", "toy-expert"), "reach", 0))
    assert res.record.status == "ok" and res.record.success and res.record.privileged
    assert not healthy(worker, kit, kit.arm()).record.privileged


class RemotePolicy(ToyServo):
    """A policy client over a real loopback TCP socket (one line per query)."""

    def __init__(self, port):
        super().__init__()
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.f = self.sock.makefile("rwb")

    def act(self, obs):
        self.f.write(b"act\n")
        self.f.flush()
        line = self.f.readline()
        if not line:
            raise ConnectionError("policy server closed the connection")
        return super().act(obs)

    def close(self):
        self.sock.close()


def test_a_server_dying_mid_run_errors_its_rollouts_not_the_run(toy, kit, tmp_path):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    served = []

    def serve():  # answers ten queries, then the server process "dies"
        while len(served) < 10:  # the run makes the policy once up front: a first client
            conn, _ = srv.accept()
            with conn, conn.makefile("rwb") as f:
                while len(served) < 10 and f.readline():
                    f.write(b"ok\n")
                    f.flush()
                    served.append(1)
        srv.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()

    class P:
        @hookimpl
        def register_policies(register):
            register("remote", lambda: RemotePolicy(port))

    toy.register(P, name="remote-test")
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore

    with ResultsStore(tmp_path / "r.sqlite") as store:
        s = run_bench([kit.arm("remote", "remote")], store,
                      BenchConfig(suite="toy", tasks=("reach",), scenes=3, workers=0,
                                  cells=()), manager=toy)
        recs = store.rollouts()
    th.join(5)
    assert len(served) == 10
    assert [r.status for r in recs].count("ok") >= 1
    errored = [r for r in recs if r.status == "errored"]
    assert errored and all(not r.success for r in errored)
    assert "ConnectionError" in errored[0].error or "ConnectionRefused" in errored[0].error
    assert s.exit_code == 4 and len(s.errored) == len(errored) and len(recs) == 3
    assert "ERRORED: " in s.format()


def test_routed_arms_see_the_proprio_path_at_control_rate(worker, kit):
    """Motion budgets (Table 5) integrate the robot's path: every observation of an arm with
    routes carries the proprio after each control step since the previous query."""
    route = {"predictor": {"name": "toy-hold"}, "gate": {"name": "toy-age"}}
    plain = healthy(worker, kit, kit.arm("spy", "spy"), scene=3)
    assert all(obs.proprio_path is None for obs, _ in SPY.log)  # nothing routed: not recorded
    routed = worker.run(kit.job(kit.arm("spy", "spy", routes={"wrist": route}), "reach", 3,
                                "W", 0.3, t_healthy=plain.record.steps))
    assert routed.record.status == "ok", routed.record.error
    assert SPY.log[0][0].proprio_path is None  # query 0: no step before it
    for (prev, _), (obs, _) in zip(SPY.log, SPY.log[1:]):
        path = obs.proprio_path
        assert path.shape == (obs.step - prev.step, 9)  # one row per executed action
        assert kit.same(path[-1], obs.proprio)
        # the toy gripper moves SPEED per unit action, clipped to its box: the path is the
        # executed actions integrated step by step, not a chord between the two queries
        pos = prev.proprio[:3]
        for row, a in zip(path, routed.actions[prev.step:obs.step]):
            pos = np.clip(pos + 0.01 * np.clip(a[:3], -1, 1), [-0.25, -0.25, 0.0],
                          [0.25, 0.25, 0.3])
            assert np.allclose(row[:3], pos)
