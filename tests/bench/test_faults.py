"""Fault schedules: eq. 1 onsets at their edges, the query plan (chunk discard at T_f), the
auxiliary operators and their composition."""

import math
from fractions import Fraction

import pytest

from mail_sdk import CELLS, ONSETS, Cell, Condition, Role, onset_step
from mail_sdk.bench.faults import Delivery, capture_steps, query_plan
from mail_sdk.schedules import FaultError, FaultOp, FaultSchedule


@pytest.mark.parametrize("f, t_healthy, t_max, expected", [
    (0.30, 5, 100, 2),     # 1.5 + 0.5 = 2.0: a .5 product rounds up
    (0.45, 10, 100, 5),    # 4.5 + 0.5 = 5.0
    (0.30, 15, 100, 5),    # 4.5 + 0.5 = 5.0
    (0.60, 5, 100, 3),     # 3.0 + 0.5 = 3.5 → 3
    (0.45, 1, 100, 0),     # 0.45 + 0.5 < 1 → 0: the very first query is faulted
    (0.60, 1, 100, 1),     # 1.1 → 1
    (0.60, 100, 50, 49),   # clamp: min(T_max − 1, 60) = 49
    (0.30, 200, 61, 60),   # clamp at T_max − 1 exactly
])
def test_onset_eq1_edges(f, t_healthy, t_max, expected):
    # eq. 1: T_f = min(T_max − 1, ⌊f · T_healthy + 0.5⌋)
    assert onset_step(f, t_healthy, t_max) == expected
    op = FaultOp(kind="missing", roles=(Role.WRIST,), onset=f)
    assert op.start_step(t_healthy, t_max) == expected


def test_onset_matches_exact_rational_arithmetic():
    # eq. 1 in exact arithmetic: float products must not round a .5 case the wrong way.
    for f in ONSETS:
        for th in range(1, 3001):
            assert onset_step(f, th, 10**6) == math.floor(Fraction(str(f)) * th + Fraction(1, 2))


def test_query_plan_discards_the_chunk_at_the_onset():
    assert query_plan(40, 8) == [0, 8, 16, 24, 32]
    # T_f = 13: queries at 0, 8, then immediately at 13 (q_f), cadence restarts from there.
    assert query_plan(40, 8, [13]) == [0, 8, 13, 21, 29, 37]
    assert query_plan(40, 8, [16]) == [0, 8, 16, 24, 32]  # coincides: one query, not two
    assert query_plan(40, 8, [0]) == [0, 8, 16, 24, 32]
    assert query_plan(20, 8, [5, 6]) == [0, 5, 6, 14]
    assert query_plan(10, 4) == [0, 4, 8]  # h < interval: the engine passes min(interval, h)
    with pytest.raises(ValueError, match="≥ 1"):
        query_plan(10, 0)


def test_cells_are_hard_missing_from_t_f_to_the_end():
    for cell in CELLS:
        s = FaultSchedule.of_cell(cell)
        assert s.condition is cell.condition and s.onset == cell.onset
        r = s.resolve(t_healthy=40, t_max=100, seed=0)
        t_f = onset_step(cell.onset, 40, 100)
        assert r.first_step == t_f and r.requery_steps == {t_f}
        for role in Role:
            lost = role in cell.condition.lost_roles
            assert r.delivery(role, t_f - 1)[0] is Delivery.FRESH
            for t in (t_f, t_f + 1, 99):
                assert r.delivery(role, t)[0] is (Delivery.MISSING if lost else Delivery.FRESH)


def test_parse_and_names_round_trip():
    text = "stale:third_person@0.45:delay=16+blackout:wrist@s100:duration=5"
    s = FaultSchedule.parse(text)
    assert s.name == "stale:third_person@0.45:delay=16+blackout:wrist@s100:duration=5"
    assert FaultSchedule.parse(s.name) == s
    assert s.condition is Condition.B and s.onset == 0.45
    assert FaultSchedule.parse("missing:wrist,third_person@0.3").ops[0].roles == \
        (Role.WRIST, Role.THIRD_PERSON)
    assert FaultSchedule.parse("loss:all@0.3:duration=10:requery=0").ops[0].requery is False
    # names are store keys: lossless for any onset, two decimals like the cells otherwise
    odd = FaultSchedule.parse("missing:wrist@0.333")
    assert odd.name == "missing:wrist@0.333" and FaultSchedule.parse(odd.name) == odd


