"""What `eventkg eval plan` says it measured: the replay's signal, strict beside loose SR, HLP's gold,
and the leak guard (plan-model split, the graph's Load provenance), with fakes for kg_api."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest

from evaluation.leak_guard import leaking_loads
from evaluation.plan import (
    HLP_GOLD,
    Episode,
    EvalOptions,
    SplitLeak,
    check_provenance,
    check_splits,
    summarise,
)
from kg_schema.graph import Dataset
from kg_schema.records import Subtask, TaskRecord
from kg_schema.splits import ALFRED_HOLDOUT_MODULUS as HOLDOUT_MODULUS
from kg_schema.splits import DEV_UNSEEN, alfred_carved_split, splits_overlap
from kg_schema.splits import TRAIN_FIT as FIT_SPLIT
from kg_schema.splits import TRAIN_HOLDOUT as HOLDOUT_SPLIT
from services.agent.environments.alfred_replay import STRICT_DEFINITION, SignalNoise
from services.ingest.readers.alfred import read_alfred
from services.kg_api.client import KgApiNotFound
from services.kg_api.schemas import LoadRef

PUT = ("PutObject", ("apple", "fridge"))
SLICE = ("SliceObject", ("apple",))


def _record(source_id: str = "pick_and_place-Apple-None-Fridge-1/trial_1/ann0") -> TaskRecord:
    return TaskRecord(dataset=Dataset.ALFRED, split="valid_seen", source_id=source_id, text="put an apple away",
                      subtasks=(Subtask("slice it", *SLICE, 3), Subtask("put it", *PUT, 4)))


def _measured(success: bool, strict: bool) -> dict[str, Any]:
    return {"environment": "alfred-subgoal-replay", "completed": 2 if success else 1, "total": 2,
            "expert_path_length": 7, "path_length": 7, "success": success, "strict_success": strict,
            "wrong_attempts": 0 if strict else 1, "replans": 0 if strict else 1}


def _opts(**kw: Any) -> EvalOptions:
    return EvalOptions(alfred_dir=Path("."), split=kw.pop("split", "valid_seen"), progress=False, **kw)


def test_result_json_labels_the_signal_strict_sr_and_the_hlp_gold() -> None:
    merged = Episode(_record(), None, gold=[SLICE, PUT], gold_raw=[SLICE, SLICE, PUT], predicted=[SLICE, PUT],
                     next_right=2)
    plain = Episode(_record("b/t/ann0"), None, gold=[SLICE, PUT], gold_raw=[SLICE, PUT], predicted=[SLICE, PUT],
                    next_right=1)
    result = summarise(_opts(), [merged, plain], [_measured(True, True), _measured(True, False)], 1.0)
    # HLP is scored against the raw high_pddl; the aligned list is beside it with the count that differs
    assert result["hlp_gold"] == HLP_GOLD and result["hlp_accuracy"] == 0.5 and result["hlp_accuracy_aligned"] == 1.0
    assert result["hlp_gold_differs"] == 1 and result["next_subtask_accuracy"] == 3 / 4
    replay = result["replay"]
    assert replay["signal"] == "oracle" and replay["signal_noise"] is None
    assert replay["sr"] == 1.0 and replay["strict_sr"] == 0.5 and replay["strict_sr_definition"] == STRICT_DEFINITION
    assert "ordered subsequence" in replay["sr_definition"]
    # every key the earlier JSON had is still there
    assert {"split", "policy", "mode", "backtrack", "oracle_grounding", "graph_weight", "scene_priors", "k",
            "episodes", "hlp_accuracy", "interaction_accuracy", "next_subtask_accuracy", "next_subtask_steps",
            "llm_fallbacks", "replay", "seconds"} <= set(result)
    assert {"environment", "sr", "gc", "plwsr", "plwgc", "replans"} <= set(replay)
    # the settings that made the plans, the scene guess's included
    assert {"train_split", "named_source", "chain_weight", "chain_k", "goal_k", "scene_k", "scene_vote",
            "source_every_fetch"} <= set(result)
    guessed = summarise(_opts(scene_k=7, scene_vote=2.5), [plain], [_measured(True, True)], 1.0)
    assert (guessed["scene_k"], guessed["scene_vote"]) == (7, 2.5)

    noisy = summarise(_opts(signal_noise=SignalNoise(0.02, 0.1), signal_seed=4), [plain], [_measured(False, False)], 1)
    assert noisy["replay"]["signal"] == "noisy s_flip=0.02 r_std=0.1 seed=4"
    assert noisy["replay"]["signal_noise"] == {"s_flip": 0.02, "r_std": 0.1, "seed": 4}


@pytest.mark.parametrize(("split", "train_split"), [
    ("valid_seen", "valid_seen"), ("val_seen", "valid_seen"), (HOLDOUT_SPLIT, "train"), (HOLDOUT_SPLIT, HOLDOUT_SPLIT),
    ("train", FIT_SPLIT)])
def test_a_plan_model_split_holding_the_evaluated_tasks_is_refused(split: str, train_split: str) -> None:
    with pytest.raises(SplitLeak, match="holds the tasks of the evaluated split"):
        check_splits(_opts(split=split, train_split=train_split))


@pytest.mark.parametrize(("split", "train_split"), [("valid_seen", "train"), (HOLDOUT_SPLIT, FIT_SPLIT)])
def test_disjoint_splits_pass(split: str, train_split: str) -> None:
    check_splits(_opts(split=split, train_split=train_split))


def test_split_overlap_rules() -> None:
    assert splits_overlap("train", HOLDOUT_SPLIT) and splits_overlap(FIT_SPLIT, "train")
    assert not splits_overlap(FIT_SPLIT, HOLDOUT_SPLIT) and not splits_overlap("train", "valid_seen")


class FakeKgApi:
    def __init__(self, loads: list[LoadRef], tasks: set[str] = frozenset()) -> None:  # type: ignore[assignment]
        self.loads, self.tasks, self.looked_up = loads, tasks, []

    async def stats(self) -> Any:
        class Stats:
            loads = self.loads
        return Stats()

    async def task(self, uid: str) -> Any:
        self.looked_up.append(uid)
        if uid not in self.tasks:
            raise KgApiNotFound(f"GET /v1/tasks/{uid}: no task", status=404)
        return {"task": {"uid": uid}}


def _load(split: str, dataset: str = "alfred") -> LoadRef:
    return LoadRef(uid=f"{dataset}:{split}:2026-12-15T06:00:00", dataset=dataset, split=split, status="done")


def _episodes() -> list[Episode]:
    return [Episode(_record(), None, gold=[SLICE, PUT], gold_raw=[SLICE, PUT])]


def test_a_graph_whose_load_holds_the_evaluated_split_is_refused_naming_the_load() -> None:
    client = FakeKgApi([_load("train"), _load("valid_seen"), _load("valid_seen", "r2r")])
    with pytest.raises(SplitLeak, match=r"load alfred:valid_seen:2026-12-15T06:00:00 \(dataset alfred, split "
                                        r"valid_seen, done\)"):
        asyncio.run(check_provenance(client, _opts(), _episodes()))  # type: ignore[arg-type]
    holdout = FakeKgApi([_load("train")])
    with pytest.raises(SplitLeak, match="alfred:train:"):
        asyncio.run(check_provenance(holdout, _opts(split=HOLDOUT_SPLIT), _episodes()))  # type: ignore[arg-type]


def test_a_graph_of_other_splits_passes_and_each_probe_is_looked_up() -> None:
    client = FakeKgApi([_load("train"), _load("valid_seen", "r2r")])
    asyncio.run(check_provenance(client, _opts(), _episodes()))  # type: ignore[arg-type]
    assert client.looked_up == ["alfred:valid_seen:pick_and_place-Apple-None-Fridge-1/trial_1/ann0"]
    fit = FakeKgApi([_load(FIT_SPLIT)])
    asyncio.run(check_provenance(fit, _opts(split=HOLDOUT_SPLIT), _episodes()))  # type: ignore[arg-type]
    assert leaking_loads([_load(FIT_SPLIT)], ["alfred"], HOLDOUT_SPLIT) == []


def test_a_task_of_the_evaluated_split_without_a_load_is_refused() -> None:
    uid = "alfred:valid_seen:pick_and_place-Apple-None-Fridge-1/trial_1/ann0"
    client = FakeKgApi([_load("train")], tasks={uid})
    with pytest.raises(SplitLeak, match=f"holds task {uid}"):
        asyncio.run(check_provenance(client, _opts(), _episodes()))  # type: ignore[arg-type]


def _traj(tmp: Path, task_folder: str, trial: str) -> None:
    folder = tmp / "alfred" / "json_2.1.0" / "train" / task_folder / trial
    folder.mkdir(parents=True)
    folder.joinpath("traj_data.json").write_text(
        '{"plan": {"high_pddl": [{"high_idx": 0, "discrete_action": {"action": "PickupObject", "args": ["apple"]}},'
        ' {"high_idx": 1, "discrete_action": {"action": "NoOp", "args": []}}],'
        ' "low_actions": [{"high_idx": 0}]},'
        ' "turk_annotations": {"anns": [{"task_desc": "pick up an apple", "high_descs": ["take the apple"]}]}}')


def test_the_carved_splits_partition_train_by_floor_plan_and_id(tmp_path: Path) -> None:
    ids = [(f"pick_up-Apple-None-None-{i}", "trial_T1") for i in range(3 * HOLDOUT_MODULUS)]
    for task_folder, trial in ids:
        _traj(tmp_path, task_folder, trial)
    held = {r.source_id for r in read_alfred(tmp_path, HOLDOUT_SPLIT)[0]}
    fit = {r.source_id for r in read_alfred(tmp_path, FIT_SPLIT)[0]}
    unseen = {r.source_id for r in read_alfred(tmp_path, DEV_UNSEEN)[0]}
    train = {r.source_id for r in read_alfred(tmp_path, "train")[0]}
    assert held and fit and not held & fit and not unseen & (held | fit) and held | fit | unseen == train
    assert held == {f"{a}/{b}/ann0" for a, b in ids if alfred_carved_split(f"{a}/{b}") == HOLDOUT_SPLIT}
    # floor plans 6, 18, 26 of this range are dev-unseen kitchens: every record of them, and only them
    assert unseen == {f"pick_up-Apple-None-None-{i}/trial_T1/ann0" for i in (6, 18, 26)}
    assert {r.split for r in read_alfred(tmp_path, HOLDOUT_SPLIT)[0]} == {HOLDOUT_SPLIT}


def test_grounding_refuses_priors_learnt_from_the_evaluated_split() -> None:
    from evaluation.grounding import evaluate_grounding

    with pytest.raises(SplitLeak):
        evaluate_grounding(Path("."), HOLDOUT_SPLIT, train_split="train")


def test_the_named_source_ablation_drops_only_the_source() -> None:
    from evaluation.plan_baselines import NoNamedSourceKg
    from services.planner.alfred.grounding import TaskFrame

    class Model:
        def ground(self, text: str, scene: str | None = None) -> TaskFrame:
            return TaskFrame("pick_and_place_simple", obj="pillow", recep="armchair", source="sofa")

    class Ctx:
        task, scene, similar = "put the pillow from the sofa on the armchair", None, ()

    frame = NoNamedSourceKg(None).frame(Ctx(), Model())  # type: ignore[arg-type]
    assert frame == TaskFrame("pick_and_place_simple", obj="pillow", recep="armchair", source=None)
