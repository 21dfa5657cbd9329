"""The vocabulary types validate what the paper's semantics require (§3.2, DESIGN.md)."""

import numpy as np
import pytest
from pydantic import ValidationError

from mail_sdk import (CELLS, ONSETS, ActionChunk, CameraSpec, Cell, Condition, Frame,
                      Observation, Provenance, Role, onset_step)


def img(h=8, w=8):
    return np.zeros((h, w, 3), np.uint8)


def test_nine_cells_in_paper_order():
    assert [c.name for c in CELLS] == ["W30", "W45", "W60", "T30", "T45", "T60",
                                       "B30", "B45", "B60"]
    assert ONSETS == (0.30, 0.45, 0.60)
    assert Cell.parse("t45") == Cell(condition=Condition.T, onset=0.45)


def test_cell_rejects_healthy_and_bad_names():
    with pytest.raises(ValidationError, match="healthy"):
        Cell(condition=Condition.H, onset=0.3)
    with pytest.raises(ValueError, match="unknown cell 'X30'.*W30"):
        Cell.parse("X30")


def test_condition_lost_roles():
    assert Condition.H.lost_roles == frozenset()
    assert Condition.W.lost_roles == {Role.WRIST}
    assert Condition.T.lost_roles == {Role.THIRD_PERSON}
    assert Condition.B.lost_roles == {Role.WRIST, Role.THIRD_PERSON}


@pytest.mark.parametrize("f,t_healthy,t_max,expected", [
    (0.30, 100, 500, 30),
    (0.45, 50, 500, 23),    # 22.5 + 0.5 = 23.0 → 23: .5 rounds up (eq. 1), not banker's rounding
    (0.30, 45, 500, 14),    # 13.5 → 14
    (0.60, 41, 500, 25),    # 24.6 → 25
    (0.30, 1, 500, 0),      # 0.8 → 0
    (0.60, 1000, 500, 499),  # clamped to T_max − 1
    (0.60, 833, 500, 499),  # 499.8 + 0.5 → 500 → clamped
])
def test_onset_step_eq1(f, t_healthy, t_max, expected):
    assert onset_step(f, t_healthy, t_max) == expected


@pytest.mark.parametrize("args,match", [
    ((1.5, 100, 500), r"onset fraction f must lie in \(0, 1\], got 1.5"),
    ((0.0, 100, 500), r"onset fraction f must lie in \(0, 1\], got 0.0"),
    ((-0.3, 100, 500), r"onset fraction f must lie in \(0, 1\], got -0.3"),
    ((0.3, -5, 500), r"t_healthy must be a whole number of steps ≥ 1, got -5"),
    ((0.3, 0, 500), r"t_healthy must be a whole number of steps ≥ 1, got 0"),
    ((0.3, 10.5, 500), r"t_healthy must be a whole number of steps ≥ 1, got 10.5"),
    ((0.3, 100, 0), r"t_max must be a whole number of steps ≥ 1, got 0"),
    ((float("nan"), 100, 500), r"f must be a finite number, got nan"),
    ((0.3, float("inf"), 500), r"t_healthy must be a finite number, got inf"),
    ((0.3, 100, None), r"t_max must be a finite number, got None"),
    ((0.3, True, 500), r"t_healthy must be a finite number, got True"),
])
def test_onset_step_names_the_bad_argument(args, match):
    with pytest.raises(ValueError, match=f"^onset_step: {match}$"):
        onset_step(*args)


def test_onset_step_accepts_the_edges_of_its_domain():
    assert onset_step(1.0, 40, 500) == 40 and onset_step(0.3, 1, 1) == 0
    assert onset_step(np.float64(0.45), np.int64(50), 500) == 23  # numpy scalars are numbers


def test_missing_frame_carries_no_pixels():
    Frame.missing("wrist", step=3)
    with pytest.raises(ValidationError, match="'wrist'.*missing frame carries no pixels"):
        Frame(camera="wrist", pixels=img(), provenance=Provenance.MISSING, step=0)
    with pytest.raises(ValidationError, match="'wrist'.*carries no pixels"):
        Frame(camera="wrist", pixels=None, provenance=Provenance.CAMERA, step=0)


def test_frame_pixels_validated_and_read_only():
    with pytest.raises(ValidationError, match="camera 'agentview'.*uint8 HxWx3.*float64"):
        Frame(camera="agentview", pixels=np.zeros((8, 8, 3)), provenance="camera", step=0)
    with pytest.raises(ValidationError, match="uint8 HxWx3"):
        Frame(camera="agentview", pixels=np.zeros((8, 8), np.uint8), provenance="camera", step=0)
    src = img()
    f = Frame(camera="a", pixels=src, provenance="camera", step=0)
    assert f.available
    with pytest.raises(ValueError):
        f.pixels[0, 0, 0] = 1  # a predictor cannot edit what the policy will see


def test_camera_spec_checks_declared_shape():
    spec = CameraSpec(name="wrist", role="wrist", height=8, width=8)
    spec.check_pixels(img())
    with pytest.raises(ValueError, match=r"camera 'wrist' \(query 3\).*\(8, 8, 3\).*\(8, 9, 3\)"):
        spec.check_pixels(img(8, 9), "query 3")


def test_observation_validation():
    frames = {"a": Frame(camera="a", pixels=img(), provenance="camera", step=0),
              "w": Frame.missing("w", 0)}
    obs = Observation(frames=frames, proprio=[0.0, 1.0], instruction="lift", step=0, query=0)
    assert obs.availability() == {"a": True, "w": False}
    with pytest.raises(ValidationError, match=r"non-finite at indices \[1\]"):
        Observation(frames=frames, proprio=[0.0, np.nan], instruction="", step=0, query=0)
    with pytest.raises(ValidationError, match="frames\\['b'\\] holds a frame of camera 'a'"):
        Observation(frames={"b": frames["a"]}, proprio=[0.0], instruction="", step=0, query=0)
    with pytest.raises(ValidationError, match="extra"):
        Observation(frames=frames, proprio=[0.0], instruction="", step=0, query=0, depth=1)
    cams = [CameraSpec(name="a", role="third_person", height=8, width=8),
            CameraSpec(name="w", role="wrist", height=8, width=8)]
    obs.check(cams)
    with pytest.raises(ValueError, match="differ from declared"):
        obs.check(cams[:1])


def test_proprio_at_picks_state_indices_in_order():
    obs = Observation(frames={}, proprio=[0.0, 1.0, 2.0], instruction="", step=0, query=0)
    assert obs.proprio_at([2, 0]).tolist() == [2.0, 0.0]
    assert obs.proprio_at(None) is obs.proprio
    with pytest.raises(ValueError, match="state_indices reach 3 but proprio has 3 entries"):
        obs.proprio_at((0, 3))


def test_action_chunk_rejects_nan_and_bad_shape():
    assert ActionChunk(actions=np.zeros((16, 7))).horizon == 16
    with pytest.raises(ValidationError, match=r"NaN/inf in rows \[2\]"):
        a = np.zeros((4, 7))
        a[2, 1] = np.inf
        ActionChunk(actions=a)
    with pytest.raises(ValidationError, match=r"shape \(h, action_dim\)"):
        ActionChunk(actions=np.zeros(7))
