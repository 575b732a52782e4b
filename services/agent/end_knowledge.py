"""What the graph expects around the end of the agent's current subtask, and how it weighs a choice.

`GraphEndKnowledge(kg_url, dataset)` asks kg_api for the events most similar to the subtask with
their concepts' ENDS_NEAR (`POST /v1/retrieve` with `ends: true`; the dataset's own events, as
planS reads the graph, or with `fused` every dataset's, as planF does) and pools them: each object class gets
the mean over the hits of its share, weighted by the hit's similarity. A subtask text is asked once.
`toward_expected_ends` adds `weight` x (the pooled shares of the objects seen) to each move's and
to STOP's probability, so the agent leans toward directions (and stopping where) the similar
subtasks ended. It reaches the agent only in planS / planF, the modes that read the graph.
A checkpoint trained with graph features reads the same pooled shares as inputs (nav_model.features).

`CrossFitEnds` gives them at training: a step in one half of train-fit (`kg_schema.splits.fold_of`
its scan) reads them from the graph of the other half only, so that, as in an unseen house, the
knowledge never holds the step's own house (its own end objects, or those of the other instructions
of its path). Each fold's kg_api is checked to hold no task of the half it serves.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from kg_schema.errors import BadInput
from kg_schema.splits import TRAIN_FIT_FOLDS, fold_of, splits_overlap
from services.agent.environments.mp3d_graph import NavEpisode, NavObservation
from services.agent.nav_model.features import STOP, expected_score
from services.kg_api.client import KgApiClient, KgApiError, RetryPolicy
from services.kg_api.schemas import Hit

BATCH = 128   # subtasks per /v1/retrieve/batch request (the endpoint takes up to 256)

#: subtask text -> object class -> expected share at its end
EndKnowledge = Callable[[str], dict[str, float]]
#: (training episode, subtask text) -> the same, as training reads them (`CrossFitEnds`)
GraphEnds = Callable[[NavEpisode, str], Mapping[str, float]]


class GraphEndKnowledge:
    def __init__(self, kg_url: str, dataset: str, fused: bool = True, k: int = 5, timeout_s: float = 60.0) -> None:
        self.kg_url = kg_url
        self.k = k
        self.dataset = None if fused else dataset
        self._client = KgApiClient(kg_url, timeout=timeout_s, retry=RetryPolicy(overload_wait_s=300.0))
        self._known: dict[str, dict[str, float]] = {}

    def __call__(self, subtask: str) -> dict[str, float]:
        text = " ".join(subtask.split())
        found = self._known.get(text)
        if found is None:
            found = self._known[text] = self._ask(text) if text else {}
        return found

    def prefetch(self, subtasks: Iterable[str], batch: int = BATCH) -> None:
        """Ask for many subtasks at once (`POST /v1/retrieve/batch`): one embedding pass per batch."""
        todo = sorted({t for t in (" ".join(s.split()) for s in subtasks) if t and t not in self._known})
        for i in range(0, len(todo), batch):
            part = todo[i:i + batch]
            try:
                results = self._client.retrieve_batch([self._query(t) for t in part])
            except KgApiError as exc:
                raise KgApiError(f"kg_api at {self.kg_url}: the end knowledge of {len(part)} subtasks: {exc}") from exc
            for text, result in zip(part, results, strict=True):
                self._known[text] = _pooled(result.hits)

    def _query(self, text: str) -> dict[str, Any]:
        query: dict[str, Any] = {"text": text, "k": self.k, "successors": 0, "ends": True,
                                 "mode": "fused" if self.dataset is None else "separate"}
        if self.dataset is not None:
            query["dataset"] = self.dataset
        return query

    def _ask(self, text: str) -> dict[str, float]:
        try:
            hits = self._client.retrieve(**self._query(text)).hits
        except KgApiError as exc:
            raise KgApiError(f"kg_api at {self.kg_url}: the end knowledge of {text!r}: {exc}") from exc
        return _pooled(hits)

    def close(self) -> None:
        self._client.close()


def _pooled(hits: Sequence[Hit]) -> dict[str, float]:
    """Each object class's share at the hits' ends, averaged over the hits weighted by similarity."""
    pooled: dict[str, float] = {}
    total = sum(max(h.score, 0.0) for h in hits)
    for h in hits:
        if h.ends is None or total <= 0:
            continue
        for o in h.ends.objects:
            pooled[o.name] = pooled.get(o.name, 0.0) + o.share * max(h.score, 0.0) / total
    return pooled


class CrossFitEnds:
    """(episode, subtask) -> the expected end objects from the graph of the other train-fit fold
    (`urls`: fold -> the kg_api serving that fold's graph; the episode's own dataset's events)."""

    def __init__(self, urls: Mapping[str, str], k: int = 5) -> None:
        if sorted(urls) != sorted(TRAIN_FIT_FOLDS):
            raise BadInput(f"graph features need a kg_api per train-fit fold ({', '.join(TRAIN_FIT_FOLDS)}), "
                           f"got {', '.join(sorted(urls)) or 'none'}")
        self.urls = dict(urls)
        self.k = k
        self._graphs: dict[tuple[str, str], GraphEndKnowledge] = {}
        for fold, url in self.urls.items():
            _refuse_overlap(url, fold, _other(fold))

    def __call__(self, episode: NavEpisode, subtask: str) -> dict[str, float]:
        return self._graph(episode)(subtask)

    def prefetch(self, units: Iterable[tuple[NavEpisode, str]]) -> None:
        """Ask each graph for its steps' subtasks in batches (training asks every unit's text)."""
        texts: dict[tuple[str, str], list[str]] = {}
        for episode, subtask in units:
            texts.setdefault(self._key(episode), []).append(subtask)
        for key, subtasks in texts.items():
            self._graph_of(key).prefetch(subtasks)

    def _key(self, episode: NavEpisode) -> tuple[str, str]:
        return _other(fold_of(episode.scan)), episode.dataset

    def _graph(self, episode: NavEpisode) -> GraphEndKnowledge:
        return self._graph_of(self._key(episode))

    def _graph_of(self, key: tuple[str, str]) -> GraphEndKnowledge:
        graph = self._graphs.get(key)
        if graph is None:
            fold, dataset = key
            graph = self._graphs[key] = GraphEndKnowledge(self.urls[fold], dataset, fused=False, k=self.k)
        return graph

    def close(self) -> None:
        for graph in self._graphs.values():
            graph.close()


def _other(fold: str) -> str:
    return TRAIN_FIT_FOLDS[1 - TRAIN_FIT_FOLDS.index(fold)]


def _refuse_overlap(url: str, fold: str, serves: str) -> None:
    """The kg_api at `url` (fold `fold`'s graph) serves the steps of `serves`: it must hold none of
    them and must say what it was built from."""
    client = KgApiClient(url, timeout=60.0)
    try:
        loads = [ld for ld in client.stats().loads if (ld.dataset or "").lower() in ("r2r", "reverie")]
    except KgApiError as exc:
        raise KgApiError(f"kg_api at {url} (the {fold} graph): {exc}") from exc
    finally:
        client.close()
    if not loads:
        raise BadInput(f"the graph at {url} holds no R2R or REVERIE load: build it with "
                       f"eventkg ingest --datasets r2r,reverie --split {fold}")
    bad = [ld for ld in loads if ld.split is None or splits_overlap(ld.split, serves)]
    if bad:
        names = ", ".join(f"{ld.dataset} {ld.split}" for ld in bad)
        raise BadInput(f"the graph at {url}, given for {fold}, serves the steps of {serves} but holds "
                       f"{names}: it must be built from {fold} only")


def toward_expected_ends(probs: np.ndarray, observation: NavObservation, shares: dict[str, float],
                         weight: float) -> np.ndarray:
    """The action probabilities (candidates, then STOP last) with each move's and STOP's bonus."""
    if weight <= 0 or not shares:
        return probs
    out = probs.copy()
    for c in observation.candidates:
        out[c.index] += weight * expected_score(c.objects, shares)
    out[STOP] += weight * expected_score(observation.around, shares)
    return out
