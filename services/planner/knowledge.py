"""L: what the knowledge service says followed subtasks like the last one (paper eq. 5-6).

The planner never touches Neo4j: it asks kg_api over HTTP. Candidates are aggregated per subgoal
(ALFRED: per (action, args); elsewhere per text) with similarity-weighted NEXT counts,
sum_j sim_j x count_j over the retrieved events j it followed, and normalised into a share.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from kg_schema.graph import Dataset
from kg_schema.lru import LruCache
from services.kg_api.client import AsyncKgApiClient
from services.kg_api.schemas import EventRef, RetrieveResponse, StartHit, StartResponse
from services.planner.policies.base import SimilarPlan
from services.planner.schemas import Candidate, PlanMode

NOOP = "NoOp"


@dataclass(frozen=True)
class RetrievalQuery:
    """What to ask kg_api for one plan step: the last subtask (or, at the start, the task)."""

    text: str
    start: bool        # no subtask done yet: retrieve similar tasks and their first subtasks
    k: int
    mode: PlanMode
    dataset: Dataset

    def kg_mode(self) -> tuple[str, str | None]:
        return ("separate", self.dataset.value) if self.mode is PlanMode.PLAN_S else ("fused", None)


def _key(event: EventRef) -> tuple:
    if event.action:
        return (event.dataset, event.action, tuple(event.args or ()))
    return (event.dataset, event.text.strip().lower())


@dataclass
class _Acc:
    event: EventRef
    weight: float = 0.0
    count: int = 0
    via: str = ""
    similarity: float = -1.0


def _add(acc: dict[tuple, _Acc], event: EventRef, weight: float, count: int, via: str, sim: float) -> None:
    entry = acc.setdefault(_key(event), _Acc(event))
    entry.weight += weight
    entry.count += count
    if sim > entry.similarity:
        entry.via, entry.similarity = via, sim


def _ranked(acc: dict[tuple, _Acc]) -> list[Candidate]:
    total = sum(a.weight for a in acc.values()) or 1.0
    rows = sorted(acc.values(), key=lambda a: (-a.weight, a.event.text))
    return [Candidate(text=a.event.text, action=a.event.action, args=a.event.args,
                      score=a.weight / total, count=a.count, via=a.via, similarity=a.similarity,
                      dataset=a.event.dataset) for a in rows]


def successor_candidates(response: RetrieveResponse) -> list[Candidate]:
    acc: dict[tuple, _Acc] = {}
    for hit in response.hits:
        for succ in hit.successors:
            _add(acc, succ.event, hit.score * succ.count, succ.count, hit.event.text, hit.score)
    return _ranked(acc)


def start_candidates(response: StartResponse) -> list[Candidate]:
    acc: dict[tuple, _Acc] = {}
    for hit in response.hits:
        if hit.first is not None:
            _add(acc, hit.first.event, hit.score, 1, hit.task.text, hit.score)
    return _ranked(acc)


def similar_plan(hit: StartHit) -> SimilarPlan:
    """A similar task with its chain: as subgoals (ALFRED; R2R/REVERIE steps carry none) and as texts."""
    chain = hit.chain or ()
    plan = tuple((s.action, tuple(s.args or ())) for s in chain if s.action and s.action != NOOP)
    return SimilarPlan(hit.task.text, hit.score, hit.task_type, plan, hit.scene,
                       steps=tuple(s.text for s in chain), dataset=hit.task.dataset.value)


NAVIGATION = (Dataset.R2R, Dataset.REVERIE)


class Knowledge:
    """Retrieval through the async kg_api client; planD asks nothing.

    `cache_size` > 0 keeps that many answers (LRU). The service runs without it, so every request
    asks the graph; the offline evaluation turns it on, where the graph cannot change mid-run and
    the same queries recur thousands of times."""

    def __init__(self, client: AsyncKgApiClient, successors: int = 10, cache_size: int = 0) -> None:
        self.client = client
        self.successors = successors
        self.cache_size = cache_size
        self._cache: LruCache[RetrievalQuery, list[Candidate]] = LruCache(cache_size)
        self._similar: LruCache[RetrievalQuery, tuple[SimilarPlan, ...]] = LruCache(cache_size)

    async def similar(self, task: str, k: int, mode: PlanMode, dataset: Dataset) -> tuple[SimilarPlan, ...]:
        """The k tasks whose goals are closest to `task` (the task index of the mode), each with its whole
        chain: one /v1/retrieve/start call with chains. For ALFRED the tasks with subgoals, for R2R/REVERIE
        the navigation tasks (fused, ALFRED's are left out: their steps are not routes); planD asks nothing."""
        if mode is PlanMode.PLAN_D:
            return ()
        query = RetrievalQuery(text=task, start=True, k=k, mode=mode, dataset=dataset)
        cached = self._similar.get(query)
        if cached is not None:
            return cached
        kg_mode, kg_dataset = query.kg_mode()
        response = await self.client.retrieve_start(task, k=k, mode=kg_mode, dataset=kg_dataset, chains=True)
        plans = (similar_plan(h) for h in response.hits)
        if dataset is Dataset.ALFRED:
            found = tuple(p for p in plans if p.plan)
        else:
            found = tuple(p for p in plans if p.steps and p.dataset in {d.value for d in NAVIGATION})
        self._similar.put(query, found)
        return found

    async def candidates(self, query: RetrievalQuery) -> list[Candidate]:
        if query.mode is PlanMode.PLAN_D:
            return []
        cached = self._cache.get(query)
        if cached is not None:
            return cached
        found = await self._retrieve(query)
        self._cache.put(query, found)
        return found

    async def prefetch(self, queries: Sequence[RetrievalQuery]) -> None:
        """Fill the cache for many subtask queries with batched retrievals (the evaluation knows its
        expert histories in advance)."""
        if self.cache_size <= 0:
            return
        todo = list(dict.fromkeys(q for q in queries if q.mode is not PlanMode.PLAN_D and not q.start
                                  and q not in self._cache))
        for query, found in zip(todo, await self.batch(todo), strict=True):
            self._cache.put(query, found)

    async def _retrieve(self, query: RetrievalQuery) -> list[Candidate]:
        mode, dataset = query.kg_mode()
        if query.start:
            return start_candidates(await self.client.retrieve_start(query.text, k=query.k, mode=mode,
                                                                     dataset=dataset))
        response = await self.client.retrieve(query.text, k=query.k, mode=mode, dataset=dataset,
                                              successors=self.successors)
        return successor_candidates(response)

    async def batch(self, queries: Sequence[RetrievalQuery]) -> list[list[Candidate]]:
        """Many steps at once (evaluation): one /v1/retrieve/batch call for the subtask queries."""
        out: list[list[Candidate] | None] = [None] * len(queries)
        pending = []
        for i, q in enumerate(queries):
            if q.mode is PlanMode.PLAN_D:
                out[i] = []
            elif q.start:
                out[i] = await self._retrieve(q)
            else:
                pending.append(i)
        for lo in range(0, len(pending), 256):  # the service's batch limit
            chunk = pending[lo:lo + 256]
            bodies = []
            for i in chunk:
                mode, dataset = queries[i].kg_mode()
                body = {"text": queries[i].text, "k": queries[i].k, "mode": mode,
                        "successors": self.successors}
                if dataset:
                    body["dataset"] = dataset
                bodies.append(body)
            for i, response in zip(chunk, await self.client.retrieve_batch(bodies), strict=True):
                out[i] = successor_candidates(response)
        return [c or [] for c in out]
