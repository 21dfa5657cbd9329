"""The router: eq. 5 (real / predicted / missing) and eq. 9 (withdrawal is final)."""

import numpy as np
import pytest

from mail_sdk import CameraSpec, EnvSpec, Frame, Observation, Prediction, Provenance, Role, Verdict
from mail_sdk.routing import Route, Router, RoutingError

WRIST = CameraSpec(name="wrist", role=Role.WRIST, height=8, width=8)
LEFT = CameraSpec(name="left", role=Role.THIRD_PERSON, height=8, width=8)
RIGHT = CameraSpec(name="right", role=Role.THIRD_PERSON, height=8, width=8)
CAMS = (WRIST, LEFT, RIGHT)
ENV = EnvSpec(cameras=CAMS, action_dim=7, proprio_dim=9)


def obs(q: int, missing=(), value=None) -> Observation:
    frames = {}
    for i, c in enumerate(CAMS):
        if c.name in missing:
            frames[c.name] = Frame.missing(c.name, step=8 * q)
        else:
            px = np.full(c.shape, value if value is not None else 10 * q + i, np.uint8)
            frames[c.name] = Frame(camera=c.name, pixels=px, provenance=Provenance.CAMERA,
                                   step=8 * q)
    return Observation(frames=frames, proprio=np.zeros(9), instruction="go", step=8 * q, query=q)


class Recorder:
    """A predictor that logs every call and predicts pixel value 200 + call count."""

    def __init__(self):
        self.starts, self.calls = [], []

    def start(self, lost, history, env):
        self.starts.append(([c.name for c in lost], list(history), env))
        self.n = 0

    def predict(self, observation, executed):
        self.calls.append((observation, np.array(executed)))
        self.n += 1
        lost = self.starts[-1][0]
        return Prediction(frames={n: np.full((8, 8, 3), 200 + self.n, np.uint8) for n in lost},
                          diagnostics={"score": float(self.n)}, generations=self.n)


class Threshold:
    """Accepts while diagnostics['score'] ≤ limit; logs what it was asked."""

    def __init__(self, limit=99.0):
        self.limit, self.seen = limit, []

    def check(self, diagnostics, *, role, steps_since_onset, generations):
        self.seen.append((dict(diagnostics), role, steps_since_onset, generations))
        ok = diagnostics.get("score", 0.0) <= self.limit
        return Verdict(accept=ok, failed=() if ok else ("score",))


def test_available_frames_pass_through_and_predictor_is_not_called():
    # eq. 5 first case: m_q = 1 → the real frame, whatever the route could predict.
    pred = Recorder()
    router = Router(CAMS, ENV, {Role.WRIST: Route(pred, Threshold(), "rec")})
    seen, records = router.route(obs(0), np.zeros((0, 7)))
    assert records == {}
    assert all(f.provenance is Provenance.CAMERA for f in seen.frames.values())
    assert pred.starts == [] and pred.calls == []


def test_missing_role_gets_prediction_while_accepted_then_missing_for_good():
    pred, gate = Recorder(), Threshold(limit=2)
    router = Router(CAMS, ENV, {Role.WRIST: Route(pred, gate, "rec")})
    router.route(obs(0), np.zeros((0, 7)))
    router.route(obs(1), np.ones((8, 7)))
    got = []
    for q in range(2, 7):
        seen, rec = router.route(obs(q, missing={"wrist"}), np.full((8, 7), q))
        got.append((seen.frames["wrist"].provenance, rec[Role.WRIST].state))
    # eq. 5 second case for ρ = 1 (scores 1, 2); eq. 9: the first ρ = 0 (score 3) withdraws
    # the route, and it stays withdrawn although the predictor is never asked again.
    assert got == [(Provenance.PREDICTED, "accepted"), (Provenance.PREDICTED, "accepted"),
                   (Provenance.MISSING, "withdrawn"), (Provenance.MISSING, "off"),
                   (Provenance.MISSING, "off")]
    assert len(pred.calls) == 3
    st = router.states[Role.WRIST]
    assert (st.accepted, st.withdrawn_query, st.withdrawn_step, st.failed) == \
        (False, 4, 32, ("score",))
    # The gate sees steps since the loss began and the generations of the route.
    assert [(s, g) for _, _, s, g in gate.seen] == [(0, 1), (8, 2), (16, 3)]
    assert all(r is Role.WRIST for _, r, _, _ in gate.seen)


def test_predictor_receives_only_the_runtime_history_and_executed_actions():
    pred = Recorder()
    router = Router(CAMS, ENV, {Role.WRIST: Route(pred, Threshold(), "rec")})
    router.route(obs(0), np.zeros((0, 7)))
    router.route(obs(1), np.ones((8, 7)))
    router.route(obs(2, missing={"wrist"}), np.full((3, 7), 2.0))  # chunk discarded at T_f
    router.route(obs(3, missing={"wrist"}), np.full((8, 7), 3.0))
    lost, history, env = pred.starts[0]
    assert lost == ["wrist"] and env is ENV
    # history: the observations delivered before q_f, real frames only
    assert [h.query for h in history] == [0, 1]
    assert all(f.provenance is Provenance.CAMERA for h in history for f in h.frames.values())
    # predict: the observation with the lost camera missing, plus executed actions since the
    # previous query
    (o2, e2), (o3, e3) = pred.calls
    assert not o2.frames["wrist"].available and o2.frames["left"].available
    assert e2.shape == (3, 7) and np.all(e2 == 2.0) and np.all(e3 == 3.0)


