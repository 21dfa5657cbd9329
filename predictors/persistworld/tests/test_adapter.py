"""The world-model route adapter (eq. 7, eq:wm) driven by the deterministic stand-in backend.

The stand-in honours the real backend's call, so these tests exercise the adapter's own
logic: multi-view stacking, history selection, action-chunk conversion, out-of-domain
fraction, rollout memory updated with its own predictions, the auxiliary wrist view behind
d^w (eq. 10). The real PersistWorld pipeline needs a GPU: here only its failure path runs.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mail_sdk import CameraSpec, EnvSpec, Frame, Observation, Provenance, Role
from mail_sdk.constants import visual_disagreement
from mail_sdk.plugins import PluginError, make_gate, make_predictor
from mail_persistworld.backend import BackendUnavailable
from mail_persistworld.conditioning import normalize_bound
from mail_persistworld.predictor import PersistWorldPredictor, resize
from mail_persistworld.stand_in import StandInBackend

WRIST = CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST, height=64, width=64)
LEFT = CameraSpec(name="agentview_left", role=Role.THIRD_PERSON, height=64, width=64)
RIGHT = CameraSpec(name="agentview_right", role=Role.THIRD_PERSON, height=64, width=64)
ENV = EnvSpec(cameras=(WRIST, LEFT, RIGHT), action_dim=7, proprio_dim=9,
              proprio_layout={"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)})
LOST = (LEFT, RIGHT)                 # condition T: the third-person group
STILL = np.zeros((8, 7))


class Spy(StandInBackend):
    """The stand-in, recording what the adapter hands the model."""

    def __init__(self, config=None):
        super().__init__(config)
        self.inputs = []
        self.outputs = []

    def generate(self, current, history, action_cond, text, available=None):
        out = super().generate(current, history, action_cond, text, available)
        self.inputs.append((current.copy(), history.copy(), action_cond.copy(), text))
        self.available = available
        self.outputs.append(out.copy())
        return out


def textured(seed: int, shape=(64, 64, 3)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    return resize(small, shape[0], shape[1])   # smooth enough to shift meaningfully


def flat(value: int) -> np.ndarray:
    return np.full((64, 64, 3), value, np.uint8)


def proprio(x=0.0, y=0.0, z=1.0, yaw=0.0, width=0.08) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2),
                     width / 2, -width / 2])


def obs(q, pixels, prop=None, step=None, missing=()):
    step = 8 * q if step is None else step
    frames = {}
    for cam in (WRIST, LEFT, RIGHT):
        px = pixels.get(cam.name)
        frames[cam.name] = (Frame.missing(cam.name, step) if cam.name in missing or px is None
                            else Frame(camera=cam.name, pixels=px,
                                       provenance=Provenance.CAMERA, step=step))
    return Observation(frames=frames, proprio=proprio() if prop is None else prop,
                       instruction="lift the cube", step=step, query=q)


def healthy(q, seed=None, prop=None):
    s = q if seed is None else seed
    return obs(q, {WRIST.name: textured(3 * s), LEFT.name: textured(3 * s + 1),
                   RIGHT.name: textured(3 * s + 2)}, prop)


def route(n_history=3, spy=None, **config):
    spy = spy or Spy()
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in", **config),
                              backend=spy)
    p.start(LOST, [healthy(q) for q in range(n_history)], ENV)
    return p, spy


def after_onset(q, wrist, prop=None):
    return obs(q, {WRIST.name: wrist}, prop, missing=(LEFT.name, RIGHT.name))


# -- stacking, history selection, memory -----------------------------------------------------

def test_views_are_stacked_third_person_then_wrist_at_model_resolution():
    p, spy = route()
    p.predict(after_onset(3, textured(9)), STILL)
    current, history, cond, text = spy.inputs[0]
    assert current.shape == (3, 48, 64, 3)                       # (V, H, W, 3), model size
    last = healthy(2)                                            # M_{q_f−1}: the last real frames
    for i, cam in enumerate((LEFT, RIGHT, WRIST)):               # Ctrl-World: ext 1, ext 2, wrist
        assert np.array_equal(current[i], resize(last.frames[cam.name].pixels, 48, 64))
    assert history.shape == (6, 3, 48, 64, 3) and cond.shape == (11, 7)
    assert text is None                                          # the stand-in is not text-cond.


def test_explicit_view_order_is_honoured():
    p, spy = route(views=(WRIST.name, RIGHT.name, LEFT.name))
    p.predict(after_onset(3, textured(9)), STILL)
    current = spy.inputs[0][0]
    assert np.array_equal(current[0], resize(healthy(2).frames[WRIST.name].pixels, 48, 64))
    assert np.array_equal(current[2], resize(healthy(2).frames[LEFT.name].pixels, 48, 64))


def _ids(history):
    # Each history frame's wrist view identifies the query it came from.
    return [next(q for q in range(40) if np.array_equal(
        h[2], resize(textured(3 * q), 48, 64))) for h in history]


def test_history_frames_follow_history_idx():
    p, spy = route(n_history=20)
    p.predict(after_onset(20, textured(99)), STILL)
    # Ctrl-World's [0, 0, −12, −9, −6, −3] over memory entries of queries 0 … 19.
    assert _ids(spy.inputs[0][1]) == [0, 0, 8, 11, 14, 17]


def test_short_memory_takes_its_oldest_entry_for_far_indices():
    p, spy = route(n_history=4)
    p.predict(after_onset(4, textured(99)), STILL)
    assert _ids(spy.inputs[0][1]) == [0, 0, 0, 0, 0, 1]   # −12, −9, −6 → oldest; −3 → entry 1


def test_memory_is_updated_with_its_own_predictions_and_the_real_wrist():
    p, spy = route()
    moving = np.tile([0.5, -0.5, 0, 0, 0, 0, -1.0], (8, 1))
    wrist_q3 = textured(50)
    first = p.predict(after_onset(3, wrist_q3), moving)
    p.predict(after_onset(4, textured(51)), moving)
    block = spy.outputs[0]
    j = int(first.diagnostics["frame_index"])
    current_2 = spy.inputs[1][0]
    assert np.array_equal(current_2[0], block[j][0])    # lost views: the model's own output
    assert np.array_equal(current_2[1], block[j][1])
    assert np.array_equal(current_2[2], resize(wrist_q3, 48, 64))   # surviving wrist: real
    assert not np.array_equal(block[j][0], spy.inputs[0][0][0])      # the actions moved it
    assert first.frames[LEFT.name].shape == LEFT.shape                # served at camera size
    assert np.array_equal(first.frames[LEFT.name], resize(block[j][0], 64, 64))


def test_memory_is_bounded_to_what_history_idx_reaches():
    p, _ = route(n_history=40)
    assert len(p.memory) == 1 + 13          # index 0 kept, and the newest 13 entries


def test_slots_follow_the_backends_roles_and_may_stay_absent():
    # The policy sees one third-person camera and the wrist (the benchmark renders nothing
    # else); a model with slots (third-person, third-person, wrist) gets the second one absent.
    spy = Spy(StandInBackend.Config(view_roles=(Role.THIRD_PERSON, Role.THIRD_PERSON,
                                                Role.WRIST), absent_views=True))
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in"), backend=spy)
    seen = [obs(q, {WRIST.name: textured(3 * q), RIGHT.name: textured(3 * q + 2)})
            for q in range(3)]
    p.start((RIGHT,), seen, ENV)
    assert p.slot_names == [RIGHT.name, None, WRIST.name]
    pred = p.predict(obs(3, {WRIST.name: textured(9)}, missing=(RIGHT.name,)),
                     np.tile([0.5, 0.5, 0, 0, 0, 0, -1.0], (8, 1)))
    assert set(pred.frames) == {RIGHT.name}
    current, history, _, _ = spy.inputs[0]
    assert spy.available.tolist() == [True, False, True]
    assert not current[1].any() and not history[:, 1].any()      # absent: zeros, never pixels
    assert not p.memory[-1].views[1].any()
    assert "wrist_consistency" in pred.diagnostics


def test_a_backend_without_absent_views_needs_every_slot():
    spy = Spy(StandInBackend.Config(view_roles=(Role.THIRD_PERSON, Role.THIRD_PERSON,
                                                Role.WRIST)))
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in"), backend=spy)
    seen = [obs(0, {WRIST.name: textured(0), RIGHT.name: textured(2)})]
    with pytest.raises(ValueError, match=r"needs a camera in every view slot; the route's "
                                         r"cameras .* leave \['third_person'\] slot"):
        p.start((RIGHT,), seen, ENV)


# -- action conditioning and out-of-domain fraction ------------------------------------------

def test_executed_chunk_becomes_the_blocks_future_states():
    p, spy = route()
    chunk = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.1, 1.0], (8, 1))   # +x, turn about z, close
    p.predict(after_onset(3, textured(9)), chunk)
    cond = spy.inputs[0][2]
    low, high = p.state_low, p.state_high
    # Frames at 5 Hz from q−1 are control steps 0, 4, 8, 12, 16 at 20 Hz; after the 8
    # executed actions the state is held.
    expect = []
    for t in (0, 4, 8, 8, 8):
        grip = 0.0 if t == 0 else 1.0             # open fingers at q−1; then commanded close
        expect.append([0.05 * t, 0.0, 1.0, 0.0, 0.0, 0.05 * t, grip])
    want = normalize_bound(np.array(expect), low, high)
    np.testing.assert_allclose(cond[6:], want, atol=1e-6)
    # History rows are the memory frames' real states (all at the origin here).
    np.testing.assert_allclose(cond[:6], normalize_bound(np.array([[0, 0, 1, 0, 0, 0, 0]] * 6),
                                                         low, high), atol=1e-6)
    assert cond.dtype == np.float32 and np.all(np.abs(cond) <= 1.0)


def test_ood_fraction_against_stored_percentile_stats(tmp_path):
    stats = tmp_path / "stat.json"
    stats.write_text(json.dumps({"state_01": [-0.35, -0.35, 0.5, -4, -4, -4, -0.1],
                                 "state_99": [0.35, 0.35, 1.5, 4, 4, 4, 1.1]}))
    spy = Spy()
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in",
                                                           stats_path=str(stats)), backend=spy)
    p.start(LOST, [healthy(q, prop=proprio(x=0.30)) for q in range(3)], ENV)
    push = np.tile([1.0, 0, 0, 0, 0, 0, -1.0], (8, 1))     # +5 cm per step from x = 0.30
    pred = p.predict(after_onset(3, textured(9), prop=proprio(x=0.70)), push)
    # History rows (6) at x = 0.30 are inside; future rows at steps 0, 4, 8, 8, 8 are at
    # x = 0.30, 0.50, 0.70, 0.70, 0.70: four of eleven conditioning states are outside.
    assert pred.diagnostics["ood_fraction"] == pytest.approx(4 / 11)
    assert spy.inputs[0][2][7:, 0].tolist() == [1.0] * 4    # … and clipped to the bound
    inside = route()[0].predict(after_onset(3, textured(9)), STILL)
    assert inside.diagnostics["ood_fraction"] == 0.0


# -- diagnostics: d^w, visual change, moving, generations ------------------------------------

def test_wrist_consistency_compares_the_auxiliary_wrist_with_the_real_one():
    p, _ = route()
    same = p.predict(after_onset(3, healthy(2).frames[WRIST.name].pixels), STILL)
    assert same.diagnostics["wrist_consistency"] == 0.0   # a still block repeats the wrist
    q, spy = route()
    other = textured(77)                                  # the real wrist view changed a lot
    pred = q.predict(after_onset(3, other), STILL)
    j = int(pred.diagnostics["frame_index"])
    aux_wrist = spy.outputs[0][j][2]                      # Î^w_q, slot 2
    d = pred.diagnostics["wrist_consistency"]             # d^w = D(Î^w_q, I^w_q), eq. 10
    assert d == pytest.approx(visual_disagreement(aux_wrist, resize(other, 48, 64)))
    assert d > 0.05
    assert WRIST.name not in pred.frames                  # the auxiliary view is never served


def test_frozen_rollout_while_moving_is_rejected_by_the_gate(manager):
    gate = make_gate("world-model")
    p, _ = route()
    still = p.predict(after_onset(3, healthy(2).frames[WRIST.name].pixels), STILL)
    assert still.diagnostics["moving"] == 0.0 and still.diagnostics["visual_change"] == 0.0
    assert gate.check(still.diagnostics, role=Role.THIRD_PERSON, steps_since_onset=0,
                      generations=still.generations).accept
    # The arm moved 3 cm (proprio) but the block did not change: not following the actions.
    q, _ = route()
    frozen = q.predict(after_onset(3, healthy(2).frames[WRIST.name].pixels,
                                   prop=proprio(x=0.03)), STILL)
    assert frozen.diagnostics["moving"] == 1.0
    v = gate.check(frozen.diagnostics, role=Role.THIRD_PERSON, steps_since_onset=0,
                   generations=frozen.generations)
    assert v.failed == ("visual_change_moving",)
    # Commanded motion moves the picture: visual change above the minimum.
    r, _ = route()
    moved = r.predict(after_onset(3, healthy(2).frames[WRIST.name].pixels, prop=proprio(x=0.03)),
                      np.tile([0.5, 0.5, 0, 0, 0, 0, -1.0], (8, 1)))
    assert moved.diagnostics["visual_change"] > 0.002


def test_served_frame_is_the_one_nearest_the_elapsed_time():
    p, _ = route()
    # q−1 was at step 16; a full interval (8 steps = 0.4 s) is frame 2 of a 5 Hz block.
    assert p.predict(after_onset(3, textured(9)), STILL).diagnostics["frame_index"] == 2.0
    q, _ = route()
    late = obs(3, {WRIST.name: textured(9)}, step=16 + 14, missing=(LEFT.name, RIGHT.name))
    assert q.predict(late, STILL).diagnostics["frame_index"] == 4.0   # 0.7 s: the last frame
    r, _ = route()
    # Onset one step after q−1: the nearest frame would be frame 0, the conditioning frame
    # itself; the first generated frame is served instead.
    early = obs(3, {WRIST.name: textured(9)}, step=17, missing=(LEFT.name, RIGHT.name))
    assert r.predict(early, STILL[:1]).diagnostics["frame_index"] == 1.0


def test_generations_count_blocks_and_the_cap_withdraws_the_route(manager):
    gate = make_gate("world-model")
    p, _ = route()
    verdicts = []
    for q in range(3, 13):
        pred = p.predict(after_onset(q, healthy(2).frames[WRIST.name].pixels), STILL)
        assert pred.generations == q - 2
        verdicts.append(gate.check(pred.diagnostics, role=Role.THIRD_PERSON,
                                   steps_since_onset=8 * (q - 3), generations=pred.generations))
    assert [v.accept for v in verdicts] == [True] * 8 + [False] * 2   # 8 blocks = 64 steps
    assert verdicts[8].failed == ("generation_cap",)


def test_lost_wrist_reports_no_wrist_consistency_and_is_rejected(manager):
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in"))
    p.start((WRIST,), [healthy(q) for q in range(3)], ENV)
    o = obs(3, {LEFT.name: textured(1), RIGHT.name: textured(2)}, missing=(WRIST.name,))
    pred = p.predict(o, STILL)
    assert set(pred.frames) == {WRIST.name}
    assert "wrist_consistency" not in pred.diagnostics
    v = make_gate("world-model").check(pred.diagnostics, role=Role.WRIST, steps_since_onset=0,
                                       generations=pred.generations)
    assert v.failed == ("wrist_consistency",)


def test_deterministic():
    runs = []
    for _ in range(2):
        p, _ = route()
        chunk = np.tile([0.3, -0.2, 0.1, 0, 0, 0.05, 1.0], (8, 1))
        runs.append([p.predict(after_onset(q, textured(q)), chunk) for q in range(3, 6)])
    for a, b in zip(*runs):
        assert a.diagnostics == b.diagnostics
        assert all(np.array_equal(a.frames[k], b.frames[k]) for k in a.frames)


# -- errors, the real backend, registration --------------------------------------------------

def test_real_backend_says_what_is_missing(manager):
    with pytest.raises(BackendUnavailable) as e:
        make_predictor("persistworld")               # default backend: the real pipeline
    msg = str(e.value)
    assert "backend 'ctrl-world' cannot run here" in msg
    assert "backend_config.repo=None is not a PersistWorld / Ctrl-World checkout" in msg
    assert "backend_config.checkpoint=None" in msg and "stat.json" in msg
    assert "pip install" in msg and "diffusers" in msg
    assert isinstance(e.value, PluginError)          # `mail check` reports it as FAIL make


def test_errors_name_the_cause(tmp_path):
    with pytest.raises(ValueError, match="history_idx has 2 entries but backend 'stand-in' "
                                         "takes 6"):
        PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in",
                                                           history_idx=(0, -1)))
    with pytest.raises(PluginError, match="unknown world-model backend 'sora'"):
        PersistWorldPredictor(PersistWorldPredictor.Config(backend="sora"))
    with pytest.raises(PluginError, match="invalid backend_config: height: Input should be"):
        PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in",
                                                           backend_config={"height": -3}))
    (tmp_path / "bad.json").write_text('{"state_01": [0]}')
    with pytest.raises(ValueError, match="bad.json.*'state_01' and 'state_99'"):
        PersistWorldPredictor(PersistWorldPredictor.Config(
            backend="stand-in", stats_path=str(tmp_path / "bad.json")))
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in"))
    with pytest.raises(ValueError, match="no observation before onset has all of the model's"):
        p.start(LOST, [obs(0, {})], ENV)
    # The policy was given only the wrist: its lost third-person cameras have no view slot.
    with pytest.raises(ValueError, match=r"lost cameras \['agentview_left', 'agentview_right'\] "
                                         r"are not among the model's views"):
        p.start(LOST, [obs(0, {WRIST.name: flat(0)})], ENV)
    with pytest.raises(ValueError, match=r"views \['elbow'\] are not cameras of the env"):
        PersistWorldPredictor(PersistWorldPredictor.Config(
            backend="stand-in", views=("elbow",))).start(LOST, [healthy(0)], ENV)
    three = PersistWorldPredictor(PersistWorldPredictor.Config(
        backend="stand-in", backend_config={"num_views": 3}, views=(LEFT.name, WRIST.name)))
    with pytest.raises(ValueError, match="takes 3 views, the route has 2"):
        three.start(LOST, [healthy(0)], ENV)
    with pytest.raises(RuntimeError, match="before start"):
        p.predict(healthy(0), STILL)


def test_a_backend_returning_the_wrong_shape_is_named():
    class Broken(StandInBackend):
        def generate(self, current, history, action_cond, text, available=None):
            return np.zeros((1, 2, 3), np.uint8)
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="stand-in"), backend=Broken())
    p.start(LOST, [healthy(0)], ENV)
    with pytest.raises(ValueError, match="backend 'stand-in' returned uint8 \\(1, 2, 3\\), "
                                         "expected uint8 \\(5, 3, 48, 64, 3\\)"):
        p.predict(after_onset(1, textured(1)), STILL)


def test_registered_and_passes_the_predictor_check(manager):
    from mail_sdk import check as C
    p = make_predictor("persistworld", backend="stand-in")
    assert isinstance(p, PersistWorldPredictor)
    results = C.run_checks(p, [C.check_predictor_contract])
    assert all(r.ok for r in results), results


# -- through the router (eq. 5 / eq. 9, mail_sdk.routing) ------------------------------------

def test_through_the_router_the_route_serves_eight_blocks_then_is_withdrawn(manager):
    from mail_sdk.routing import Route, Router
    router = Router((WRIST, LEFT, RIGHT), ENV, routes={Role.THIRD_PERSON: Route(
        make_predictor("persistworld", backend="stand-in"), make_gate("world-model"),
        "persistworld/world-model")})
    provenance, states = [], []
    for q in range(14):
        delivered = healthy(q) if q < 3 else after_onset(q, healthy(2).frames[WRIST.name].pixels)
        seen, records = router.route(delivered, STILL)
        provenance.append(seen.frames[LEFT.name].provenance.value)
        assert seen.frames[LEFT.name].provenance is seen.frames[RIGHT.name].provenance
        states.append(records[Role.THIRD_PERSON].state if records else "healthy")
    assert provenance == ["camera"] * 3 + ["predicted"] * 8 + ["missing"] * 3
    assert states[3:] == ["accepted"] * 8 + ["withdrawn"] + ["off"] * 2
    assert router.states[Role.THIRD_PERSON].failed == ("generation_cap",)
