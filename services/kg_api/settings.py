"""Settings of the knowledge service (`EVENTKG_` environment variables, then `.env`)."""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import NoDecode

from kg_schema.settings import EmbeddingConfig, Neo4jConfig
from services.kg_api.schemas import DEFAULT_MAX_TEXT_LENGTH
from services.web.admission import AdmissionConfig, limit_field, max_wait_field, queue_field


class KgApiSettings(Neo4jConfig, EmbeddingConfig, AdmissionConfig):
    # Tighter than the planner's (AdmissionConfig): a retrieval is CPU on this machine's cores, so a
    # request beyond the 16 in the system only waits; answering it 503 at once keeps the p99 of the
    # rest bounded while the service stays saturated (docs/benchmarks.md, "Services under load").
    # A fixed 8 suits two idle fast cores; on slower or shared ones the same 8 only queue for the CPU,
    # and queue 4, 40 ms and a target of 80 ms bound the p99 better ("32 clients on a shared machine").
    # Not the default: on a busy machine that sheds at 4 clients already.
    admission_limit: int = limit_field(8, ". kg_api's default; the planner's is 16 (the admission "
                                       "variables set both services)")
    admission_queue: int = queue_field(8, ". kg_api's default; the planner's is 64")
    admission_max_wait_ms: float = max_wait_field(150.0, ". kg_api's default; the planner's is 500")
    kg_api_host: str = Field(default="127.0.0.1", description="interface `eventkg serve kg-api` binds")
    kg_api_port: int = Field(default=8100, ge=1, le=65535, description="port `eventkg serve kg-api` binds")
    api_key: SecretStr | None = Field(
        default=None, description="when set, every /v1 route needs it as `X-API-Key` or `Authorization: Bearer`")
    # NoDecode: a comma-separated list reads more naturally in an env file than JSON.
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated origins allowed by CORS; empty = CORS closed")
    max_text_length: int = Field(default=DEFAULT_MAX_TEXT_LENGTH, ge=1,
                                 description="longest query text (characters) accepted")
    embedding_cache_size: int = Field(default=10_000, ge=0, description="query embeddings kept in the LRU cache")
    embedding_max_batch: int = Field(default=256, ge=1, description="most texts embedded in one model call")
    embedding_batch_window_ms: float = Field(
        default=0.0, ge=0, description="extra wait for more texts before a model call (0: only what is queued)")
    embedding_forward_batch: int = Field(
        default=8, ge=1, description="texts per forward pass within one model call (length-sorted; smaller "
        "passes pad short queries less: 32 mixed queries embed ~1.5x faster in passes of 8 than in one)")
    embedding_threads: int = Field(
        default=2, ge=0, description="threads of the query-embedding model call (ONNX Runtime's intra-op pool, "
        "or torch's; 0: the library's default, one per core). Two, not spinning (below): on the idle 2-core "
        "machine the same one-client latency as one thread and 10-18% more answers per second at 8 and 32 "
        "clients (docs/benchmarks.md); spinning threads took the cores from Neo4j under load")
    embedding_spin: bool = Field(
        default=False, description="with more than one embedding thread, whether ONNX Runtime's pool threads spin "
        "while they wait for work (a lone query answered about 1 ms sooner on idle cores; on busy ones the "
        "spinning takes cores from Neo4j and everything else)")
    embedding_speculate: bool = Field(
        default=False, description="while the model is idle, start embedding a query during its stored-embedding "
        "lookup (a text that is no event's then waits for the slower of the two, not both; off by default: "
        "on 2 cores shared with Neo4j the wasted guesses cost what the overlap saves)")
    vector_candidates: int = Field(
        default=150, ge=1, le=10_000, description="neighbours asked of the vector index before the best k are kept "
        "(its HNSW search explores only as many as asked: asking for k alone misses close matches)")
    vector_rerank: int = Field(
        default=10, ge=0, le=10_000, description="the best this many of the vector index's candidates (at least k; "
        "by the index's score, computed on an int8-quantised copy of the vectors) are scored again by exact cosine "
        "on their stored embeddings and ranked by it (0: ranked by the index's score)")
    graph_batch_in_flight: int = Field(
        default=2, ge=0, description="coalesced graph reads at once: concurrent retrievals (and stored-embedding "
        "lookups) that arrive while these run share the next round trip; 0: every request its own")
    graph_max_batch: int = Field(default=64, ge=1, description="most queries merged into one coalesced graph read")
    reuse_stored_embeddings: bool = Field(
        default=True, description="a query equal to an event's text reuses that event's stored embedding")
    event_texts_refresh_s: float = Field(
        default=300.0, ge=0, description="seconds between re-reads of the graph's event texts, kept in memory so "
        "that an event's text is retrieved in one round trip and any other text costs no lookup (0: never read "
        "them; every query then asks the graph first)")
    # Short timeouts so a request fails fast with 503 while Neo4j is down, instead of hanging.
    neo4j_connection_timeout: float = Field(default=2.0, gt=0, description="seconds to open a Bolt connection")
    neo4j_acquisition_timeout: float = Field(default=3.0, gt=0, description="seconds to get a pooled connection")
    neo4j_retry_time: float = Field(
        default=0.0, ge=0, description="seconds the driver retries a failed read (its retries sleep 1 s and more, "
        "so 0 keeps an outage's 503 fast; the service itself retries once at once on a dropped connection)")
    neo4j_query_timeout: float = Field(default=10.0, gt=0, description="seconds a read may take before it is a 503")
    neo4j_pool_size: int = Field(default=50, ge=1, description="Bolt connections per process")
    retry_after_s: int = Field(default=5, ge=1, description="Retry-After seconds sent with 503 answers")
    server_timing: bool = Field(
        default=False, description="debug: each answer carries a `Server-Timing` header with its stages (admission, "
        "embed, model, graph, neo4j, ...) in ms, which `eventkg bench load` sums into a breakdown")

    @field_validator("api_key", mode="before")
    @classmethod
    def _empty_key_is_none(cls, value: object) -> object:
        # `EVENTKG_API_KEY=` (as in .env.example and docker-compose) means no key, not the empty key.
        if isinstance(value, str) and not value.strip():
            return None
        return value

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value


@lru_cache(maxsize=1)
def get_settings() -> KgApiSettings:
    return KgApiSettings()
