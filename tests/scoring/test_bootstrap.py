"""The paired bootstrap of Table 8: eq. 2 recomputed on resampled scenes, paired across arms."""

import numpy as np
import pytest

from mail_sdk.scoring import collect_outcomes, paired_bootstrap, score
from mail_sdk.scoring.bootstrap import resample_indices, resampled_scores
from mail_sdk.scoring.scores import CELL_NAMES, _task_score

INFO = {f"t{j}": {"n_scenes": 20, "category": "ab"[j % 2]} for j in range(4)}


def test_identity_resample_reproduces_the_point_estimate(random_records):
    recs = random_records(["a", "b"], INFO, p_err=0.1, p_missing=0.05, seed=3)
    o = collect_outcomes(recs, INFO)
    scores = score(o, warn=False)
    for t in INFO:
        H, M, S = resampled_scores(o.features(t), np.arange(20)[None])
        for i, arm in enumerate(o.arms):
            ts = scores[arm].tasks[t]
            assert H[i, 0] == pytest.approx(ts.H, abs=1e-12)
            assert S[i, 0] == pytest.approx(ts.S, abs=1e-12)
            assert M[i, 0] == pytest.approx([ts.M[c] or 0.0 for c in CELL_NAMES], abs=1e-12)
    boot = paired_bootstrap(o, n_resamples=50, seed=0)
    for arm in o.arms:
        assert boot.interval(arm).estimate == pytest.approx(scores[arm].s_mail, abs=1e-12)
        assert boot.condition_interval(arm)["T45"].estimate == pytest.approx(
            scores[arm].M["T45"], abs=1e-12)


def test_each_resample_is_eq2_on_the_resampled_scenes(random_records):
    # Independent check of the vectorised kernel: rescore every resample literally.
    recs = random_records(["a"], INFO, p_err=0.1, seed=5)
    o = collect_outcomes(recs, INFO)
    boot = paired_bootstrap(o, n_resamples=40, seed=11)
    rng = np.random.default_rng(11)
    idx = {t: resample_indices(rng, 40, 20) for t in INFO}  # same draw order: suite order
    for b in range(40):
        s_j = [_task_score(t, o.info[t], o.codes[t][0][idx[t][b]]).S for t in INFO]
        assert boot.s_task[0, b] == pytest.approx(s_j, abs=1e-12)
        assert boot.s_mail[0, b] == pytest.approx(np.mean(s_j), abs=1e-12)


def test_resample_without_healthy_success_scores_zero(rollouts):
    # One healthy success among 5 scenes; resamples that miss scene 0 have N^H = 0 → S_j = 0.
    recs = rollouts("a", "t", [True, False, False, False, False],
                    {c: [True, None, None, None, None] for c in CELL_NAMES})
    o = collect_outcomes(recs, {"t": {"n_scenes": 5}})
    idx = np.array([[0, 1, 2, 3, 4], [1, 1, 2, 3, 4], [0, 0, 1, 1, 1]])
    H, M, S = resampled_scores(o.features("t"), idx)
    assert S[0, 1] == 0.0 and np.all(M[0, 1] == 0.0)
    assert S[0, 0] == pytest.approx((0.2 + 9) / 10)   # eq. 2: H = 1/5, every M = 1
    assert S[0, 2] == pytest.approx((0.4 + 9) / 10)   # scene 0 drawn twice: H = 2/5


def test_identical_arms_give_exactly_zero_difference(random_records):
    recs = random_records(["a"], INFO, seed=1)
    twin = [r.model_copy(update={"arm": "b"}) for r in recs]
    o = collect_outcomes(recs + twin, INFO)
    boot = paired_bootstrap(o, n_resamples=2000, seed=4)
    d = boot.difference("b", "a")
    assert (d.estimate, d.low, d.high) == (0.0, 0.0, 0.0)
    assert all((i.low, i.high) == (0.0, 0.0) for i in boot.condition_differences("b", "a").values())
    assert boot.category_interval("b", "a", base="a").high == 0.0
    assert boot.interval("a").low < boot.interval("a").high  # the scores themselves vary


