"""The operational answers every service gives: /healthz (the process is up) and /readyz."""

from __future__ import annotations

from pydantic import BaseModel, Field


class Health(BaseModel):
    status: str = Field(examples=["ok"])


class Readiness(BaseModel):
    status: str = Field(description="'ready' or 'unavailable'")
    checks: dict[str, str] = Field(description="each check and its outcome ('ok' or why not)")
