"""The extraction metric, on hand-made cases and on the real FGR2R val_seen file, and its CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli.main import main
from evaluation.extraction import evaluate, predicted_boundaries, score
from kg_schema.errors import BadInput
from kg_schema.instructions import split_rules
from services.ingest.readers.fgr2r import HumanSplit, human_boundaries
from tests.conftest import DATA_DIR

FGR2R = DATA_DIR / "fgr2r" / "FGR2R_val_seen.json"


def human(instruction: str, subs: list[list[str]]) -> HumanSplit:
    return HumanSplit("2", 0, instruction, tuple(tuple(s) for s in subs), None, ("a", "b"), "scan")


def test_human_boundaries_on_the_raw_words():
    ins = "Exit the bedroom, cross the room to the left and stop near the divider."
    subs = [["exit", "the", "bedroom"], ["cross", "the", "room", "to", "the", "left"],
            ["and", "stop", "near", "the", "divider"]]
    assert human_boundaries(ins, tuple(tuple(s) for s in subs)) == [3, 9]


def test_human_boundaries_align_lemmatised_tokens_of_another_length():
    # FGR2R joins "mid-room" into one token and lemmatises "seats"; boundaries land on raw word positions.
    ins = "Turn left after the seats, stop mid-room near the sofa."
    subs = (("turn", "left", "after", "the", "seat"), ("stop", "mid-room", "near", "the", "sofa"))
    assert human_boundaries(ins, subs) == [5]


def test_predicted_boundaries_and_micro_average():
    ins = "Walk past the table and stop at the door."
    assert predicted_boundaries(ins, split_rules(ins)) == {4}
    perfect = human(ins, [["walk", "past", "the", "table"], ["and", "stop", "at", "the", "door"]])
    none = human(ins, [["walk", "past", "the", "table", "and", "stop", "at", "the", "door"]])
    result = score([perfect, none], split_rules)
    assert (result.tp, result.fp, result.fn, result.instructions) == (1, 1, 0, 2)
    assert (result.precision, result.recall, result.f1) == (0.5, 1.0, 0.6667)


def test_rule_extractor_beats_the_target_on_val_seen():
    result = evaluate(FGR2R, "rule")
    assert result["instructions"] == 1020
    assert result["f1"] >= 0.90
    assert result["parts"]["heldout"]["f1"] >= 0.90  # rules were developed on the dev part only
    assert 0.65 <= result["baseline"]["f1"] <= 0.78  # the punctuation calibration point (0.71)
    assert evaluate(FGR2R, "punct")["f1"] == result["baseline"]["f1"]


def test_cli_json(capsys: pytest.CaptureFixture[str]):
    assert main(["eval", "extraction", "--fgr2r", str(FGR2R), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"precision", "recall", "f1", "instructions", "baseline"} <= out.keys()
    assert out["f1"] == evaluate(FGR2R)["f1"]


def test_cli_human_output_and_bad_path(capsys: pytest.CaptureFixture[str], tmp_path: Path):
    assert main(["eval", "extraction", "--fgr2r", str(FGR2R), "--extractor", "punct"]) == 0
    out = capsys.readouterr().out
    assert "f1" in out and "baseline (punctuation)" in out
    missing = tmp_path / "missing.json"
    assert main(["eval", "extraction", "--fgr2r", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eventkg: error:") and str(missing) in err and err.count("\n") == 1
    with pytest.raises(BadInput):
        evaluate(FGR2R, "llm")