def test_pairing_narrows_the_interval_under_shared_scene_noise(random_records):
    # Scene difficulty is shared by both arms (as real scenes are); "b" is "a" plus a small
    # gain. The paired interval of b − a must be much narrower than the unpaired one.
    rng = np.random.default_rng(0)
    info = {f"t{j}": {"n_scenes": 50, "category": "x"} for j in range(6)}
    shared = {t: rng.choice([-0.45, 0.45], size=50) for t in info}
    recs = random_records(["a"], info, p_h=0.5, p_c=0.5, shared=shared, seed=2)
    better = []
    for r in recs:  # b keeps a's outcomes and also solves some of a's cell failures
        r2 = r.model_copy(update={"arm": "b"})
        if r.condition.value != "H" and not r.success and (r.scene % 5 == 0):
            r2 = r2.model_copy(update={"success": True})
        better.append(r2)
    o = collect_outcomes(recs + better, info)
    paired = paired_bootstrap(o, n_resamples=4000, seed=0).difference("b", "a")
    unpaired = paired_bootstrap(o, n_resamples=4000, seed=0, paired=False).difference("b", "a")
    assert paired.estimate == pytest.approx(unpaired.estimate)
    assert paired.low > 0  # the gain is resolved when paired ...
    assert unpaired.low < 0  # ... and lost in the scene noise when not
    assert (paired.high - paired.low) < 0.5 * (unpaired.high - unpaired.low)  # 0.027 vs 0.085


def test_seeded_and_independent_of_the_other_arms(random_records):
    recs = random_records(["a", "b", "c"], INFO, seed=9)
    o = collect_outcomes(recs, INFO)
    b1 = paired_bootstrap(o, n_resamples=500, seed=1)
    b2 = paired_bootstrap(o, n_resamples=500, seed=1)
    b3 = paired_bootstrap(o, n_resamples=500, seed=2)
    assert np.array_equal(b1.s_mail, b2.s_mail)
    assert not np.array_equal(b1.s_mail, b3.s_mail)
    only_a = paired_bootstrap(o, arms=["a"], n_resamples=500, seed=1)
    assert only_a.interval("a") == b1.interval("a")
    ca = paired_bootstrap(o, arms=["c", "a"], n_resamples=500, seed=1)
    assert ca.difference("c", "a") == b1.difference("c", "a")


def test_percentile_interval_brackets_the_replicates(random_records):
    o = collect_outcomes(random_records(["a"], INFO, seed=2), INFO)
    boot = paired_bootstrap(o, n_resamples=1000, seed=0, level=0.9)
    iv = boot.interval("a")
    inside = np.mean((boot.s_mail[0] >= iv.low) & (boot.s_mail[0] <= iv.high))
    assert 0.89 <= inside <= 0.91 and iv.level == 0.9


def test_category_interval_and_errors(random_records):
    o = collect_outcomes(random_records(["a", "b"], INFO, seed=2), INFO)
    boot = paired_bootstrap(o, n_resamples=200, seed=0)
    s = score(o, warn=False)
    assert boot.category_interval("a", "b").estimate == pytest.approx(
        s["a"].categories["b"].S)
    with pytest.raises(ValueError, match="unknown category 'zz'; categories: a, b"):
        boot.category_interval("a", "zz")
    with pytest.raises(ValueError, match="arm 'q' was not bootstrapped; arms: a, b"):
        boot.interval("q")
    with pytest.raises(ValueError, match="n_resamples must be ≥ 1"):
        paired_bootstrap(o, n_resamples=0)
    with pytest.raises(ValueError, match=r"level must lie in \(0, 1\)"):
        paired_bootstrap(o, level=95)


def test_an_unmeasured_task_is_left_out_of_the_resampled_means_not_scored_zero(random_records):
    # Every healthy rollout of t0 errored: its S_j has no value on any resample, so S_MAIL's
    # point estimate and every replicate average the other three tasks (as `score` does).
    recs = random_records(["a"], INFO, seed=5)
    recs = [r.model_copy(update={"status": "errored", "success": False})
            if r.task == "t0" else r for r in recs if r.task != "t0" or r.cell is None]
    o = collect_outcomes(recs, INFO)
    s = score(o, warn=False)["a"]
    assert s.tasks["t0"].S is None and s.s_mail is not None
    boot = paired_bootstrap(o, n_resamples=200, seed=0)
    assert boot.interval("a").estimate == pytest.approx(s.s_mail, abs=1e-12)
    assert np.isnan(boot.s_task[0, :, 0]).all()
    assert np.allclose(boot.s_mail[0], boot.s_task[0, :, 1:].mean(axis=1))
