"""Settings of the planner service (`EVENTKG_` environment variables, then `.env`)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import SettingsConfigDict

from kg_schema.modes import PolicyName
from kg_schema.paths import LOCAL_ENV_FILE
from services.local_llm import LOCAL_LLM_URL, MODEL_ALIAS
from services.web.admission import AdmissionConfig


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
    kg_policy_config: Path | None = Field(
        default=None, description="a TOML file of the kg policy's configuration (KgPolicyConfig; "
        "evaluation/presets/plan holds examples); none: the measured defaults")
    retry_after_s: int = Field(default=5, ge=1, description="Retry-After seconds of a 503 answer")
    max_plan_steps: int = Field(default=30, ge=1, description="a plan this long is done, whatever the policy says")


@lru_cache(maxsize=1)
def get_settings() -> PlannerSettings:
    return PlannerSettings()
