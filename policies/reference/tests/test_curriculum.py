"""The availability curriculum C (paper eq. 4, Table 5, App. B) has the paper's statistics.

Statistical checks use fixed seeds and tolerances of ~4 standard errors, tight enough that a
sampler off by a few points (e.g. 0.20 instead of 0.17) fails.
"""

import numpy as np
import pytest
from pydantic import ValidationError

from mail_sdk.curriculum import HEALTHY_ONLY, AvailabilityCurriculum, CurriculumConfig
from mail_sdk.types import CameraSpec, Condition, Role

N = 20_000
LENGTH = 200


@pytest.fixture(scope="module")
def patterns():
    cur = AvailabilityCurriculum(seed=123)
    return [cur.episode(e, LENGTH) for e in range(N)]


def test_condition_probabilities_are_table5(patterns):
    # Table 5: healthy / wrist / third-person / all vision = 0.60 / 0.17 / 0.17 / 0.06.
    counts = {c: 0 for c in Condition}
    for p in patterns:
        counts[p.condition] += 1
    for cond, want in zip("HWTB", (0.60, 0.17, 0.17, 0.06)):
        got = counts[Condition(cond)] / N
        se = np.sqrt(want * (1 - want) / N)
        assert abs(got - want) < 4 * se, (cond, got, want)


def test_persistent_fraction_and_onset_range(patterns):
    # Table 5: persistent with p = 0.7, onset ~ U[0.3, 0.7] of the episode.
    faulted = [p for p in patterns if p.condition is not Condition.H]
    frac = np.mean([p.persistent for p in faulted])
    se = np.sqrt(0.7 * 0.3 / len(faulted))
    assert abs(frac - 0.7) < 4 * se, frac
    onsets = np.array([p.onset / LENGTH for p in faulted if p.persistent])
    assert onsets.min() >= 0.3 - 0.5 / LENGTH and onsets.max() <= 0.7 + 0.5 / LENGTH
    # Uniform on [0.3, 0.7]: mean 0.5, quartiles 0.4 / 0.6, both ends reached.
    assert abs(onsets.mean() - 0.5) < 0.005
    q1, q3 = np.quantile(onsets, [0.25, 0.75])
    assert abs(q1 - 0.4) < 0.01 and abs(q3 - 0.6) < 0.01
    assert onsets.min() < 0.305 and onsets.max() > 0.695


def test_persistent_is_hard_missing_from_onset(patterns):
    for p in patterns:
        if not p.persistent:
            continue
        for role in p.condition.lost_roles:
            m = p.role(role)
            assert m[: p.onset].all() and not m[p.onset:].any()
        for role in set(Role) - p.condition.lost_roles:
            assert p.role(role).all()


def test_intermittent_bursts_are_short_and_recover(patterns):
    inter = [p for p in patterns if p.condition is not Condition.H and not p.persistent]
    assert len(inter) > 1000
    for p in inter[:2000]:
        lost_role = next(iter(p.condition.lost_roles))
        missing = ~p.role(lost_role)
        assert missing.any()
        # 1–3 bursts of at most 16 frames each (overlapping bursts merge): ≤ 48 missing frames.
        assert missing.sum() <= 48
        edges = np.flatnonzero(np.diff(np.r_[0, missing.astype(int), 0]))
        runs = edges[1::2] - edges[::2]
        assert 1 <= len(runs) <= 3 and runs.max() <= 48


def test_healthy_episodes_have_everything(patterns):
    for p in patterns:
        if p.condition is Condition.H:
            assert p.wrist.all() and p.third_person.all() and p.onset is None


def test_all_vision_loses_both_roles_together(patterns):
    b = [p for p in patterns if p.condition is Condition.B]
    assert b
    for p in b:
        assert np.array_equal(p.wrist, p.third_person) and not p.wrist.all()


def test_third_person_cameras_share_one_state():
    # App. B: "the two third-person cameras always share one availability state".
    cams = [CameraSpec(name="wrist", role=Role.WRIST), CameraSpec(name="left", role=Role.THIRD_PERSON),
            CameraSpec(name="right", role=Role.THIRD_PERSON)]
    cur = AvailabilityCurriculum(seed=5)
    seen_t = 0
    for e in range(500):
        p = cur.episode(e, 120)
        m = p.camera_masks(cams)
        assert np.array_equal(m["left"], m["right"])
        seen_t += p.condition is Condition.T
        rm = cur.frame_masks(np.full(120, e), np.arange(120), np.full(120, 120))
        cm = cur.camera_masks(rm, cams)
        assert np.array_equal(cm[:, 1], cm[:, 2]) and np.array_equal(cm[:, 0], p.wrist)
    assert seen_t > 50


def test_pattern_is_a_function_of_seed_epoch_episode():
    a, b = AvailabilityCurriculum(seed=1), AvailabilityCurriculum(seed=1)
    pa = [a.episode(e, 100, epoch=2) for e in range(200)]
    pb = [b.episode(e, 100, epoch=2) for e in reversed(range(200))][::-1]
    assert all(np.array_equal(x.wrist, y.wrist) and np.array_equal(x.third_person, y.third_person)
               and x.condition == y.condition for x, y in zip(pa, pb))
    other = [a.episode(e, 100, epoch=3).condition for e in range(200)]
    assert other != [p.condition for p in pa]


def test_healthy_only_config_never_masks():
    cur = AvailabilityCurriculum(HEALTHY_ONLY, seed=0)
    rm = cur.frame_masks(np.arange(300) % 30, np.arange(300) % 50, np.full(300, 50))
    assert rm.all()


def test_bad_config_names_the_cause():
    with pytest.raises(ValidationError, match="sum to 1"):
        CurriculumConfig(p_healthy=0.5)
    with pytest.raises(ValidationError, match="onset_range"):
        CurriculumConfig(onset_range=(0.8, 0.2))
    with pytest.raises(ValueError, match="episode 3: length"):
        AvailabilityCurriculum().episode(3, 0)
