"""Settings of the web app (`EVENTKG_` environment variables, then `.env`)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from kg_schema.paths import DEFAULT_DATA_DIR, LOCAL_ENV_FILE


class WebSettings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="EVENTKG_", env_file=str(LOCAL_ENV_FILE), env_file_encoding="utf-8", extra="ignore"
    )

    web_host: str = Field(default="127.0.0.1", description="interface `eventkg serve web` binds")
    web_port: int = Field(default=8500, ge=1, le=65535, description="port `eventkg serve web` binds")
    kg_api_url: str = Field(default="http://127.0.0.1:8100", description="base URL of the knowledge service")
    kg_api_key: SecretStr | None = Field(default=None, description="the knowledge service's API key, when it has one")
    planner_url: str = Field(default="http://127.0.0.1:8300", description="the planner service the agent calls")
    data_dir: Path | None = Field(
        default=None, description="the datasets' folder (mp3d/connectivity for the scans' graphs, r2r/ and reverie/ "
        "for the gold paths of a trajectories file); empty: ../shared/data beside the repository")
    web_service_timeout: float = Field(default=10.0, gt=0,
                                       description="seconds per call of the web app to kg_api or the planner")
    # The page asks for a whole plan at once: each step is one planner call.
    web_plan_max_steps: int = Field(default=30, ge=1, le=100,
                                    description="most planner steps of one plan the page asks for")
    web_status_poll_s: float = Field(default=3.0, gt=0, description="seconds between the page's checks of kg_api "
                                     "and the planner while either is unavailable")
    web_max_file_mb: float = Field(default=64.0, gt=0, description="largest episodes, trajectories or plans file "
                                   "the page may open (MB)")
    retry_after_s: int = Field(default=5, ge=1, description="Retry-After seconds of a 503 answer")

    @field_validator("data_dir", mode="before")
    @classmethod
    def _empty_is_default(cls, value: object) -> object:
        # An empty EVENTKG_DATA_DIR (as .env.example writes it) means the default, not the current folder.
        return None if value == "" else value

    @property
    def datasets_dir(self) -> Path:
        return self.data_dir or DEFAULT_DATA_DIR


@lru_cache
def get_settings() -> WebSettings:
    return WebSettings()
