"""The train plans the plan model learns from: the graph's own Task -[STEP]-> Event chains, read from
kg_api over HTTP (`GET /v1/plans`, the light form of `GET /v1/tasks`), never from dataset files.

Each task of the split gives one `PlanExample`: its goal, task type and scene (written on the Task by
ingest) and the subgoal of each of its steps (written on the STEP), NoOp excluded. The answer names
the `(:Load)` that last changed the graph; the model remembers it, so a changed graph is noticed
(`KnowledgeSource.changed`) and the model rebuilt.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass

from kg_schema.graph import Dataset
from services.kg_api.client import AsyncKgApiClient
from services.kg_api.schemas import LoadRef, TaskPlan
from services.planner.alfred.plan_model import AlfredPlanModel, PlanExample

log = logging.getLogger(__name__)
PAGE_SIZE = 5000  # 5 pages for the 21,025 train tasks; docs/planner.md says why


def example_of(task: TaskPlan) -> PlanExample:
    return PlanExample.of(task.text, task.task_type, ((s[0], s[1:]) for s in task.plan if s), task.scene)


@dataclass(frozen=True)
class LoadedModel:
    """A plan model and where its knowledge came from."""

    model: AlfredPlanModel
    split: str
    load: LoadRef | None
    seconds: float
    environments: frozenset[str] = frozenset()  # the floor plans of the plans it learnt from

    def describe(self) -> str:
        load = f"load {self.load.uid} ({self.load.status}, finished {self.load.finished_at})" if self.load \
            else "a graph without Load records"
        return f"{self.model.examples} {self.split} plans from {load}, built in {self.seconds:.1f}s"


class GraphChanged(RuntimeError):
    """A load ran while the tasks were being read: the pages may mix two graphs."""


async def fetch_examples(client: AsyncKgApiClient, split: str = "train",
                         page_size: int = PAGE_SIZE) -> tuple[list[PlanExample], LoadRef | None]:
    examples: list[PlanExample] = []
    after: str | None = None
    load: LoadRef | None = None
    first = True
    while True:
        page = await client.plans(Dataset.ALFRED.value, split, after=after, limit=page_size)
        if first:
            load, first = page.load, False
        elif page.load != load:
            raise GraphChanged(f"the graph changed while its {split} tasks were read "
                               f"({load.uid if load else None} -> {page.load.uid if page.load else None})")
        examples.extend(example_of(t) for t in page.plans)
        if page.next is None:
            return examples, load
        after = page.next


async def load_plan_model(client: AsyncKgApiClient, split: str = "train", page_size: int = PAGE_SIZE,
                          attempts: int = 3, limit: int | None = None) -> LoadedModel:
    """The ALFRED plan model of the graph's `split` tasks (read again when a load ran meanwhile);
    `limit`: only the first tasks in uid order (an evaluation's quick run)."""
    started = time.perf_counter()
    for attempt in range(attempts):
        try:
            examples, load = await fetch_examples(client, split, page_size)
            break
        except GraphChanged:
            if attempt == attempts - 1:
                raise
            log.info("the graph changed while reading; reading again")
    examples = examples[:limit] if limit is not None else examples
    model = await asyncio.to_thread(AlfredPlanModel.build, examples)
    environments = frozenset(ex.scene for ex in examples if ex.scene)
    loaded = LoadedModel(model, split, load, time.perf_counter() - started, environments)
    log.info("ALFRED plan model: %s", loaded.describe())
    return loaded


async def current_load(client: AsyncKgApiClient, split: str = "train") -> LoadRef | None:
    """The graph's latest load, as the plans endpoint names it (one task read)."""
    return (await client.plans(Dataset.ALFRED.value, split, limit=1)).load
