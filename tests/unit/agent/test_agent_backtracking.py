"""The backtracking rule on hand-made S/R traces, W from D_avg, and the paper's R labels."""

from __future__ import annotations

import pytest

from kg_schema.graph import Dataset
from services.agent.backtracking import BacktrackingController, Reason, Verdict, r_labels
from services.agent.settings import AgentSettings, window_size


def trace(controller: BacktrackingController, readings: list[tuple[int, float]]) -> list[Verdict]:
    return [controller.observe(s, r).verdict for s, r in readings]


C, D, B = Verdict.CONTINUE, Verdict.DONE, Verdict.BACKTRACK


def test_steady_or_rising_r_continues() -> None:
    ctl = BacktrackingController(window=2)
    assert trace(ctl, [(0, 0.5), (0, 0.6), (0, 0.6), (0, 0.9)]) == [C, C, C, C]


def test_s_done_wins_over_low_r_and_over_a_falling_streak() -> None:
    ctl = BacktrackingController(window=1)
    d = ctl.observe(1, 0.1)
    assert (d.verdict, d.reason) == (D, Reason.SUBTASK_DONE)
    ctl.reset()
    ctl.observe(0, 0.9)
    d = ctl.observe(1, 0.3)  # a fall that meets W = 1, but S = 1
    assert (d.verdict, d.reason) == (D, Reason.SUBTASK_DONE)


def test_r_exactly_at_threshold_is_not_failing() -> None:
    ctl = BacktrackingController(window=10, threshold=0.25)
    assert ctl.observe(0, 0.25).verdict is C
    d = ctl.observe(0, 0.2499)
    assert (d.verdict, d.reason) == (B, Reason.R_BELOW_THRESHOLD)


def test_window_one_backtracks_on_the_first_decrease_but_not_the_first_reading() -> None:
    ctl = BacktrackingController(window=1)
    assert ctl.observe(0, 0.3).verdict is C  # no reading before it: not a decrease
    d = ctl.observe(0, 0.29)
    assert (d.verdict, d.reason, d.falls, d.step) == (B, Reason.R_FALLING, 1, 2)


def test_w_consecutive_decreases_need_w_plus_one_readings() -> None:
    ctl = BacktrackingController(window=3)
    assert trace(ctl, [(0, 0.9), (0, 0.8), (0, 0.7)]) == [C, C, C]
    d = ctl.observe(0, 0.6)
    assert (d.verdict, d.reason, d.falls, d.step) == (B, Reason.R_FALLING, 3, 4)


def test_equal_reading_breaks_the_falling_streak() -> None:
    ctl = BacktrackingController(window=3)
    readings = [0.9, 0.8, 0.7, 0.7, 0.6, 0.5]
    falls = [ctl.observe(0, r).falls for r in readings]
    assert falls == [0, 1, 2, 0, 1, 2]
    assert ctl.observe(0, 0.4).verdict is B


def test_rise_breaks_the_falling_streak() -> None:
    ctl = BacktrackingController(window=2)
    assert trace(ctl, [(0, 0.9), (0, 0.8), (0, 0.85), (0, 0.8)]) == [C, C, C, C]
    assert ctl.observe(0, 0.7).verdict is B


def test_reset_after_backtrack_clears_the_streak_and_the_previous_reading() -> None:
    ctl = BacktrackingController(window=2)
    assert trace(ctl, [(0, 0.9), (0, 0.8), (0, 0.7)]) == [C, C, B]
    ctl.reset()
    # 0.6 < 0.7 would be a third fall if the streak survived; after reset it is a first reading.
    d = ctl.observe(0, 0.6)
    assert (d.verdict, d.falls, d.step) == (C, 0, 1)
    assert ctl.observe(0, 0.5).verdict is C
    assert ctl.observe(0, 0.4).verdict is B


def test_both_conditions_report_the_threshold() -> None:
    ctl = BacktrackingController(window=1)
    ctl.observe(0, 0.5)
    assert ctl.observe(0, 0.1).reason is Reason.R_BELOW_THRESHOLD


def test_disabled_backtracking_only_continues_or_finishes() -> None:
    ctl = BacktrackingController(window=1, backtracking=False)
    assert trace(ctl, [(0, 0.9), (0, 0.1), (0, 0.0)]) == [C, C, C]
    assert ctl.observe(1, 0.0).verdict is D


def test_observe_after_a_decision_needs_reset() -> None:
    ctl = BacktrackingController(window=1)
    ctl.observe(1, 0.9)
    with pytest.raises(RuntimeError):
        ctl.observe(0, 0.9)


@pytest.mark.parametrize(("s", "r"), [(2, 0.5), (0, 1.5), (0, -0.1), (0, float("nan")), (0, "0.5")])
def test_invalid_signals_are_rejected(s: int, r: float) -> None:
    with pytest.raises(ValueError):
        BacktrackingController(window=2).observe(s, r)


def test_invalid_parameters_are_rejected() -> None:
    with pytest.raises(ValueError):
        BacktrackingController(window=0)
    with pytest.raises(ValueError):
        BacktrackingController(window=2, threshold=1.5)


