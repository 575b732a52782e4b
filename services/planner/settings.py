"""Settings of the planner service (`EVENTKG_` environment variables, then `.env`)."""

from __future__ import annotations

from functools import lru_cache

from pydantic import Field, SecretStr
from pydantic_settings import SettingsConfigDict

from kg_schema.modes import PolicyName
from kg_schema.paths import LOCAL_ENV_FILE
from services.local_llm import LOCAL_LLM_URL, MODEL_ALIAS
from services.web.admission import AdmissionConfig

# The kg policy's mixing defaults (chosen on ALFRED valid_seen, confirmed best of a grid on train-holdout;
# docs/evaluation.md, "Tuned on the hold-out").
GRAPH_WEIGHT = 0.0  # measured: L's successors lower HLP at every weight tried with goal_k (docs/evaluation.md)
CHAIN_WEIGHT = 0.0  # measured: the chain vote did not improve HLP at any weight tried (docs/evaluation.md)
CHAIN_K = 20  # similar train tasks retrieved with their chains (for the goal's arguments and the chain vote)
GOAL_K = 5    # of them, the most similar of the goal's task type whose arguments read the goal (a majority
              # of their similarity mass overrules a role the goal names that none used; the goal_k most
              # similar of any type, unanimous, overrule its task type; docs/evaluation.md, fifth pass)
SCENE_K = 0   # scenes guessed when none is given (0: off; measured: lowers HLP at every setting tried)
SCENE_VOTE = 1.0  # how much the similar tasks' scenes weigh against the goal's classes in that guess
SCENE_SHARE = 1.0  # share of the location prior the guessed scenes' priors take (the rest: scene-free)
SOURCE_EVERY_FETCH = False  # a source the goal names: mixed into every fetch of the object, not only the first


class PlannerSettings(AdmissionConfig):
    model_config = SettingsConfigDict(
        env_prefix="EVENTKG_", env_file=str(LOCAL_ENV_FILE), env_file_encoding="utf-8", extra="ignore"
    )

    kg_api_url: str = Field(default="http://127.0.0.1:8100", description="base URL of the knowledge service")
    kg_api_key: SecretStr | None = Field(default=None, description="the knowledge service's API key, when it has one")
    kg_api_timeout: float = Field(default=5.0, gt=0, description="seconds per knowledge-service request")
    # Few retries: a planner request should fail fast with 503 rather than hang while kg_api is down.
    kg_api_retries: int = Field(default=1, ge=0, le=10, description="retries of a failed knowledge-service call")
    llm_base_url: str = Field(default=LOCAL_LLM_URL,
                              description="OpenAI-compatible API base (the part before /chat/completions)")
    llm_model: str = Field(default=MODEL_ALIAS, description="model name sent to the chat endpoint")
    llm_api_key: SecretStr | None = Field(default=None, description="Bearer key of the chat endpoint (none locally)")
    llm_timeout: float = Field(default=30.0, gt=0, description="seconds per chat request")
    llm_retries: int = Field(default=2, ge=0, le=10, description="retries of a chat request on transport errors/5xx")
    llm_max_tokens: int = Field(default=64, ge=8, le=4096, description="longest answer asked of the LLM")
    default_policy: PolicyName = Field(default=PolicyName.KG, description="policy when a request names none")
    planner_host: str = Field(default="127.0.0.1", description="interface `eventkg serve planner` binds")
    planner_port: int = Field(default=8300, ge=1, le=65535, description="port `eventkg serve planner` binds")
    plan_model_split: str = Field(default="train",
                                  description="split of the graph's ALFRED tasks the plan model is built from")
    plan_model: bool = Field(default=True, description="build the ALFRED plan model from kg_api at startup (kg policy)")
    knowledge_refresh_s: float = Field(
        default=60.0, ge=0, description="seconds between checks of the graph's latest load; a changed load "
        "rebuilds the plan model (0: never check)")
    graph_weight: float = Field(default=GRAPH_WEIGHT, ge=0, le=1,
                                description="kg policy: weight of the retrieved successors L (paper eq. 5-6)")
    chain_weight: float = Field(default=CHAIN_WEIGHT, ge=0, le=1,
                                description="kg policy: weight of the similar train tasks' chains (kNN transfer)")
    chain_k: int = Field(default=CHAIN_K, ge=1, le=50,
                         description="kg policy: similar train tasks retrieved with their chains (read by "
                         "goal_k and the chain vote)")
    goal_k: int = Field(default=GOAL_K, ge=0, le=50,
                        description="kg policy: similar train tasks (of the goal's task type) whose subgoal args "
                        "disambiguate the goal's words and fill the roles it leaves unsaid (0: off)")
    scene_k: int = Field(default=SCENE_K, ge=0, le=200,
                         description="kg policy without a scene: the likeliest train scenes (from the goal's classes "
                         "and the similar tasks' scenes) whose location priors are mixed (0: off)")
    scene_vote: float = Field(default=SCENE_VOTE, ge=0,
                              description="kg policy: weight of the similar tasks' scenes in that guess")
    scene_share: float = Field(default=SCENE_SHARE, ge=0, le=1,
                               description="kg policy: share of the location prior the guessed scenes' priors take")
    source_every_fetch: bool = Field(default=SOURCE_EVERY_FETCH,
                                     description="kg policy: a source the goal names (\"from the dresser\") is "
                                     "where every fetch of the object goes (the second of a two-object task "
                                     "too), not only the first")
    retry_after_s: int = Field(default=5, ge=1, description="Retry-After seconds of a 503 answer")
    max_plan_steps: int = Field(default=30, ge=1, description="a plan this long is done, whatever the policy says")


@lru_cache(maxsize=1)
def get_settings() -> PlannerSettings:
    return PlannerSettings()
