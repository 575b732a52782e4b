"""Boundary precision/recall/F1 of a sub-instruction splitter against FGR2R's human splits.

Metric. Both splits are put on one tokenisation, the words of the raw instruction (ASCII alphanumeric
runs, `extract.word_spans`). A boundary is a word position k (0 < k < n words) where a sub-instruction
starts; an instruction with s sub-instructions has s - 1 boundaries. Human boundaries come from the
FGR2R token lists (aligned to the raw words, `fgr2r.human_boundaries`); predicted ones from the
character offsets of the splitter's pieces. TP/FP/FN are summed over all instructions (micro average):
precision = TP / (TP + FP), recall = TP / (TP + FN), F1 = 2PR / (P + R).

Development split: rules were developed on the instructions of even path_ids (`dev`); odd path_ids
(`heldout`) were only scored. Both parts and the whole are reported.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

from kg_schema.errors import BadInput
from kg_schema.instructions import Piece, split_punctuation, split_rules, word_spans
from services.ingest.readers.fgr2r import HumanSplit, human_boundaries, load_human_splits

Splitter = Callable[[str], list[Piece]]
SPLITTERS: dict[str, Splitter] = {"rule": split_rules, "punct": split_punctuation}


@dataclass(frozen=True)
class BoundaryScore:
    precision: float
    recall: float
    f1: float
    instructions: int
    tp: int
    fp: int
    fn: int

    @classmethod
    def from_counts(cls, tp: int, fp: int, fn: int, instructions: int) -> BoundaryScore:
        p = tp / (tp + fp) if tp + fp else 0.0
        r = tp / (tp + fn) if tp + fn else 0.0
        f1 = 2 * p * r / (p + r) if p + r else 0.0
        return cls(round(p, 4), round(r, 4), round(f1, 4), instructions, tp, fp, fn)


def predicted_boundaries(instruction: str, pieces: list[Piece]) -> set[int]:
    """Word positions where the pieces after the first start."""
    starts = [s for s, _ in word_spans(instruction)]
    bounds = set()
    for piece in pieces[1:]:
        k = sum(1 for s in starts if s < piece.start)
        if 0 < k < len(starts):
            bounds.add(k)
    return bounds


def score(splits: Iterable[HumanSplit], splitter: Splitter) -> BoundaryScore:
    tp = fp = fn = n = 0
    for s in splits:
        n += 1
        gold = set(human_boundaries(s.instruction, s.sub_tokens))
        pred = predicted_boundaries(s.instruction, splitter(s.instruction))
        tp, fp, fn = tp + len(gold & pred), fp + len(pred - gold), fn + len(gold - pred)
    return BoundaryScore.from_counts(tp, fp, fn, n)


def _is_dev(s: HumanSplit) -> bool:
    return s.path_id.isdigit() and int(s.path_id) % 2 == 0


def evaluate(fgr2r_file: Path, extractor: str = "rule") -> dict[str, object]:
    """Scores of `extractor` (and of the punctuation baseline) on an FGR2R file, as a JSON-able dict."""
    if extractor not in SPLITTERS:
        raise BadInput(f"unknown extractor {extractor!r}; choose one of {sorted(SPLITTERS)}")
    path = Path(fgr2r_file)
    if not path.is_file():
        raise BadInput(f"FGR2R file {path} does not exist")
    splits, report = load_human_splits(path)
    if not splits:
        raise BadInput(f"{path} holds no instruction with a human split")
    splitter = SPLITTERS[extractor]
    full = score(splits, splitter)
    return {
        **asdict(full),
        "extractor": extractor,
        "file": str(path),
        "baseline": asdict(score(splits, split_punctuation)),
        "parts": {"dev": asdict(score([s for s in splits if _is_dev(s)], splitter)),
                  "heldout": asdict(score([s for s in splits if not _is_dev(s)], splitter))},
        "skipped": report.skipped,
    }
