"""The graph's nodes and relationships as typed models (DESIGN.md "The graph").

(:Task:<Ds>Task {uid, dataset, split, source_id, text, embedding, n_steps, scan?, task_type?})
    one coarse instruction; <Ds> is Alfred | R2R | Reverie (see kg_schema.graph).
(:Event:<Ds>Event {uid, dataset, text, norm, embedding, concept, frequency, action?, args?})
    one fine subtask, deduplicated per dataset on `norm` (normalised text); `text` is its most
    frequent surface form; `frequency` = number of STEP relationships pointing at it.
(:Concept {uid, dataset, key, action?, n_events})   the conceptualised event.
(:Task)-[:STEP {i, text}]->(:Event)       the task's ordered sequence, i from 0; `text` as written.
(:Event)-[:NEXT {count, probability}]->(:Event)   consecutive subtasks over all tasks of a dataset;
(:Concept)-[:NEXT {count, probability}]->(:Concept)   probability = count / out-count of the source.
(:Event)-[:IS_A]->(:Concept)
(:Load {uid, dataset, split, files, counts, model, started_at, finished_at, duration_s, status})
    provenance of one ingest run (`counts` is a JSON string).
NEXT is always derived from STEP (recomputed after a load), so re-ingest never double counts.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from kg_schema.graph import Dataset


class EventNode(BaseModel):
    uid: str
    dataset: Dataset
    text: str = Field(description="the subtask as written (its most frequent surface form)")
    norm: str = Field(description="normalised text the event is deduplicated on")
    concept: str = Field(description="key of the event's Concept")
    action: str | None = Field(None, description="ALFRED subgoal action (high_pddl), e.g. PickupObject")
    args: list[str] | None = Field(None, description="ALFRED subgoal arguments, lower-cased objects")
    frequency: int = 0


class TaskNode(BaseModel):
    uid: str
    dataset: Dataset
    split: str
    source_id: str
    text: str
    n_steps: int


class ConceptNode(BaseModel):
    uid: str
    dataset: Dataset
    key: str
    action: str | None = None