@pytest.mark.parametrize(("d_avg", "multiplier", "expected"), [
    (2.35, 2.0, 5),   # R2R: ceil(4.7)
    (3.57, 1.0, 4),   # REVERIE
    (8.26, 1.0, 9),   # ALFRED
    (1.5, 2.0, 3),    # exact products do not round up
    (1.1, 3.0, 4),    # 3.3000000000000003 -> 4, not 5
    (0.2, 1.0, 1),    # at least 1
])
def test_window_size(d_avg: float, multiplier: float, expected: int) -> None:
    assert window_size(d_avg, multiplier) == expected


def test_window_size_rejects_non_positive() -> None:
    with pytest.raises(ValueError):
        window_size(0.0, 1.0)


def test_settings_defaults_are_the_papers() -> None:
    s = AgentSettings(_env_file=None)
    assert s.backtrack_threshold == 0.25
    assert [s.window(d) for d in (Dataset.R2R, Dataset.REVERIE, Dataset.ALFRED)] == [5, 4, 9]


def test_settings_from_environment_and_caller_d_avg(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EVENTKG_BACKTRACK_THRESHOLD", "0.3")
    monkeypatch.setenv("EVENTKG_ALFRED_D_AVG", "7.46")
    s = AgentSettings(_env_file=None)
    ctl = BacktrackingController.from_settings(s, Dataset.ALFRED)
    assert (ctl.window, ctl.threshold, ctl.backtracking) == (8, 0.3, True)
    assert BacktrackingController.from_settings(s, "r2r", d_avg=3.0).window == 6  # 2 x 3.0
    monkeypatch.setenv("EVENTKG_BACKTRACK_WINDOW", "2")
    monkeypatch.setenv("EVENTKG_BACKTRACKING", "false")
    s = AgentSettings(_env_file=None)
    ctl = BacktrackingController.from_settings(s, Dataset.ALFRED, d_avg=20.0)
    assert (ctl.window, ctl.backtracking) == (2, False)


def test_r_labels_follow_the_paper() -> None:
    assert r_labels(4, positive=True) == [0.625, 0.75, 0.875, 1.0]
    assert r_labels(4, positive=False) == [0.375, 0.25, 0.125, 0.0]
    assert r_labels(1, positive=True) == [1.0]
    assert r_labels(1, positive=False) == [0.0]
    w = 9
    pos, neg = r_labels(w, True), r_labels(w, False)
    assert len(pos) == len(neg) == w
    assert all(p == pytest.approx(0.5 + i / (2 * w)) for i, p in enumerate(pos, start=1))
    assert all(n == pytest.approx(0.5 - i / (2 * w)) for i, n in enumerate(neg, start=1))


def test_r_labels_reject_empty_window() -> None:
    with pytest.raises(ValueError):
        r_labels(0, True)


def test_negative_labels_trigger_the_rule_and_positive_ones_do_not() -> None:
    # W = 4: R = 0.375, 0.25 (not < x), 0.125 -> backtrack at the third action.
    ctl = BacktrackingController(window=4)
    verdicts = [ctl.observe(0, r).verdict for r in r_labels(4, False)[:3]]
    assert verdicts == [C, C, B]
    ctl.reset()
    labels = r_labels(4, True)
    assert [ctl.observe(int(i == len(labels)), r).verdict for i, r in enumerate(labels, 1)] == [C, C, C, D]


def test_max_step_judges_r_only_on_the_first_n_readings() -> None:
    ctl = BacktrackingController(window=1, threshold=0.25, max_step=2)
    assert trace(ctl, [(0, 0.5), (0, 0.6), (0, 0.1), (0, 0.05)]) == [C, C, C, C]   # readings 3, 4: not judged
    ctl.reset()
    d = ctl.observe(0, 0.5)
    d = ctl.observe(0, 0.1)                                                          # reading 2: judged
    assert (d.verdict, d.reason) == (B, Reason.R_BELOW_THRESHOLD)
    ctl.reset()
    assert trace(ctl, [(0, 0.5), (0, 0.6), (1, 0.1)]) == [C, C, D]                   # S still ends it
    with pytest.raises(ValueError):
        BacktrackingController(window=1, max_step=0)


def test_thresholds_by_move_judge_each_reading_by_its_own_x() -> None:
    ctl = BacktrackingController(window=5, threshold=0.25, by_move=(0.1, 0.25, 0.6))
    assert [ctl.threshold_at(n) for n in (1, 2, 3, 4, 9)] == [0.1, 0.25, 0.6, 0.6, 0.6]
    assert trace(ctl, [(0, 0.2), (0, 0.3), (0, 0.7), (0, 0.65)]) == [C, C, C, C]   # 0.2 >= 0.1 on move 1
    ctl.reset()
    assert trace(ctl, [(0, 0.2), (0, 0.3), (0, 0.55)]) == [C, C, B]               # 0.55 < 0.6 on move 3
    ctl.reset()
    d = ctl.observe(0, 0.05)
    assert (d.verdict, d.reason) == (B, Reason.R_BELOW_THRESHOLD)
    assert BacktrackingController(window=1, threshold=0.3).threshold_at(7) == 0.3   # one x: the paper's
    for bad in ((), (0.2, 1.2)):
        with pytest.raises(ValueError, match="per-move"):
            BacktrackingController(window=1, by_move=bad)
