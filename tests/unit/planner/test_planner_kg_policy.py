"""The kg policy: task-conditioned choice among the graph's candidates, re-planning, planD, R2R."""

from __future__ import annotations

import asyncio

import pytest

from kg_schema.errors import BadInput
from kg_schema.graph import Dataset
from kg_schema.records import Subtask
from services.kg_api.schemas import RetrieveResponse, StartResponse
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.roles import Roles
from services.planner.knowledge import start_candidates, successor_candidates
from services.planner.policies.base import PlanContext, SimilarPlan
from services.planner.policies.kg import KgPolicy, chain_votes
from services.planner.policies.nav_route import route_steps
from services.planner.schemas import Candidate, PlanMode


def _ctx(task: str, history: list[Subtask] | None = None, mode: PlanMode = PlanMode.PLAN_S,
         dataset: Dataset = Dataset.ALFRED, failed: Subtask | None = None) -> PlanContext:
    return PlanContext(task=task, caption=None, history=tuple(history or ()), dataset=dataset, mode=mode,
                       failed=failed, reason="r_below_threshold" if failed else None)


def _candidate(text: str, action: str | None, args: list[str] | None, score: float,
               dataset: Dataset = Dataset.ALFRED) -> Candidate:
    return Candidate(text=text, action=action, args=args, score=score, count=1, via="x", similarity=0.9,
                     dataset=dataset)


def _event(uid: str, text: str, action: str | None = None, args: list[str] | None = None) -> dict:
    return {"uid": uid, "text": text, "dataset": "alfred", "action": action, "args": args}


def test_candidates_are_similarity_weighted_counts_aggregated_per_subgoal() -> None:
    pick = _event("e1", "pick up the apple", "PickupObject", ["apple"])
    pick2 = _event("e2", "grab the apple", "PickupObject", ["apple"])
    heat = _event("e3", "heat the apple", "HeatObject", ["apple"])
    response = RetrieveResponse.model_validate({"hits": [
        {"event": _event("q1", "walk to the counter"), "score": 0.9,
         "successors": [{"event": pick, "count": 3, "probability": 0.75},
                        {"event": heat, "count": 1, "probability": 0.25}]},
        {"event": _event("q2", "go to the counter"), "score": 0.5,
         "successors": [{"event": pick2, "count": 2, "probability": 1.0}]},
    ]})
    ranked = successor_candidates(response)
    assert [(c.action, c.count) for c in ranked] == [("PickupObject", 5), ("HeatObject", 1)]
    weights = [0.9 * 3 + 0.5 * 2, 0.9 * 1]
    assert abs(ranked[0].score - weights[0] / sum(weights)) < 1e-9
    assert ranked[0].via == "walk to the counter" and ranked[0].similarity == 0.9


def test_start_candidates_are_the_first_subtasks_of_similar_tasks() -> None:
    task = {"uid": "t", "dataset": "alfred", "split": "train", "source_id": "s", "text": "heat an apple", "n_steps": 6}
    first = {"i": 0, "text": "go to the counter", "event": _event("e", "go to the counter", "GotoLocation",
                                                                     ["countertop"])}
    ranked = start_candidates(StartResponse.model_validate({"hits": [{"task": task, "score": 0.8, "first": first}]}))
    assert ranked[0].args == ["countertop"] and ranked[0].via == "heat an apple"


def test_kg_policy_follows_the_plan_model_and_uses_the_graph_text(plan_model: AlfredPlanModel) -> None:
    policy = KgPolicy(plan_model)
    graph = [_candidate("Walk over to the counter.", "GotoLocation", ["countertop"], 0.6),
             _candidate("Pick up the knife.", "PickupObject", ["knife"], 0.4)]
    decision = policy.choose(_ctx("Put a heated apple in the fridge."), graph)
    assert decision.step == Subtask("Walk over to the counter.", "GotoLocation", ("countertop",))
    assert decision.grounding is not None and decision.grounding["obj"] == "apple"


