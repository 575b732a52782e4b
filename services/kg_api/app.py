"""The FastAPI app: `create_app(settings)`; the lifespan owns the process's one Neo4j driver."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from functools import partial

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from kg_schema.embedding import Encode, make_encoder, model_dimension
from kg_schema.errors import StoreUnavailable
from services.kg_api import ops, routes
from services.kg_api.deps import Runtime
from services.kg_api.embedder import Embedder
from services.kg_api.metrics import Metrics, MetricsMiddleware
from services.kg_api.retrieval import Retriever
from services.kg_api.settings import KgApiSettings, get_settings
from services.kg_api.store import GraphStore, StoredVectors, open_service_driver
from services.web.admission import install_admission
from services.web.errors import install_error_handlers
from services.web.timing import ServerTimingMiddleware

log = logging.getLogger("services.kg_api")

API_VERSION = "1.0.0"
DESCRIPTION = """The VLN-EventKG knowledge service: for the subtask just done, the top-k most similar
subtasks (events) in the event knowledge graph and what followed them (NEXT, by count); at the start
of a task, the most similar coarse tasks and their first subtasks. Mode `fused` searches every
dataset's events, `separate` one dataset's (the paper's planF / planS).

When the service sets `EVENTKG_API_KEY`, every /v1 route needs it in `X-API-Key` or as a Bearer token.
Errors have the body `{"error": {"code", "message", "fields"?}}`; 503 answers carry `Retry-After`."""


def _embedding_thread_init(threads: int) -> None:
    # Runs in the embedding worker thread: torch's intra-op pool size is per calling thread, so this
    # sizes only the service's model calls, not other users of torch in the process.
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def _encoder(settings: KgApiSettings) -> Encode:
    # One thread and short passes: a query is short, and the cores are Neo4j's and the loop's too.
    return make_encoder(settings.embedding_model, settings.embedding_device, settings.embedding_backend,
                        threads=settings.embedding_threads, batch_size=settings.embedding_forward_batch,
                        spin=settings.embedding_spin)


async def _refresh_event_texts(stored: StoredVectors, every_s: float) -> None:
    """Keeps the in-memory set of event texts current; while Neo4j is down, tries again soon."""
    while True:
        try:
            await stored.refresh()
            log.info("event texts: %d known", len(stored.texts or ()))
            await asyncio.sleep(every_s)
        except StoreUnavailable as exc:
            log.warning("reading the event texts failed (%s); trying again in 5 s", exc)
            await asyncio.sleep(5.0)


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: KgApiSettings = app.state.settings
    metrics: Metrics = app.state.metrics
    driver = open_service_driver(settings)
    store = GraphStore(driver, settings.neo4j_database, settings.neo4j_query_timeout, settings.vector_rerank)
    embedder: Embedder | None = None
    stored: StoredVectors | None = None
    retriever: Retriever | None = None
    refresher: asyncio.Task[None] | None = None
    try:
        try:
            await store.verify()
        except StoreUnavailable as exc:
            # Serve anyway: /readyz says not ready and requests get 503 until Neo4j answers.
            log.warning("Neo4j is not reachable at startup: %s", exc)
        # Loading the model takes seconds: do it now, in a thread, not on the first request.
        dimension = await asyncio.to_thread(model_dimension, settings.embedding_model,
                                            settings.embedding_device)
        stored = (StoredVectors(store, settings.embedding_model, settings.graph_batch_in_flight,
                                settings.graph_max_batch) if settings.reuse_stored_embeddings else None)
        encoder = await asyncio.to_thread(_encoder, settings)  # the onnx backend may export first
        embedder = Embedder(encoder, cache_size=settings.embedding_cache_size,
                            max_batch=settings.embedding_max_batch,
                            window_s=settings.embedding_batch_window_ms / 1000, stored=stored,
                            metrics=metrics,
                            thread_init=partial(_embedding_thread_init, settings.embedding_threads),
                            speculate=settings.embedding_speculate)
        retriever = Retriever(store, embedder, settings.max_text_length, settings.vector_candidates,
                              settings.graph_batch_in_flight, settings.graph_max_batch, stored=stored)
        if stored is not None and settings.event_texts_refresh_s > 0:
            refresher = asyncio.create_task(_refresh_event_texts(stored, settings.event_texts_refresh_s),
                                            name="kg-api-event-texts")
        app.state.runtime = Runtime(settings, store, embedder, retriever, metrics, dimension)
        yield
    finally:
        app.state.runtime = None
        if refresher is not None:
            refresher.cancel()
            await asyncio.gather(refresher, return_exceptions=True)
        if retriever is not None:
            await retriever.close()
        if stored is not None:
            await stored.close()
        if embedder is not None:
            await embedder.close()
        await driver.close()


def create_app(settings: KgApiSettings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(title="VLN-EventKG knowledge service", version=API_VERSION, description=DESCRIPTION,
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.metrics = Metrics()
    app.state.runtime = None
    install_error_handlers(app, settings.retry_after_s)
    # Inside the metrics middleware, so an `overloaded` 503 is counted and timed like any answer.
    install_admission(app, settings, on_reject=app.state.metrics.overloaded.inc)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    if settings.server_timing:  # outermost, so its `app` stage is the whole request
        app.add_middleware(ServerTimingMiddleware)
    if settings.cors_origins:  # closed unless configured
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                           allow_headers=["Content-Type", "Authorization", "X-API-Key"])
    app.include_router(ops.router)
    app.include_router(routes.router)
    return app
