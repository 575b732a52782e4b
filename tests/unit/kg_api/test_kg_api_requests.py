"""Request validation rules and settings parsing (no server needed)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from kg_schema.errors import BadInput, ConfigError, MigrationError, NotFound, StoreUnavailable
from services.kg_api.schemas import BatchRetrieveRequest, Mode, RetrieveRequest, StartRequest
from services.kg_api.settings import KgApiSettings
from services.web.errors import InvalidField, Unauthorized, status_of


def locs(exc: pytest.ExceptionInfo[ValidationError]) -> list[tuple[object, ...]]:
    return [tuple(e["loc"]) for e in exc.value.errors()]


def test_separate_needs_a_dataset_and_fused_refuses_one() -> None:
    assert RetrieveRequest(text="go", mode=Mode.SEPARATE, dataset="r2r").dataset == "r2r"  # type: ignore[arg-type]
    assert RetrieveRequest(text="go").mode == Mode.FUSED
    with pytest.raises(ValidationError) as exc:
        RetrieveRequest(text="go", mode=Mode.SEPARATE)
    assert locs(exc) == [("dataset",)]
    with pytest.raises(ValidationError) as exc:
        StartRequest(task="go", dataset="alfred")  # type: ignore[arg-type]
    assert locs(exc) == [("dataset",)]


def test_texts_are_stripped_and_must_not_be_empty() -> None:
    assert RetrieveRequest(text="  turn left \n").text == "turn left"
    with pytest.raises(ValidationError) as exc:
        RetrieveRequest(text=" \t ")
    assert locs(exc) == [("text",)]


def test_batch_size_limits() -> None:
    with pytest.raises(ValidationError):
        BatchRetrieveRequest(queries=[])
    with pytest.raises(ValidationError):
        BatchRetrieveRequest(queries=[RetrieveRequest(text="a")] * 257)
    assert len(BatchRetrieveRequest(queries=[RetrieveRequest(text="a")] * 256).queries) == 256


def test_domain_errors_map_to_http_statuses() -> None:
    assert status_of(InvalidField(("text",), "too long")) == (422, "bad_input")
    assert status_of(BadInput("x")) == (422, "bad_input")
    assert status_of(NotFound("x")) == (404, "not_found")
    assert status_of(Unauthorized("x")) == (401, "unauthorized")
    assert status_of(StoreUnavailable("x")) == (503, "store_unavailable")
    assert status_of(MigrationError("x")) == (503, "store_unavailable")
    assert status_of(ConfigError("x")) == (500, "config_error")


def test_settings_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EVENTKG_API_KEY", "abc")
    monkeypatch.setenv("EVENTKG_CORS_ORIGINS", "http://a.example, http://b.example")
    monkeypatch.setenv("EVENTKG_KG_API_PORT", "9000")
    monkeypatch.setenv("EVENTKG_MAX_TEXT_LENGTH", "50")
    s = KgApiSettings(_env_file=None)  # type: ignore[call-arg]
    assert s.api_key is not None and s.api_key.get_secret_value() == "abc"
    assert s.cors_origins == ["http://a.example", "http://b.example"]
    assert (s.kg_api_port, s.max_text_length) == (9000, 50)


def test_settings_defaults_are_closed(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("EVENTKG_API_KEY", "EVENTKG_CORS_ORIGINS", "EVENTKG_KG_API_HOST"):
        monkeypatch.delenv(name, raising=False)
    s = KgApiSettings(_env_file=None)  # type: ignore[call-arg]
    assert s.cors_origins == [] and s.kg_api_host == "127.0.0.1" and s.api_key is None


def test_an_empty_api_key_means_none(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EVENTKG_API_KEY", "")
    assert KgApiSettings(_env_file=None).api_key is None  # type: ignore[call-arg]