def test_the_policy_reads_the_named_source_for_every_fetch_only_when_set() -> None:
    from services.planner.alfred import grounding as g
    from services.planner.alfred.plan_model import PlanExample
    from services.planner.policies.kg_config import KgPolicyConfig

    def two_books(first: str, second: str) -> tuple:
        return (("GotoLocation", (first,)), ("PickupObject", ("book",)), ("GotoLocation", ("sofa",)),
                ("PutObject", ("book", "sofa")), ("GotoLocation", (second,)), ("PickupObject", ("book",)),
                ("GotoLocation", ("sofa",)), ("PutObject", ("book", "sofa")))

    model = AlfredPlanModel.build(
        [PlanExample("Put two books on the sofa.", g.PICK_TWO, two_books("dresser", "dresser"))] * 3
        + [PlanExample("Move two books from the coffee table to the sofa.", g.PICK_TWO,
                       two_books("coffeetable", "coffeetable"))])
    model.source_hits.update({True: 7, False: 3})
    goal = "Retrieve two books from the coffee table, put the books on the sofa."
    done = [Subtask("x", a, args) for a, args in two_books("coffeetable", "coffeetable")[:4]]
    assert KgPolicy(model).choose(_ctx(goal), []).step.args == ("coffeetable",)  # type: ignore[union-attr]
    assert KgPolicy(model).choose(_ctx(goal, done), []).step.args == ("dresser",)  # type: ignore[union-attr]
    every = KgPolicy(model, source_every_fetch=True)
    assert every.choose(_ctx(goal, done), []).step.args == ("coffeetable",)  # type: ignore[union-attr]
    assert KgPolicyConfig().source_every_fetch is False  # measured, not made the default (docs/evaluation.md)


def test_kg_policy_says_done_when_the_plan_is_complete(plan_model: AlfredPlanModel) -> None:
    from tests.unit.planner.conftest import HEAT_APPLE

    history = [Subtask("x", a, args) for a, args in HEAT_APPLE]
    assert KgPolicy(plan_model).choose(_ctx("Put a heated apple in the fridge.", history), []).done


def test_replan_never_returns_the_failed_subtask(plan_model: AlfredPlanModel) -> None:
    policy = KgPolicy(plan_model)
    first = policy.choose(_ctx("Put a heated apple in the fridge."), [])
    assert first.step is not None
    again = policy.choose(_ctx("Put a heated apple in the fridge.", failed=first.step),
                          [_candidate("go to the fridge", "GotoLocation", ["fridge"], 1.0)])
    assert again.step is not None and not again.step.same_as(first.step)


def test_plan_d_is_the_fixed_recipe_without_the_graph(plan_model: AlfredPlanModel) -> None:
    policy = KgPolicy(plan_model)
    history: list[Subtask] = []
    while (d := policy.choose(_ctx("Put a heated apple in the fridge.", history, mode=PlanMode.PLAN_D), [])).step:
        history.append(d.step)
    assert [s.subgoal for s in history] == [
        ("GotoLocation", ("countertop",)), ("PickupObject", ("apple",)), ("GotoLocation", ("microwave",)),
        ("HeatObject", ("apple",)), ("GotoLocation", ("fridge",)), ("PutObject", ("apple", "fridge"))]


def test_without_structure_the_best_counted_successor_that_is_not_a_repeat_wins() -> None:
    policy = KgPolicy(None)  # no ALFRED plan model: the graph's successors decide
    last = Subtask("walk to the counter")
    cands = [_candidate("walk to the counter", None, None, 0.5),
             _candidate("pick up the apple", None, None, 0.3)]
    ctx = _ctx("put an apple in the fridge", [last], dataset=Dataset.ALFRED, mode=PlanMode.PLAN_F)
    assert policy.choose(ctx, cands).step == Subtask("pick up the apple")
    assert policy.choose(ctx, []).done


ROUTE = "Walk out of the bedroom. Walk down the hall past the kitchen and stop at the bathroom door."


def test_r2r_plans_are_the_instruction_decomposed_in_order() -> None:
    policy = KgPolicy(None)
    cands = [_candidate("turn right into the garage", None, None, 0.9, Dataset.R2R)]
    history: list[Subtask] = []
    while (d := policy.choose(_ctx(ROUTE, history, dataset=Dataset.R2R, mode=PlanMode.PLAN_S), cands)).step:
        history.append(d.step)
    assert [s.text for s in history] == ["Walk out of the bedroom", "Walk down the hall past the kitchen",
                                         "and stop at the bathroom door"]
    # The graph adds nothing to a plan the instruction spells out: planD plans the same.
    assert policy.choose(_ctx(ROUTE, history[:1], dataset=Dataset.REVERIE, mode=PlanMode.PLAN_D), []).step \
        == history[1]


