"""What routes receive through Depends: the per-process runtime and the API key check."""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from services.kg_api.embedder import Embedder
from services.kg_api.metrics import Metrics
from services.kg_api.retrieval import Retriever
from services.kg_api.settings import KgApiSettings
from services.kg_api.store import GraphStore
from services.web.errors import ServiceStarting, Unauthorized


@dataclass
class Runtime:
    """Everything the lifespan creates once per process."""

    settings: KgApiSettings
    store: GraphStore
    embedder: Embedder
    retriever: Retriever
    metrics: Metrics
    dimension: int


# Dependencies are `async def` although they never await: FastAPI runs a plain `def` dependency in
# its thread pool, a thread hop per request (and GIL handoffs) that cost a tenth of the service's
# time under concurrent load.
async def get_runtime(request: Request) -> Runtime:
    runtime: Runtime | None = getattr(request.app.state, "runtime", None)
    if runtime is None:  # only outside a lifespan (e.g. a test client that skipped startup)
        raise ServiceStarting("the knowledge service is starting: retry shortly")
    return runtime


async def get_settings_of_app(request: Request) -> KgApiSettings:
    settings: KgApiSettings = request.app.state.settings
    return settings


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]

# auto_error=False: the key is optional unless configured, so the check below decides.
_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                               description="the API key, when the service sets EVENTKG_API_KEY")
_bearer = HTTPBearer(auto_error=False, description="the API key as a Bearer token (alternative to X-API-Key)")


#: FastAPI lists the Security schemes below as required; `{}` (no scheme) is added to each /v1 operation
#: as the third alternative: the key is checked only when EVENTKG_API_KEY is set, and one document
#: serves both deployments, so a client generated from it must not believe a key is always required.
KEY_OPTIONAL: dict[str, Any] = {"security": [{}]}


async def require_api_key(
    settings: Annotated[KgApiSettings, Depends(get_settings_of_app)],
    api_key: Annotated[str | None, Security(_api_key_header)],
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
) -> None:
    expected = settings.api_key
    if expected is None:
        return
    given = api_key or (bearer.credentials if bearer is not None else None)
    if given is None or not secrets.compare_digest(given.encode(), expected.get_secret_value().encode()):
        raise Unauthorized("a valid API key is required (header X-API-Key or Authorization: Bearer)")
