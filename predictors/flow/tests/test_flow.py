"""The flow route (eq. 6, eq:flow) on synthetic scenes with known motion.

A translating scene is a crop window sliding over a smooth random texture by an integer
number of pixels per query, so the true next frames are known exactly.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mail_sdk import CameraSpec, EnvSpec, Frame, Observation, Prediction, Provenance, Role
from mail_sdk.cli import main as mail_main
from mail_sdk.plugins import PluginError, make_gate, make_predictor
from mail_flow.motion import quat_angle
from mail_flow.predictor import FlowPredictor

H = W = 128
WRIST = CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST, height=H, width=W)
LEFT = CameraSpec(name="agentview_left", role=Role.THIRD_PERSON, height=H, width=W)
RIGHT = CameraSpec(name="agentview_right", role=Role.THIRD_PERSON, height=H, width=W)
LAYOUT = {"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)}
ENV = EnvSpec(cameras=(WRIST, LEFT, RIGHT), action_dim=7, proprio_dim=9, proprio_layout=LAYOUT)
MOBILE = EnvSpec(cameras=(WRIST, LEFT, RIGHT), action_dim=7, proprio_dim=12,
                 proprio_layout={**LAYOUT, "base_pos": (9, 11), "base_yaw": (11, 12)})
NO_ACTIONS = np.zeros((8, 7))


def _texture(seed: int) -> np.ndarray:
    t = np.random.default_rng(seed).integers(0, 256, (512, 512, 3)).astype(np.float32)
    t = cv2.GaussianBlur(t, (0, 0), 3)
    return ((t - t.min()) / (t.max() - t.min()) * 255).astype(np.uint8)


TEX = {0: _texture(0), 1: _texture(1), 2: _texture(2)}


def scene(t: float, v=(2, 1), seed=0) -> np.ndarray:
    """Frame at query t of a view translating by v px per query (content moves by +v)."""
    x0, y0 = int(round(150 - t * v[0])), int(round(150 - t * v[1]))
    return np.ascontiguousarray(TEX[seed][y0:y0 + H, x0:x0 + W])


def proprio(pos=(0.0, 0.0, 0.0), yaw=0.0, base=None) -> np.ndarray:
    # eef quaternion in robosuite's (x, y, z, w) order: a rotation of `yaw` about z.
    q = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    p = [*pos, *q, 0.04, -0.04]
    if base is not None:
        p += [base[0], base[1], base[2]]
    return np.asarray(p)


def obs(q: int, pixels: dict[str, np.ndarray | None], prop=None, step=None) -> Observation:
    step = 8 * q if step is None else step
    frames = {}
    for cam in (WRIST, LEFT, RIGHT):
        px = pixels.get(cam.name)
        frames[cam.name] = (Frame(camera=cam.name, pixels=px, provenance=Provenance.CAMERA,
                                  step=step) if px is not None else Frame.missing(cam.name, step))
    return Observation(frames=frames, proprio=proprio() if prop is None else prop,
                       instruction="lift the cube", step=step, query=q)


def started(history_frames, cams=(WRIST,), env=ENV, **config) -> FlowPredictor:
    """A flow predictor started at q_f = len(history_frames) on the given frames."""
    p = FlowPredictor(FlowPredictor.Config(**config))
    history = [obs(q, {c.name: f for c in cams}) for q, f in enumerate(history_frames)]
    p.start(list(cams), history, env)
    return p


def interior_error(a: np.ndarray, b: np.ndarray, margin: int) -> float:
    d = np.abs(a.astype(np.float32) - b.astype(np.float32))
    return float(d[margin:-margin, margin:-margin].mean())


# -- prediction quality ----------------------------------------------------------------------

@pytest.mark.parametrize("v", [(2, 1), (-3, 0), (0, 4)])
def test_translating_scene_predicts_next_frames_with_small_error(v):
    # eq. 6: Î_q = Warp(I_{q_f−1}, F, q − q_f + 1); with q_f = 2 the frame at query q is scene(q).
    p = started([scene(0, v), scene(1, v)])
    for q in range(2, 6):
        pred = p.predict(obs(q, {}), NO_ACTIONS)
        truth, copy = scene(q, v), scene(1, v)
        margin = (q + 1) * max(map(abs, v)) + 2   # pixels shifted in from outside the view
        err = interior_error(pred.frames[WRIST.name], truth, margin)
        base = interior_error(copy, truth, margin)
        assert err < 1.0, f"q={q}: mean |error| {err:.2f} grey levels"
        assert err < 0.05 * base, f"q={q}: {err:.2f} vs copy-last-frame {base:.2f}"
        assert pred.frames[WRIST.name].dtype == np.uint8
        assert pred.frames[WRIST.name].shape == WRIST.shape


def test_confidence_falls_as_the_extrapolation_horizon_grows():
    p = started([scene(0), scene(1)])
    d = [p.predict(obs(q, {}), NO_ACTIONS).diagnostics for q in range(2, 14)]
    conf = [x["flow_confidence"] for x in d]
    assert all(b < a for a, b in zip(conf, conf[1:])), conf
    assert [x["horizon"] for x in d] == list(range(1, 13))  # k = q − q_f + 1
    # C_k = P · D_k · V_k, each term as documented.
    for x in d:
        assert x["flow_confidence"] == pytest.approx(
            x["photometric_consistency"] * x["drift"] * x["valid_fraction"])
    assert d[0]["photometric_consistency"] > 0.9    # the flow explains I_{q_f−1} from I_{q_f−2}
    drift = [x["drift"] for x in d]
    valid = [x["valid_fraction"] for x in d]
    assert all(b < a for a, b in zip(drift, drift[1:]))
    assert all(b < a for a, b in zip(valid, valid[1:]))
    # V_k for a (2, 1) px/query translation: sources leave the image by 2k columns and k rows.
    for k, x in enumerate(d, start=1):
        expect = (W - 1 - 2 * k + 1) * (H - 1 - k + 1) / (H * W)
        assert x["valid_fraction"] == pytest.approx(expect, abs=0.02)


def test_faster_motion_means_lower_confidence():
    slow = started([scene(0, (1, 0)), scene(1, (1, 0))]).predict(obs(6, {}), NO_ACTIONS)
    fast = started([scene(0, (5, 0)), scene(1, (5, 0))]).predict(obs(6, {}), NO_ACTIONS)
    assert fast.diagnostics["flow_magnitude_px"] > 4 * slow.diagnostics["flow_magnitude_px"]
    assert fast.diagnostics["drift"] < slow.diagnostics["drift"]
    assert fast.diagnostics["flow_confidence"] < slow.diagnostics["flow_confidence"]


def test_static_view_is_served_unchanged_with_full_valid_fraction():
    p = started([scene(1), scene(1)])
    a = p.predict(obs(2, {}), NO_ACTIONS)
    b = p.predict(obs(30, {}), NO_ACTIONS)
    # Farnebäck on two identical frames returns a near-zero field (< 0.1 px here).
    assert np.abs(a.frames[WRIST.name].astype(int) - scene(1)).max() <= 1
    assert a.diagnostics["flow_magnitude_px"] < 0.1
    assert a.diagnostics["valid_fraction"] > 0.99
    assert a.diagnostics["photometric_consistency"] == pytest.approx(1.0, abs=1e-3)
    # Even a static view's confidence decays: the scene may start moving at any time.
    assert b.diagnostics["flow_confidence"] < a.diagnostics["flow_confidence"] < 1.0


def test_inconsistent_pair_has_low_photometric_consistency():
    good = started([scene(0), scene(1)]).predict(obs(2, {}), NO_ACTIONS).diagnostics
    bad = started([scene(0, seed=1), scene(1, seed=2)]).predict(obs(2, {}), NO_ACTIONS)
    assert bad.diagnostics["photometric_consistency"] < 0.3
    assert good["photometric_consistency"] > 3 * bad.diagnostics["photometric_consistency"]


def test_single_available_frame_gives_zero_flow_and_zero_confidence():
    p = started([scene(3)])
    pred = p.predict(obs(1, {}), NO_ACTIONS)
    assert np.array_equal(pred.frames[WRIST.name], scene(3))    # no flow: the last frame
    assert pred.diagnostics["flow_magnitude_px"] == 0.0
    assert pred.diagnostics["flow_confidence"] == 0.0            # P = single_frame_consistency
    q = started([scene(3)], single_frame_consistency=0.5).predict(obs(1, {}), NO_ACTIONS)
    assert 0.0 < q.diagnostics["flow_confidence"] <= 0.5


def test_uses_the_last_two_available_frames_only():
    # Query 2's frame is missing (a dropout before onset): flow comes from queries 1 and 3,
    # one interval of two queries; query 0's unrelated frame is ignored.
    v = (2, 0)
    history = [obs(0, {WRIST.name: scene(0, seed=1)}), obs(1, {WRIST.name: scene(1, v)}),
               obs(2, {}), obs(3, {WRIST.name: scene(3, v)})]
    p = FlowPredictor()
    p.start([WRIST], history, ENV)
    pred = p.predict(obs(4, {}), NO_ACTIONS)
    assert pred.diagnostics["horizon"] == pytest.approx(0.5)   # one query of a 2-query interval
    assert pred.diagnostics["flow_magnitude_px"] == pytest.approx(4.0, abs=0.3)
    assert interior_error(pred.frames[WRIST.name], scene(4, v), 8) < 1.0


def test_control_step_horizon_accounts_for_the_chunk_cut_at_onset():
    # Frames at steps 0 and 8; the onset query q_f comes at step 13 (the chunk was cut short),
    # so the view has moved 5/8 of an interval, not a whole one.
    v = (8, 0)
    p = started([scene(0, v), scene(1, v)], horizon="control_steps")
    pred = p.predict(obs(2, {}, step=13), NO_ACTIONS)
    assert pred.diagnostics["horizon"] == pytest.approx(5 / 8)
    assert interior_error(pred.frames[WRIST.name], scene(13 / 8, v), 16) < 2.0
    q = started([scene(0, v), scene(1, v)]).predict(obs(2, {}, step=13), NO_ACTIONS)
    assert q.diagnostics["horizon"] == 1.0                      # eq. 6's query count


def test_all_vision_loss_serves_both_third_person_cameras():
    frames = [{LEFT.name: scene(t, (1, 0)), RIGHT.name: scene(t, (0, 3), seed=1)}
              for t in (0, 1)]
    p = FlowPredictor()
    p.start([LEFT, RIGHT], [obs(q, f) for q, f in enumerate(frames)], ENV)
    pred = p.predict(obs(2, {}), NO_ACTIONS)
    assert set(pred.frames) == {LEFT.name, RIGHT.name}
    d = pred.diagnostics
    # The route's confidence is its worst camera's (the two are admitted together).
    assert d["flow_confidence"] == min(d[f"flow_confidence/{LEFT.name}"],
                                       d[f"flow_confidence/{RIGHT.name}"])
    assert d[f"flow_confidence/{RIGHT.name}"] < d[f"flow_confidence/{LEFT.name}"]


def test_deterministic():
    runs = []
    for _ in range(2):
        p = started([scene(0), scene(1)])
        runs.append([p.predict(obs(q, {}), NO_ACTIONS) for q in range(2, 5)])
    for a, b in zip(*runs):
        assert np.array_equal(a.frames[WRIST.name], b.frames[WRIST.name])
        assert a.diagnostics == b.diagnostics


# -- motion since the last real frame ---------------------------------------------------------

def test_motion_accumulates_end_effector_path_since_the_last_real_frame():
    p = started([scene(0), scene(1)])   # the last real frame (q_f − 1 = 1) at the origin
    # The eef goes 0.03 m along x and back, turning 0.1 rad per query about z, from onset on.
    path = [(0.0, 0.0), (0.03, 0.1), (0.0, 0.2), (0.03, 0.3)]
    d = [p.predict(obs(2 + i, {}, prop=proprio((x, 0, 0), yaw)), NO_ACTIONS).diagnostics
         for i, (x, yaw) in enumerate(path)]
    assert d[0]["motion_translation"] == 0.0 and d[0]["motion_rotation"] == 0.0   # at q_f
    assert d[-1]["motion_translation"] == pytest.approx(0.09)   # path length, not net distance
    assert d[-1]["motion_rotation"] == pytest.approx(0.3)
    assert d[-1]["base_translation"] == 0.0                      # fixed base: absent → 0


def test_motion_between_the_last_real_frame_and_onset_counts():
    """eq. 6 serves Warp(I_{q_f−1}, F, q − q_f + 1): the served view has to explain all the
    camera motion since I_{q_f−1} was taken, the q_f − 1 → q_f interval included."""
    p = FlowPredictor()
    history = [obs(0, {WRIST.name: scene(0)}, prop=proprio((0.00, 0, 0))),
               obs(1, {WRIST.name: scene(1)}, prop=proprio((0.01, 0, 0), 0.05))]   # q_f − 1
    p.start([WRIST], history, ENV)
    d = p.predict(obs(2, {}, prop=proprio((0.05, 0, 0), 0.25)), NO_ACTIONS).diagnostics  # q_f
    assert d["motion_translation"] == pytest.approx(0.04)   # from q_f − 1, not 0 at q_f
    assert d["motion_rotation"] == pytest.approx(0.2)
    # the motion before the last real frame (q = 0 → 1) is not the route's: not counted
    assert d["eef_translation"] == pytest.approx(0.04)


def test_motion_is_the_path_at_control_rate_not_the_chord_between_queries():
    """Table 5's motion budget bounds the accumulated motion: an arm that goes out and comes
    back within one query interval has moved, although the two queries see the same pose."""
    p = started([scene(0), scene(1)])
    out_and_back = [proprio((x, 0, 0), yaw) for x, yaw in
                    [(0.01, 0.05), (0.02, 0.1), (0.03, 0.15), (0.04, 0.2),
                     (0.03, 0.15), (0.02, 0.1), (0.01, 0.05), (0.0, 0.0)]]
    at_q = obs(2, {}, prop=out_and_back[-1]).model_copy(
        update={"proprio_path": np.stack(out_and_back)})
    d = p.predict(at_q, NO_ACTIONS).diagnostics
    assert d["motion_translation"] == pytest.approx(0.08)   # sampled at queries: 0
    assert d["motion_rotation"] == pytest.approx(0.4)
    # a runtime without a recorded path falls back to the chord between queries
    chord = started([scene(0), scene(1)]).predict(obs(2, {}, prop=out_and_back[-1]),
                                                  NO_ACTIONS).diagnostics
    assert chord["motion_translation"] == 0.0


def test_path_motion_withdraws_a_route_whose_query_samples_stay_inside_the_budget(manager):
    """The gate (eq. 8) rejects on the path-length budget although every query is back home."""
    gate = make_gate("flow")
    p = make_predictor("flow")
    p.start([WRIST], [obs(0, {WRIST.name: scene(0)}), obs(1, {WRIST.name: scene(1)})], ENV)
    # out 5 mm and back twice per query interval: 2 cm of path, every query at the origin
    wiggle = np.stack([proprio((x, 0, 0)) for x in (0.0025, 0.005, 0.0025, 0.0) * 2])
    verdicts = []
    for i in range(12):
        at_q = obs(2 + i, {}).model_copy(update={"proprio_path": wiggle})
        pred = p.predict(at_q, NO_ACTIONS)
        verdicts.append(gate.check(pred.diagnostics, role=Role.WRIST,
                                   steps_since_onset=8 * i, generations=0))
    # Tenancy holds through 56 steps (0.16 m spent); the first check, at 64 steps, finds
    # 0.18 m > 0.15 m.
    assert [v.accept for v in verdicts] == [True] * 8 + [False] * 4
    assert verdicts[8].failed == ("motion_translation",)


def test_quaternion_order_does_not_change_the_rotation_budget():
    a, b = proprio(yaw=0.2)[3:7], proprio(yaw=0.5)[3:7]         # (x, y, z, w)
    wxyz = lambda q: np.roll(q, 1)                              # noqa: E731
    assert quat_angle(a, b) == pytest.approx(0.3)
    assert quat_angle(wxyz(a), wxyz(b)) == pytest.approx(0.3)
    assert quat_angle(a, -b) == pytest.approx(0.3)              # q and −q: same rotation


def test_wrist_budget_counts_base_motion_third_person_base_only():
    def run(cams):
        frames = [{c.name: scene(t) for c in cams} for t in (0, 1)]
        p = FlowPredictor()
        p.start(list(cams), [obs(q, f, prop=proprio(base=(0, 0, 0))) for q, f in
                             enumerate(frames)], MOBILE)
        p.predict(obs(2, {}, prop=proprio((0, 0, 0), 0.0, base=(0, 0, 0))), NO_ACTIONS)
        return p.predict(obs(3, {}, prop=proprio((0.05, 0, 0), 0.1, base=(0.2, 0, 0.3))),
                         NO_ACTIONS).diagnostics
    wrist, third = run((WRIST,)), run((LEFT, RIGHT))
    assert wrist["motion_translation"] == pytest.approx(0.05 + 0.2)
    assert wrist["motion_rotation"] == pytest.approx(0.1 + 0.3)
    assert third["motion_translation"] == pytest.approx(0.2)
    assert third["motion_rotation"] == pytest.approx(0.3)


def test_route_is_withdrawn_by_the_gate_once_the_motion_budget_is_spent(manager):
    p = make_predictor("flow")
    gate = make_gate("flow")
    p.start([WRIST], [obs(0, {WRIST.name: scene(0, (1, 0))}),
                      obs(1, {WRIST.name: scene(1, (1, 0))})], ENV)
    verdicts = []
    for i in range(12):    # the eef moves 1.6 cm per query: over 0.15 m after 10 queries
        pred = p.predict(obs(2 + i, {}, prop=proprio((0.016 * i, 0, 0))), NO_ACTIONS)
        verdicts.append(gate.check(pred.diagnostics, role=Role.WRIST,
                                   steps_since_onset=8 * i, generations=0))
    assert [v.accept for v in verdicts] == [True] * 10 + [False] * 2
    # Queries 8 and 9 are past the tenancy (64, 72 steps) and inside the budget (0.128,
    # 0.144 m); query 10 has spent it (0.16 m) and is the first rejection.
    assert verdicts[10].failed == ("motion_translation",)


# -- errors and the contract ------------------------------------------------------------------

def test_errors_name_the_cause():
    p = FlowPredictor()
    with pytest.raises(ValueError, match="lost camera 'robot0_eye_in_hand' has no available"):
        p.start([WRIST], [obs(0, {})], ENV)
    with pytest.raises(ValueError, match=r"expected uint8 image of shape \(128, 128, 3\)"):
        p.start([WRIST], [obs(0, {WRIST.name: np.zeros((64, 64, 3), np.uint8)})], ENV)
    bad = EnvSpec(cameras=(WRIST,), action_dim=7, proprio_dim=9, proprio_layout={})
    with pytest.raises(ValueError, match="no 'eef_pos' slice"):
        p.start([WRIST], [obs(0, {WRIST.name: scene(0)})], bad)
    with pytest.raises(RuntimeError, match="before start"):
        FlowPredictor().predict(obs(0, {}), NO_ACTIONS)


def test_registered_with_config(manager):
    p = make_predictor("flow", horizon="control_steps", photometric_tau=0.2)
    assert isinstance(p, FlowPredictor) and p.config.horizon == "control_steps"
    with pytest.raises(PluginError, match="predictor 'flow'.*horizon: Input should be"):
        make_predictor("flow", horizon="seconds")
    pred = started([scene(0), scene(1)]).predict(obs(2, {}), NO_ACTIONS)
    assert isinstance(pred, Prediction)


def test_mail_check_predictor_flow_passes(manager, capsys):
    assert mail_main(["check", "predictor", "flow"]) == 0
    assert "all checks passed" in capsys.readouterr().out


def test_through_the_router_wrist_flow_route_until_the_budget_is_spent(manager):
    from mail_sdk.routing import Route, Router
    router = Router((WRIST, LEFT, RIGHT), ENV, routes={Role.WRIST: Route(
        make_predictor("flow"), make_gate("flow"), "flow/flow")})
    seen_prov = []
    for q in range(16):
        if q < 2:   # healthy: the wrist translates 1 px per query
            delivered = obs(q, {WRIST.name: scene(q, (1, 0)), LEFT.name: scene(q, seed=1),
                                RIGHT.name: scene(q, seed=2)})
        else:       # wrist lost at q_f = 2; the eef then moves 2.5 cm per query
            delivered = obs(q, {LEFT.name: scene(q, seed=1), RIGHT.name: scene(q, seed=2)},
                            prop=proprio((0.025 * (q - 2), 0, 0)))
        seen, _ = router.route(delivered, NO_ACTIONS)
        seen_prov.append(seen.frames[WRIST.name].provenance.value)
    # Tenancy holds the route through 56 steps (0.175 m already spent); the first check at
    # 64 steps (q = 10) finds 0.20 m > 0.15 m and withdraws it for good.
    assert seen_prov == ["camera"] * 2 + ["predicted"] * 8 + ["missing"] * 6
    assert router.states[Role.WRIST].failed == ("motion_translation",)


def test_base_rotation_from_a_base_quaternion():
    """RoboCasa365's state carries the base orientation as a quaternion (no base_yaw)."""
    import math

    from mail_flow.motion import MotionAccumulator

    env = EnvSpec(cameras=(), action_dim=12, proprio_dim=16,
                  proprio_layout={"base_pos": (0, 3), "base_quat": (3, 7), "eef_pos": (7, 10),
                                  "eef_quat": (10, 14), "gripper_qpos": (14, 16)})
    acc = MotionAccumulator(env)
    p = np.zeros(16)
    p[6] = p[13] = 1.0  # identity quaternions (xyzw)
    acc.update(p)
    q = p.copy()
    q[5], q[6] = math.sin(0.2), math.cos(0.2)  # base yawed by 0.4 rad
    q[0] = 0.1
    acc.update(q)
    assert math.isclose(acc.base_rotation, 0.4, rel_tol=1e-9)
    assert math.isclose(acc.base_translation, 0.1, rel_tol=1e-9)
    assert acc.of_role(wrist=False) == (acc.base_translation, acc.base_rotation)