def test_r2r_replan_takes_the_successor_sharing_words_with_the_failed_piece_else_merges() -> None:
    policy = KgPolicy(None)
    failed = Subtask("Walk down the hall past the kitchen")
    done = [Subtask("Walk out of the bedroom")]
    cands = [_candidate("turn right into the garage", None, None, 0.9, Dataset.R2R),
             _candidate("walk past the kitchen island", None, None, 0.2, Dataset.R2R),
             _candidate("Walk down the hall past the kitchen", None, None, 0.8, Dataset.R2R)]
    ctx = _ctx(ROUTE, done, dataset=Dataset.R2R, mode=PlanMode.PLAN_S, failed=failed)
    assert policy.choose(ctx, cands).step == Subtask("walk past the kitchen island")
    merged = policy.choose(_ctx(ROUTE, done, dataset=Dataset.R2R, mode=PlanMode.PLAN_D, failed=failed), [])
    assert merged.step == Subtask("Walk down the hall past the kitchen, and stop at the bathroom door")
    # A merged step covers both pieces: the plan is then complete.
    assert policy.choose(_ctx(ROUTE, [*done, merged.step], dataset=Dataset.R2R), []).done
    last = _ctx(ROUTE, [*done, failed], dataset=Dataset.R2R, mode=PlanMode.PLAN_D,
                failed=Subtask("and stop at the bathroom door"))
    assert policy.choose(last, []).done  # nothing left to merge with, no graph: no other idea


GOAL = "Walk down the stairs and stop on the landing."
STAIRS = SimilarPlan("go to the stairs", 0.9, None, (), steps=("Exit the bedroom", "Go down the stairs",
                                                                 "Wait on the landing"), dataset="r2r")
HALL = SimilarPlan("go to the landing", 0.8, None, (), steps=("Walk down the hall", "and stop on the landing"),
                   dataset="r2r")


def test_route_steps_are_the_similar_tasks_steps_that_share_a_word_with_the_goal() -> None:
    pieces = ("Walk down the stairs", "and stop on the landing")
    # "Exit the bedroom" names nothing of the goal; the chains' last steps are their own goals.
    assert route_steps(GOAL, pieces, [STAIRS, HALL], k=5, n_steps=2) == ["Go down the stairs"]
    hall = SimilarPlan("x", 0.5, None, (), steps=("Go to the landing of the stairs", "Walk down the stairs", "Stop"))
    # The instruction's own pieces are not route steps; the most voted are kept, in the chains' order.
    assert route_steps(GOAL, pieces, [hall, STAIRS], k=5, n_steps=1) == ["Go down the stairs"]
    assert route_steps(GOAL, pieces, [hall, STAIRS], k=5, n_steps=2) == ["Go to the landing of the stairs",
                                                                         "Go down the stairs"]
    assert route_steps(GOAL, pieces, [hall, STAIRS], k=1, n_steps=2) == ["Go down the stairs"]  # the top task only
    assert route_steps("Go to the kitchen", ("Go to the kitchen",), [STAIRS, HALL], k=5, n_steps=2) == []


def test_a_coarse_goal_is_walked_after_the_similar_tasks_route_and_counts_as_its_first_piece() -> None:
    policy = KgPolicy(None, route_k=5, route_steps=1)
    ctx = PlanContext(task="Stop at the bottom of the stairs.", caption=None, history=(), dataset=Dataset.R2R,
                      mode=PlanMode.PLAN_F, similar=(STAIRS,))
    first = policy.choose(ctx, []).step
    assert first == Subtask("Go down the stairs, Stop at the bottom of the stairs")
    done = PlanContext(task=ctx.task, caption=None, history=(first,), dataset=Dataset.R2R, mode=PlanMode.PLAN_F)
    assert policy.choose(done, []).done
    # Failing expanded, the piece is retried as the instruction says it.
    retry = PlanContext(task=ctx.task, caption=None, history=(), dataset=Dataset.R2R, mode=PlanMode.PLAN_F,
                        failed=first, reason="r_below_threshold")
    assert policy.choose(retry, []).step == Subtask("Stop at the bottom of the stairs")
    # A full route (more pieces than route_max_pieces), or route_k 0, is not expanded.
    full = PlanContext(task=ROUTE + " Then turn left.", caption=None, history=(), dataset=Dataset.R2R,
                       mode=PlanMode.PLAN_F, similar=(STAIRS,))
    assert policy.choose(full, []).step == Subtask("Walk out of the bedroom")
    assert KgPolicy(None).choose(ctx, []).step == Subtask("Stop at the bottom of the stairs")


