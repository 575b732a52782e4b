"""What the graph expects around the end of the agent's current subtask, and how it weighs a choice.

`GraphEndKnowledge(kg_url, dataset)` asks kg_api for the events most similar to the subtask with
their concepts' ENDS_NEAR (`POST /v1/retrieve` with `ends: true`; the dataset's own events, as
planS reads the graph, or with `fused` every dataset's, as planF does) and pools them: each object class gets
the mean over the hits of its share, weighted by the hit's similarity. A subtask text is asked once.
`toward_expected_ends` adds `weight` x (the pooled shares of the objects seen) to each move's and
to STOP's probability, so the agent leans toward directions (and stopping where) the similar
subtasks ended. It reaches the agent only in planS / planF, the modes that read the graph.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from services.agent.environments.mp3d_graph import NavObservation
from services.agent.nav_model.features import STOP
from services.kg_api.client import KgApiClient, KgApiError, RetryPolicy

#: subtask text -> object class -> expected share at its end
EndKnowledge = Callable[[str], dict[str, float]]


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

    def _ask(self, text: str) -> dict[str, float]:
        try:
            hits = self._client.retrieve(text, k=self.k, mode="fused" if self.dataset is None else "separate",
                                         dataset=self.dataset, successors=0, ends=True).hits
        except KgApiError as exc:
            raise KgApiError(f"kg_api at {self.kg_url}: the end knowledge of {text!r}: {exc}") from exc
        pooled: dict[str, float] = {}
        total = sum(max(h.score, 0.0) for h in hits)
        for h in hits:
            if h.ends is None or total <= 0:
                continue
            for o in h.ends.objects:
                pooled[o.name] = pooled.get(o.name, 0.0) + o.share * max(h.score, 0.0) / total
        return pooled

    def close(self) -> None:
        self._client.close()


def expected_score(names: tuple[str, ...], shares: dict[str, float]) -> float:
    """How much of what the similar subtasks ended near is among `names` (at most 1)."""
    return min(1.0, sum(shares.get(n, 0.0) for n in names))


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
