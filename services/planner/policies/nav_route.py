"""R2R/REVERIE: what the kg policy reads in an instruction's words, and the route steps the similar
train tasks took toward a goal like it (the coarse-goal expansion).

A coarse instruction ("Walk down the stairs and stop on the landing", REVERIE's "Go to the bathroom
and clean the sink") names where to end, not how to get there. The graph holds, per train task, its
coarse goal and the sub-instructions that reached it. `route_steps` lets the `k` most similar tasks
vote, with their similarity, for each step they took before their last one that shares a content
word with this instruction (a step about the stairs, the hallway or the bathroom it names); the most
voted steps, in the order the tasks took them, are walked before the instruction's own first piece.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from services.planner.policies.base import SimilarPlan

#: Words that say how to move, not where: they do not tie a step to a goal.
_WORDS_IGNORED_TEXT = ("a an the and then to of in on at into onto through past by near with from your you until "
                       "up down turn walk go left right straight stop wait")
_WORDS_IGNORED = frozenset(_WORDS_IGNORED_TEXT.split())


def content_words(text: str) -> set[str]:
    return {w for w in re.findall(r"[a-z]+", text.lower()) if w not in _WORDS_IGNORED and len(w) > 2}


def _norm(text: str) -> str:
    return " ".join(text.split()).lower()


def route_steps(task: str, pieces: Sequence[str], similar: Sequence[SimilarPlan], k: int,
                n_steps: int) -> list[str]:
    """At most `n_steps` route steps for `task` (decomposed into `pieces`) from the `k` most similar
    navigation tasks' chains; [] when none shares a content word with the task."""
    words = content_words(task)
    own = {_norm(p) for p in pieces}
    votes: dict[str, float] = {}
    text_of: dict[str, str] = {}
    position: dict[str, list[float]] = {}
    for plan in sorted(similar, key=lambda p: -p.score)[:k]:
        before_goal = plan.steps[:-1]
        for j, step in enumerate(before_goal):
            key = _norm(step)
            if not key or key in own or not (content_words(step) & words):
                continue
            votes[key] = votes.get(key, 0.0) + max(plan.score, 0.0)
            text_of.setdefault(key, " ".join(step.split()))
            position.setdefault(key, []).append(j / len(plan.steps))
    chosen = sorted(votes, key=lambda s: (-votes[s], s))[:n_steps]
    chosen.sort(key=lambda s: (sum(position[s]) / len(position[s]), s))
    return [text_of[s] for s in chosen]
