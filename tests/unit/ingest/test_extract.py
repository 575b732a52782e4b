"""Rule-based and LLM sub-instruction extraction (the LLM against a fake OpenAI-compatible server)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import httpx
import pytest

from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor, split_punctuation, split_rules
from services.ingest.extract import PROMPT_VERSION, LLMExtractConfig, LLMExtractor, make_extractor, parse_llm_answer


def texts(paragraph: str) -> list[str]:
    return [p.text for p in split_rules(paragraph)]


@pytest.mark.parametrize(("paragraph", "expected"), [
    # "and" + motion verb opens a new step
    ("Walk past the table and stop at the door.", ["Walk past the table", "and stop at the door"]),
    # sentences always cut
    ("Exit the bedroom. Turn right at the sofa. Wait there.",
     ["Exit the bedroom", "Turn right at the sofa", "Wait there"]),
    # a comma before a motion verb cuts; a comma in a list does not
    ("Walk past the chairs, tables and sofas, go into the kitchen.",
     ["Walk past the chairs, tables and sofas", "go into the kitchen"]),
    # a bare turn attaches to the action it introduces
    ("Turn left and walk down the hallway.", ["Turn left and walk down the hallway"]),
    # ... but "and" + turn after a real step still cuts
    ("Exit the room and turn left.", ["Exit the room", "and turn left"]),
    # a short opener and a subordinate opener do not stand alone
    ("Go inside and wait by the bed.", ["Go inside and wait by the bed"]),
    ("Once in the kitchen, walk to the fridge and stop.",
     ["Once in the kitchen, walk to the fridge", "and stop"]),
    # "and" + a non-verb is a list, not a step; a lone "then" does not cut
    ("Walk past the sink and the bathtub then stop.", ["Walk past the sink and the bathtub then stop"]),
    ("Go down the stairs, and then turn left into the den.",
     ["Go down the stairs", "and then turn left into the den"]),
])
def test_rule_cues(paragraph: str, expected: list[str]):
    assert texts(paragraph) == expected


def test_pieces_are_spans_of_the_paragraph():
    paragraph = "  Walk forward, then turn left and go up the stairs.  Stop at the top!  "
    pieces = split_rules(paragraph)
    assert [paragraph[p.start:p.end] for p in pieces] == [p.text for p in pieces]
    assert [p.start for p in pieces] == sorted(p.start for p in pieces)
    assert texts("") == [] and texts(" ... ") == []


def test_punctuation_baseline_cuts_at_every_comma_and_sentence_mark():
    assert [p.text for p in split_punctuation("Walk past the chairs, tables and sofas. Stop!")] == \
        ["Walk past the chairs", "tables and sofas", "Stop"]


def test_make_extractor():
    assert isinstance(make_extractor(), RuleExtractor)
    assert make_extractor("punct").split("a, b") == ["a", "b"]
    with pytest.raises(BadInput, match="unknown extractor"):
        make_extractor("magic")


# ---- LLM extractor ---------------------------------------------------------------------------------

PARAGRAPH = "Exit the bedroom and turn left. Walk down the hall and stop at the sink."


class FakeOpenAI:
    """A tiny OpenAI-compatible chat endpoint; answers are queued per test."""

    def __init__(self, *answers: object, status: int = 200) -> None:
        self.answers = list(answers)
        self.status = status
        self.requests: list[httpx.Request] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        assert request.url.path == "/v1/chat/completions"
        if self.status != 200:
            return httpx.Response(self.status, json={"error": "down"})
        content = self.answers.pop(0)
        return httpx.Response(200, json={"choices": [{"message": {"role": "assistant", "content": content}}]})

    def client(self) -> httpx.Client:
        return httpx.Client(transport=httpx.MockTransport(self))


def extractor(fake: FakeOpenAI, cache: Path, model: str = "fake-model") -> LLMExtractor:
    config = LLMExtractConfig(extract_llm_base_url="http://llm.test/v1", extract_llm_model=model,
                              extract_llm_api_key="sk-test", extract_llm_timeout=5)
    return LLMExtractor(config, cache_dir=cache, client=fake.client())


def test_llm_answer_is_used_and_cached(tmp_path: Path):
    answer = ["Exit the bedroom", "and turn left", "Walk down the hall", "and stop at the sink"]
    fake = FakeOpenAI(json.dumps(answer))
    llm = extractor(fake, tmp_path)
    assert llm.split(PARAGRAPH) == answer
    request = fake.requests[0]
    body = json.loads(request.content)
    assert request.headers["authorization"] == "Bearer sk-test"
    assert body["model"] == "fake-model" and body["messages"][-1]["content"] == PARAGRAPH
    key = hashlib.sha256(json.dumps(["fake-model", PROMPT_VERSION, PARAGRAPH]).encode()).hexdigest()
    assert llm.cache_key(PARAGRAPH) == key
    cached = tmp_path / key[:2] / f"{key}.json"
    assert json.loads(cached.read_text())["content"] == json.dumps(answer)
    # A second extractor (a re-ingest) answers from the cache without any request.
    again = extractor(FakeOpenAI(), tmp_path)
    assert again.split(PARAGRAPH) == answer
    assert (again.stats.calls, again.stats.cache_hits, llm.stats.calls) == (0, 1, 1)
    # Another model is another key.
    other = FakeOpenAI(json.dumps(answer))
    assert extractor(other, tmp_path, model="other").split(PARAGRAPH) == answer and len(other.requests) == 1


def test_llm_answer_in_a_code_fence_is_accepted(tmp_path: Path):
    answer = ["Exit the bedroom and turn left", "Walk down the hall and stop at the sink"]
    fake = FakeOpenAI(f"```json\n{json.dumps(answer)}\n```")
    assert extractor(fake, tmp_path).split(PARAGRAPH) == answer


@pytest.mark.parametrize(("content", "reason"), [
    ("Sure! Here are the steps: exit, turn", "not JSON"),
    ('{"steps": ["Exit the bedroom"]}', "not a non-empty JSON list"),
    ("[]", "not a non-empty JSON list"),
    ('["Exit the bedroom and turn left", ""]', "not a list of non-empty strings"),
    ('["Exit the bedroom", 3]', "not a list of non-empty strings"),
    ('["Go to the kitchen", "Open the fridge"]', "does not cover the paragraph"),
])
def test_invalid_llm_answer_falls_back_to_rules(tmp_path: Path, content: str, reason: str):
    llm = extractor(FakeOpenAI(content), tmp_path)
    assert llm.split(PARAGRAPH) == RuleExtractor().split(PARAGRAPH)
    assert llm.stats.fallbacks == 1 and llm.stats.invalid_reasons == {reason: 1}
    # The invalid answer is cached too: the fallback is deterministic and costs no second request.
    again = extractor(FakeOpenAI(), tmp_path)
    assert again.split(PARAGRAPH) == RuleExtractor().split(PARAGRAPH) and again.stats.cache_hits == 1


def test_failed_request_falls_back_and_is_not_cached(tmp_path: Path):
    down = FakeOpenAI(status=503)
    llm = extractor(down, tmp_path)
    assert llm.split(PARAGRAPH) == RuleExtractor().split(PARAGRAPH)
    assert (llm.stats.errors, llm.stats.fallbacks) == (1, 1)
    assert not list(tmp_path.rglob("*.json"))
    up = FakeOpenAI('["Exit the bedroom and turn left", "Walk down the hall and stop at the sink"]')
    assert len(extractor(up, tmp_path).split(PARAGRAPH)) == 2 and len(up.requests) == 1


def test_parse_llm_answer_tolerates_small_wording_changes():
    paragraph = "Walk past the table and stop at the door."
    assert parse_llm_answer(paragraph, '["walk past the table", "stop at the door"]') == \
        ["walk past the table", "stop at the door"]
    with pytest.raises(ValueError, match="cover"):
        parse_llm_answer(paragraph, '["walk past the table"]')