@pytest.mark.parametrize("text, message", [
    ("smudge:wrist@0.3", "unknown operator 'smudge'"),
    ("missing:elbow@0.3", "unknown role 'elbow'"),
    ("missing:wrist", "expected KIND:ROLES@ONSET"),
    ("loss:wrist@0.3", "loss: needs duration="),
    ("stale:wrist@0.3", "stale: needs delay="),
    ("blackout:wrist@0.3:delay=3", "blackout: takes no delay"),
    ("burst:wrist@0.3:p=2", "p: Input should be less than or equal to 1"),
    ("missing:wrist@1.5", "onset: Input should be less than 1"),
    ("missing:wrist@0.3:colour=red", "bad parameter 'colour=red'"),
])
def test_parse_errors_name_the_operator(text, message):
    with pytest.raises(FaultError) as e:
        FaultSchedule.parse(text)
    assert f"fault operator {text!r}" in str(e.value) and message in str(e.value)


def test_fraction_onsets_need_t_healthy():
    with pytest.raises(FaultError, match="needs the healthy completion time"):
        FaultSchedule.parse("missing:wrist@0.3").resolve(None, 100, 0)
    assert FaultSchedule.parse("missing:wrist@s7").resolve(None, 100, 0).first_step == 7


def test_auxiliary_operators_and_their_precedence():
    s = FaultSchedule.parse("loss:wrist@s10:duration=5+blackout:wrist@s12:duration=10+"
                            "freeze:third_person@s20+stale:third_person@s5:delay=3")
    r = s.resolve(None, 100, 0)
    w = [r.delivery(Role.WRIST, t)[0] for t in range(8, 24)]
    # missing 10–14 beats the overlapping blackout 12–21; recovery from blackout at 22
    assert w == [Delivery.FRESH] * 2 + [Delivery.MISSING] * 5 + [Delivery.BLACK] * 7 + \
        [Delivery.FRESH] * 2
    assert r.delivery(Role.THIRD_PERSON, 19) == (Delivery.STALE, 3, "stale")
    assert r.delivery(Role.THIRD_PERSON, 20) == (Delivery.FROZEN, 0, "freeze")  # freeze > stale
    assert r.requery_steps == {10, 12, 20, 5} and r.first_step == 5


def test_burst_dropout_is_seeded_and_starts_at_the_onset():
    s = FaultSchedule.parse("burst:wrist@s20:p=0.2:length=4")
    a = [s.resolve(None, 400, 7).delivery(Role.WRIST, t)[0] for t in range(400)]
    b = [s.resolve(None, 400, 7).delivery(Role.WRIST, t)[0] for t in range(400)]
    c = [s.resolve(None, 400, 8).delivery(Role.WRIST, t)[0] for t in range(400)]
    assert a == b != c
    assert set(a[:20]) == {Delivery.FRESH}
    missing = [t for t, d in enumerate(a) if d is Delivery.MISSING]
    frac = len(missing) / 380
    assert 0.3 < frac < 0.8  # 1 − 0.8^4 ≈ 0.59 of the steps are inside a burst
    # bursts are runs: every missing step belongs to a run of ≥ 1 and at most a few gaps
    assert any(t + 1 not in missing for t in missing) and any(t + 1 in missing for t in missing)
    assert all(r.delivery(Role.THIRD_PERSON, t)[0] is Delivery.FRESH
               for r in [s.resolve(None, 400, 7)] for t in range(400))


def test_stale_capture_steps_deliver_frames_exactly_delay_old():
    r = FaultSchedule.parse("stale:wrist@s16:delay=5").resolve(None, 48, 0)
    plan = query_plan(48, 8, r.requery_steps)
    assert plan == [0, 8, 16, 24, 32, 40]
    assert capture_steps(plan, r, Role.WRIST) == {11, 19, 27, 35}
    assert capture_steps(plan, r, Role.THIRD_PERSON) == set()


def test_cell_parse_and_schedule_agree():
    s = FaultSchedule.of_cell(Cell.parse("B45"))
    assert s.name == "missing:all@0.45" and s.condition is Condition.B