def test_third_person_cameras_are_admitted_and_withdrawn_together():
    pred, gate = Recorder(), Threshold(limit=1)
    router = Router(CAMS, ENV, {Role.THIRD_PERSON: Route(pred, gate, "tp")})
    router.route(obs(0), np.zeros((0, 7)))
    s1, r1 = router.route(obs(1, missing={"left", "right"}), np.zeros((8, 7)))
    s2, r2 = router.route(obs(2, missing={"left", "right"}), np.zeros((8, 7)))
    assert pred.starts[0][0] == ["left", "right"]  # one route serves both cameras
    assert [s1.frames[c].provenance for c in ("left", "right")] == [Provenance.PREDICTED] * 2
    assert [s2.frames[c].provenance for c in ("left", "right")] == [Provenance.MISSING] * 2
    assert list(r1) == [Role.THIRD_PERSON] and r2[Role.THIRD_PERSON].state == "withdrawn"
    assert s1.frames["wrist"].provenance is Provenance.CAMERA


def test_a_first_block_that_fails_is_never_shown():
    # c_{q_f} = 1 admits the route; its first prediction is still checked before use.
    router = Router(CAMS, ENV, {Role.WRIST: Route(Recorder(), Threshold(limit=0), "rec")})
    router.route(obs(0), np.zeros((0, 7)))
    seen, rec = router.route(obs(1, missing={"wrist"}), np.zeros((8, 7)))
    assert seen.frames["wrist"].provenance is Provenance.MISSING
    assert rec[Role.WRIST].state == "withdrawn" and rec[Role.WRIST].failed == ("score",)


def test_all_vision_route_serves_each_role_under_B_and_no_route_means_missing():
    w, tp, allw, allt = Recorder(), Recorder(), Recorder(), Recorder()
    router = Router(CAMS, ENV,
                    {Role.WRIST: Route(w, Threshold(), "w"),
                     Role.THIRD_PERSON: Route(tp, Threshold(), "t")},
                    {Role.WRIST: Route(allw, Threshold(), "all"),
                     Role.THIRD_PERSON: Route(allt, Threshold(), "all")})
    router.route(obs(0), np.zeros((0, 7)))
    seen, rec = router.route(obs(1, missing={"wrist", "left", "right"}), np.zeros((8, 7)))
    assert w.calls == [] and tp.calls == []
    assert allw.starts[0][0] == ["wrist"] and allt.starts[0][0] == ["left", "right"]
    assert all(f.provenance is Provenance.PREDICTED for f in seen.frames.values())
    # Without any route every lost role stays missing (eq. 5, third case).
    bare = Router(CAMS, ENV)
    bare.route(obs(0), np.zeros((0, 7)))
    seen, rec = bare.route(obs(1, missing={"wrist"}), np.zeros((8, 7)))
    assert seen.frames["wrist"].provenance is Provenance.MISSING
    assert rec[Role.WRIST].state == "none"


def test_recovery_uses_real_frames_and_withdrawal_survives_it():
    pred, gate = Recorder(), Threshold(limit=1)
    router = Router(CAMS, ENV, {Role.WRIST: Route(pred, gate, "rec")})
    router.route(obs(0), np.zeros((0, 7)))
    router.route(obs(1, missing={"wrist"}), np.zeros((8, 7)))          # accepted
    seen, rec = router.route(obs(2), np.zeros((8, 7)))                 # camera is back
    assert seen.frames["wrist"].provenance is Provenance.CAMERA and rec == {}
    router.route(obs(3, missing={"wrist"}), np.zeros((8, 7)))          # lost again: restart
    assert len(pred.starts) == 2 and [h.query for h in pred.starts[1][1]] == [0, 1, 2]
    router.route(obs(4, missing={"wrist"}), np.zeros((8, 7)))          # score 2 → withdrawn
    router.route(obs(5), np.zeros((8, 7)))
    seen, rec = router.route(obs(6, missing={"wrist"}), np.zeros((8, 7)))
    assert rec[Role.WRIST].state == "off" and len(pred.starts) == 2    # eq. 9: final
    router.reset()                                                     # a new episode
    router.route(obs(0), np.zeros((0, 7)))
    seen, rec = router.route(obs(1, missing={"wrist"}), np.zeros((8, 7)))
    assert rec[Role.WRIST].state == "accepted"


class BadShape(Recorder):
    def predict(self, observation, executed):
        return Prediction(frames={"wrist": np.zeros((4, 4, 3), np.uint8)})


class Silent(Recorder):
    def predict(self, observation, executed):
        return Prediction(frames={})


class Crashing(Recorder):
    def predict(self, observation, executed):
        raise ConnectionError("world model server went away")


@pytest.mark.parametrize("predictor, message", [
    (BadShape(), "route 'bad' for wrist at query 1: camera 'wrist' (prediction): expected uint8 "
                 "image of shape (8, 8, 3), got uint8 (4, 4, 3)"),
    (Silent(), "route 'bad' for wrist at query 1: prediction lacks camera 'wrist' (got [])"),
    (Crashing(), "route 'bad' for wrist at query 1: predictor raised ConnectionError: world "
                 "model server went away"),
])
def test_broken_predictors_fail_with_the_route_and_query_named(predictor, message):
    router = Router(CAMS, ENV, {Role.WRIST: Route(predictor, Threshold(), "bad")})
    router.route(obs(0), np.zeros((0, 7)))
    with pytest.raises(RoutingError) as e:
        router.route(obs(1, missing={"wrist"}), np.zeros((8, 7)))
    assert str(e.value) == message