def test_max_steps_ends_any_plan() -> None:
    ctx = _ctx("go", [Subtask("a"), Subtask("b")], dataset=Dataset.R2R)
    assert asyncio.run(KgPolicy(None, max_steps=2).decide(ctx, [_candidate("c", None, None, 1.0)])).done


def test_a_subgoal_done_three_times_is_never_proposed_again(plan_model: AlfredPlanModel) -> None:
    loop = [Subtask("go", "GotoLocation", ("microwave",)), Subtask("take", "PickupObject", ("apple",))] * 3
    graph = [_candidate("go to the microwave", "GotoLocation", ["microwave"], 1.0)]
    decision = KgPolicy(plan_model).choose(_ctx("Put a heated apple in the fridge.", loop), graph)
    assert decision.step is None or decision.step.subgoal not in {("GotoLocation", ("microwave",)),
                                                                  ("PickupObject", ("apple",))}


def test_replan_skips_every_earlier_failure_at_the_step(plan_model: AlfredPlanModel) -> None:
    policy = KgPolicy(plan_model)
    task = "Put a heated apple in the fridge."
    tried: list[Subtask] = []
    for _ in range(3):
        ctx = _ctx(task, failed=tried[-1] if tried else None)
        ctx = PlanContext(**{**ctx.__dict__, "earlier_failures": tuple(tried[:-1])})
        decision = policy.choose(ctx, [])
        if decision.step is None:
            break
        assert all(not decision.step.same_as(t) for t in tried)
        tried.append(decision.step)
    assert len({s.subgoal for s in tried}) == len(tried)


# --- the similar tasks' chains (kNN plan transfer) ---

HEAT_EGG = (("GotoLocation", ("diningtable",)), ("PickupObject", ("egg",)), ("GotoLocation", ("microwave",)),
            ("HeatObject", ("egg",)), ("GotoLocation", ("fridge",)), ("PutObject", ("egg", "fridge")))


def test_chains_are_re_instantiated_with_this_goals_roles() -> None:
    similar = [SimilarPlan("heat an egg, put it in the fridge", 0.9, "pick_heat_then_place_in_recep", HEAT_EGG),
               SimilarPlan("warm an egg", 0.6, "pick_heat_then_place_in_recep", HEAT_EGG[:2] + HEAT_EGG[3:])]
    roles = Roles(obj="apple", recep="fridge")
    # At the start both vote for where they went first: a place that plays no role stays literal.
    assert chain_votes(similar, roles, []) == {("GotoLocation", ("diningtable",)): 1.0}
    # After go-to + pick-up, the chains part: the first heads to the microwave, the second heats at once
    # (the object role is re-instantiated: the egg's chain heats our apple).
    votes = chain_votes(similar, roles, [("GotoLocation", ("countertop",)), ("PickupObject", ("apple",))])
    assert votes == pytest.approx({("GotoLocation", ("microwave",)): 0.9 / 1.5, ("HeatObject", ("apple",)): 0.6 / 1.5})
    # A target that is the chain's receptacle (R) goes to this goal's receptacle.
    done = [("GotoLocation", ("x",)), ("PickupObject", ("apple",)), ("GotoLocation", ("microwave",)),
            ("HeatObject", ("apple",))]
    assert chain_votes(similar[:1], Roles(obj="apple", recep="sinkbasin"), done) == {
        ("GotoLocation", ("sinkbasin",)): 1.0}
    # A chain whose prefix is not this history does not vote; a finished chain votes for the end.
    assert chain_votes(similar, roles, [("PickupObject", ("apple",))]) == {}
    finished = [*done, ("GotoLocation", ("fridge",)), ("PutObject", ("apple", "fridge"))]
    assert chain_votes(similar[:1], roles, finished) == {None: 1.0}


def test_the_chain_weight_moves_the_choice(plan_model: AlfredPlanModel) -> None:
    ctx = _ctx("Put a heated apple in the fridge.")
    similar = (SimilarPlan("heat an egg", 0.9, "pick_heat_then_place_in_recep", HEAT_EGG),)
    without = KgPolicy(plan_model, graph_weight=0.0, chain_weight=0.0).choose(ctx, [])
    with_chains = KgPolicy(plan_model, graph_weight=0.0, chain_weight=0.9).choose(
        PlanContext(**{**ctx.__dict__, "similar": similar}), [])
    assert without.step is not None and without.step.args == ("countertop",)
    assert with_chains.step is not None and with_chains.step.args == ("diningtable",)
    with pytest.raises(BadInput, match="at most 1"):
        KgPolicy(plan_model, graph_weight=0.5, chain_weight=0.6)
