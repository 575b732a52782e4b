"""`eventkg eval calibration`: how well the learned action model's S and R heads are calibrated on a
split's gold paths (docs/navigation.md, "S and R calibration"). `--model` takes one checkpoint or
several, comma-separated, as `eval nav`: an ensemble is read through the outputs the agent acts on
(the members' mean, `EnsembleActionModel.outputs_many`).

Per instruction, the training units (the whole instruction over the whole path, and each rule piece
over its aligned sub-path; for R2R with `--fgr2r`, FGR2R's human sub-instructions over their
`chunk_view` sub-paths instead) are walked by the expert, and a random-action rollout of W moves
starts from each unit's start, exactly as training builds its samples. Reported:
- `s_fires_at_end`: share of the moves that reach a unit's end where S >= 0.5 (S's recall);
- `s_fires_before_end`: share of the expert's other moves where S >= 0.5 (false fires);
- `r_auc_expert_vs_random`: R's AUC separating expert moves from random-rollout moves;
- `expert_action_acc`: the action head's agreement with the gold next hop (and STOP at the end);
- `r_auc_own_on_vs_off`: what backtracking needs: from each unit's start the model walks greedily
  (as the agent does); R's AUC separating its moves that advance along the sub-path from the ones
  off it (`own_off_course`: the share of its moves off it; `r_mean_own_on` / `_off`).
"""

from __future__ import annotations

import ast
import json
import random
import time
from pathlib import Path
from typing import Any

import numpy as np

from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from services.agent.nav_model.features import StepRecorder
from services.agent.nav_model.model import EnsembleActionModel, LearnedActionModel
from services.agent.nav_model.training import (
    Samples,
    Unit,
    dagger_rollouts,
    expert_and_negatives,
    labels_of,
    row_metrics,
)
from services.agent.nav_split import read_episodes, runnable_episodes


def _fgr2r_units(file: Path) -> dict[str, list[Unit]]:
    """instr_id -> the human sub-instructions over their chunk_view sub-paths (0-based)."""
    out: dict[str, list[Unit]] = {}
    try:
        items = json.loads(Path(file).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{file}: cannot read it as JSON: {exc}") from None
    if not isinstance(items, list):
        raise BadInput(f"{file} does not hold a JSON list of FGR2R records")
    for n, item in enumerate(items):
        try:
            splits = ast.literal_eval(item["new_instructions"])
            for i, (subs, chunks) in enumerate(zip(splits, item["chunk_view"], strict=False)):
                if len(subs) == len(chunks):
                    out[f"{item['path_id']}_{i}"] = [Unit(" ".join(t), a - 1, b - 1) for t, (a, b) in
                                                     zip(subs, chunks, strict=True)]
        except (KeyError, TypeError, ValueError, SyntaxError) as exc:
            label = item.get("path_id", f"#{n}") if isinstance(item, dict) else f"#{n}"
            raise BadInput(f"{file}: record {label}: not an FGR2R record ({exc!r})") from None
    return out


def load_models(spec: str, dataset: str) -> tuple[LearnedActionModel | EnsembleActionModel, int]:
    """One checkpoint, or several comma-separated (an ensemble, as `eval nav --model`), and the
    window W they were trained with for `dataset`."""
    paths = [Path(p.strip()) for p in spec.split(",") if p.strip()]
    if not paths:
        raise BadInput("--model needs a checkpoint (or several, comma-separated)")
    model = EnsembleActionModel.load(paths, dataset) if len(paths) > 1 else LearnedActionModel.load(paths[0], dataset)
    windows = [m.checkpoint.windows.get(dataset) for m in members_of(model)]
    if None in windows:
        raise BadInput(f"{spec} was not trained on {dataset}")
    if len(set(windows)) > 1:
        raise BadInput(f"the checkpoints of {spec} were trained with different windows W for {dataset}: {windows}")
    return model, int(windows[0] or 0)


def members_of(model: LearnedActionModel | EnsembleActionModel) -> list[LearnedActionModel]:
    return model.members if isinstance(model, EnsembleActionModel) else [model]


def calibrate(model_spec: str | Path, data_dir: Path, dataset: str, split: str, limit: int | None = None,
              seed: int = 0, fgr2r: Path | None = None) -> dict[str, Any]:
    """`model_spec`: a checkpoint or comma-separated checkpoints (their outputs averaged, as the
    agent averages them: `EnsembleActionModel.outputs_many`)."""
    started = time.perf_counter()
    if limit is not None and limit < 1:
        raise BadInput(f"limit must be >= 1, got {limit}")
    if fgr2r is not None and dataset != "r2r":
        raise BadInput(f"--fgr2r holds R2R sub-instructions: it cannot calibrate on {dataset}")
    if str(model_spec).strip().lower() == "heuristic":
        raise BadInput("calibration reads a learned model's S and R heads: give --model a checkpoint")
    model, window = load_models(str(model_spec), dataset)
    episodes, errors = read_episodes(data_dir, dataset, split)
    if limit is not None:
        episodes = episodes[:limit]
    human = _fgr2r_units(fgr2r) if fgr2r is not None else None
    extractor = RuleExtractor()
    texts = {e.instruction for e in episodes}
    texts.update(p.strip() for e in episodes for p in extractor.split(e.instruction) if p.strip())
    if human is not None:
        texts.update(u.text for units in human.values() for u in units)
    model.warm(sorted(texts))
    env = Mp3dGraphEnvironment(Mp3dWorld(data_dir))
    # The steps are kept raw and encoded by each member at the end (an ensemble's members have
    # their own vocabularies); the greedy rollouts follow the (averaged) outputs, as the agent does.
    steps = StepRecorder()

    def policy(step: Any) -> np.ndarray:
        return model.outputs_many([step])[0][0]

    samples = Samples()
    rng = random.Random(seed)
    used = 0
    for ep in runnable_episodes(episodes, env, errors):
        units = None
        if human is not None:
            units = human.get(ep.instr_id)
            if units is None:
                continue
        done = expert_and_negatives(ep, env, steps, window, rng, samples, extractor, units=units)
        dagger_rollouts(policy, steps, env, [(ep, u) for u in done if u.end > u.start], rng, samples,
                        False, {dataset: window}, greedy=True)
        used += 1
    if used == 0:
        raise BadInput(f"no {dataset} {split} instruction could be calibrated ({len(errors)} records skipped"
                       + (f", the first: {errors[0]}" if errors else "") + ")")
    for m in members_of(model):
        m.vectors.save()
    idx = np.arange(len(samples))
    metrics = row_metrics(model.outputs_many(samples.rows), labels_of(samples), idx)
    return {"model": str(model_spec), "dataset": dataset, "split": split, "instructions": used,
            "units": "fgr2r chunk_view" if human is not None else "rule pieces + aligner (as training)",
            "window": window, **metrics, "errors": len(errors), "error_samples": errors[:20],
            "seconds": round(time.perf_counter() - started, 1)}
