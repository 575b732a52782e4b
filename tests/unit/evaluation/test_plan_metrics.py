"""The plan metrics: exact match with and without navigation, NoOp excluded upstream."""

from __future__ import annotations

from evaluation.plan import hlp_scores, interactions

GOLD = [("GotoLocation", ("countertop",)), ("PickupObject", ("apple",)), ("GotoLocation", ("fridge",)),
        ("PutObject", ("apple", "fridge"))]


def test_exact_plan_scores_one_on_both() -> None:
    assert hlp_scores([(GOLD, GOLD)]) == {"hlp_accuracy": 1.0, "interaction_accuracy": 1.0}


def test_a_wrong_navigation_target_fails_hlp_but_not_interaction() -> None:
    wrong_nav = [("GotoLocation", ("diningtable",)), *GOLD[1:]]
    assert hlp_scores([(wrong_nav, GOLD)]) == {"hlp_accuracy": 0.0, "interaction_accuracy": 1.0}


def test_extra_or_missing_steps_fail_both() -> None:
    longer = [*GOLD, ("PickupObject", ("apple",))]
    shorter = GOLD[:2]
    assert hlp_scores([(longer, GOLD), (shorter, GOLD)]) == {"hlp_accuracy": 0.0, "interaction_accuracy": 0.0}


def test_accuracy_is_the_share_of_plans() -> None:
    wrong = [("GotoLocation", ("countertop",)), ("PickupObject", ("tomato",))]
    scores = hlp_scores([(GOLD, GOLD), (wrong, GOLD), (GOLD, GOLD), (GOLD[1:], GOLD)])
    assert scores == {"hlp_accuracy": 0.5, "interaction_accuracy": 0.75}


def test_interactions_drop_navigation_only() -> None:
    assert interactions(GOLD) == [GOLD[1], GOLD[3]]
    assert hlp_scores([]) == {"hlp_accuracy": 0.0, "interaction_accuracy": 0.0}
