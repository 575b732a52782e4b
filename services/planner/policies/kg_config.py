"""How the kg policy mixes what it knows, as one typed configuration (`KgPolicyConfig`).

Its score of a candidate next subgoal is (1 - w - v) P_model + w P_graph + v P_chains: P_model the
plan model's counts from the graph's train chains, P_graph the retrieved successors L (w,
`graph_weight`), P_chains the similar train tasks' chains (v, `chain_weight`); `goal_k` of those
similar tasks read the goal's ambiguous words and unsaid roles. The defaults are the measured best
(docs/evaluation.md); `eventkg eval plan` reads every field from a preset (evaluation/presets/plan),
`--config` or `--set`, and the planner service from the TOML file `EVENTKG_KG_POLICY_CONFIG`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from kg_schema.errors import BadInput

SimilarPart = Literal["type", "hints", "fill", "agree"]


class KgPolicyConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    graph_weight: float = Field(default=0.0, ge=0, le=1, description="w: the weight of the retrieved successors L "
                                "(0: measured, L lowers HLP at every weight tried with goal_k)")
    chain_weight: float = Field(default=0.0, ge=0, le=1, description="v: the weight of the similar tasks' chains "
                                "(0: measured, the chain vote did not improve HLP at any weight tried)")
    chain_k: int = Field(default=20, ge=0, le=50,
                         description="similar train tasks retrieved with their chains (for goal_k and the chain vote)")
    goal_k: int = Field(default=5, ge=0, le=50, description="of them, the most similar of the goal's task type whose "
                        "arguments read the goal (0: the similar-task retrieval off)")
    similar_parts: tuple[SimilarPart, ...] = Field(
        default=("type", "fill"),
        description="what the goal_k similar tasks may change in the goal's reading: `type` (their unanimous task "
        "type), `hints` (their classes and roles as word priors), `fill` (a role the goal leaves unsaid), `agree` "
        "(a named role a majority of them replaced). Default: the parts that hold on unseen floor plans "
        "(dev-unseen HLP, each alone against retrieval off 25.37: type 25.42, fill 25.63, agree 24.86, hints 23.45)")
    scene_k: int = Field(default=0, ge=0, le=200, description="without a scene: the likeliest train scenes whose "
                         "location priors are mixed (0: off; measured, lowers HLP at every setting tried)")
    scene_vote: float = Field(default=1.0, ge=0, description="weight of the similar tasks' scenes against the "
                              "goal's classes in that guess")
    scene_share: float = Field(default=1.0, ge=0, le=1,
                               description="share of the location prior the guessed scenes take (the rest: scene-free)")
    route_k: int = Field(default=0, ge=0, le=50, description="R2R/REVERIE: similar train tasks whose route steps "
                         "expand a coarse instruction's first piece (`policies/nav_route.py`; planS/planF; 0: off)")
    route_steps: int = Field(default=1, ge=1, le=5, description="at most this many route steps walked before it")
    route_max_pieces: int = Field(default=2, ge=1, le=20, description="only instructions of at most this many "
                                  "pieces are coarse enough to expand (R2R's full routes have 3-5)")
    source_every_fetch: bool = Field(default=False, description="a source the goal names goes into every fetch of "
                                     "the object, not only the first")

    @model_validator(mode="after")
    def _weights(self) -> KgPolicyConfig:
        if self.graph_weight + self.chain_weight > 1:
            raise BadInput(f"graph_weight + chain_weight must be at most 1 (got {self.graph_weight} + "
                           f"{self.chain_weight})")
        return self

    @property
    def similar_tasks(self) -> int:
        """Similar train tasks the planner asks for per plan: none when neither reads them."""
        return self.chain_k if self.chain_weight > 0 or self.goal_k > 0 else 0

    @classmethod
    def from_file(cls, path: Path | None) -> KgPolicyConfig:
        """The configuration of a flat TOML file (None: the defaults)."""
        if path is None:
            return cls()
        import tomllib

        from pydantic import ValidationError

        try:
            with open(path, "rb") as fh:
                return cls(**tomllib.load(fh))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise BadInput(f"{path}: not a readable TOML file: {exc}") from exc
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
            raise BadInput(f"{path}: invalid kg policy configuration: {problems}") from exc
