"""`eventkg train action-model`: the learned R2R/REVERIE action model (services/agent/nav_model)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from kg_schema.paths import DEFAULT_DATA_DIR


def _action_model(args: argparse.Namespace) -> int:
    from evaluation.nav_priors import train_priors
    from kg_schema.errors import BadInput
    from kg_schema.settings import EmbeddingConfig
    from services.agent.nav_model.training import TrainConfig, train

    datasets = tuple(d.strip() for d in args.datasets.split(",") if d.strip())
    if args.split in ("val_unseen", "test", "valid_unseen"):
        raise BadInput(f"the action model trains on train (or val_seen for a check), not {args.split}")
    priors = {d: train_priors(Path(args.data), d, args.split).as_dict() for d in datasets if d in ("r2r", "reverie")}
    graph = _fold_urls(args.graph_features) if args.graph_features else None
    cfg = TrainConfig(data_dir=args.data, out=args.out, datasets=datasets, split=args.split, epochs=args.epochs,
                      dagger_rounds=args.dagger_rounds, dagger_units=args.dagger_units, seed=args.seed,
                      holdout=args.holdout, text=args.text, dagger_greedy=args.dagger_greedy,
                      dagger_search=args.dagger_search, dagger_search_late=args.dagger_search_late,
                      max_episodes=None if args.max_episodes == 0 else args.max_episodes,
                      threads=args.threads, embedding_model=EmbeddingConfig().embedding_model,
                      object_dropout=args.object_dropout, graph_features=graph, graph_k=args.graph_k,
                      priors=priors, progress=not args.quiet)

    def log(entry: dict[str, Any]) -> None:
        if not args.quiet:
            print(json.dumps(entry), file=sys.stderr)

    card = train(cfg, log=log)
    if args.json:
        print(json.dumps(card, indent=2))
    else:
        held = card["held_in"]
        print(f"wrote {args.out} (+ {args.out}.json): {card['rows']} training rows of "
              f"{sum(card['instructions'].values())} instructions, {card['parameters']} parameters, "
              f"{card['seconds']} s")
        print(f"  held-in: expert action accuracy {held['expert_action_acc']:.3f}, S fires at the sub-path end "
              f"{held['s_fires_at_end']:.3f} (before it {held['s_fires_before_end']:.3f}), R AUC expert vs random "
              f"{held['r_auc_expert_vs_random']:.3f}")
    skipped = card["skipped"]
    if skipped["records"]:
        print(f"{skipped['records']} records skipped (the card lists the first {len(skipped['samples'])}):")
        for line in skipped["samples"]:
            print(f"  {line}")
    return 0


def _fold_urls(value: str) -> dict[str, str]:
    from kg_schema.errors import BadInput
    from kg_schema.splits import TRAIN_FIT_FOLDS

    urls = [u.strip() for u in value.split(",") if u.strip()]
    if len(urls) != len(TRAIN_FIT_FOLDS):
        raise BadInput(f"--graph-features takes {len(TRAIN_FIT_FOLDS)} kg_api URLs, the graphs of "
                       f"{' and '.join(TRAIN_FIT_FOLDS)} in that order, got {len(urls)}: {value!r}")
    return dict(zip(TRAIN_FIT_FOLDS, urls, strict=True))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train models (the learned R2R/REVERIE action model)")
    models = p.add_subparsers(dest="train_command", required=True)
    am = models.add_parser("action-model", help="the small action model with the paper's S and R heads (CPU)")
    am.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="data root (r2r/, reverie/, mp3d/)")
    am.add_argument("--datasets", default="r2r,reverie", help="comma list of r2r, reverie")
    am.add_argument("--split", default="train", help="split to train on (default train)")
    am.add_argument("--out", type=Path, required=True, help="checkpoint to write (the card goes to OUT.json)")
    am.add_argument("--epochs", type=int, default=4, help="teacher-forced epochs")
    am.add_argument("--dagger-rounds", type=int, default=1, help="DAgger rounds (rollouts + one epoch each)")
    am.add_argument("--max-episodes", type=int, default=2500,
                    help="instructions sampled per dataset (0 = all); the default fits the 20 min budget")
    am.add_argument("--dagger-units", type=int, default=1500, help="units rolled out per DAgger round and dataset")
    am.add_argument("--dagger-greedy", action="store_true",
                    help="also roll out the model's argmax from each DAgger unit (the agent's own moves, for R)")
    am.add_argument("--dagger-search", action="store_true",
                    help="REVERIE whole goals: DAgger rollouts last the move budget (15) and R is relabelled "
                         "by progress toward the viewpoints seeing the target (not the paper's path rule)")
    am.add_argument("--dagger-search-late", choices=("all", "r"), default="all",
                    help="with --dagger-search, the search's moves past the path's edges + 3: every label "
                         "(all) or S and R only (r: the late moves do not train the action head)")
    am.add_argument("--holdout", type=int, default=0,
                    help="never train on the first N instructions per dataset (and their paths): "
                         "measure them with eval nav --split train --limit N")
    am.add_argument("--text", choices=("vocab", "minilm"), default="vocab",
                    help="text input: a learned vocabulary with word attention, or MiniLM sentence vectors")
    am.add_argument("--object-dropout", type=float, default=0.0, metavar="P",
                    help="augmentation: leave each object name out of each observation with probability P")
    am.add_argument("--graph-features", metavar="URL_A,URL_B",
                    help="the model also reads the graph's expected end objects of each subtask (planS / planF "
                         "only), cross-fitted: kg_api URLs serving the graphs of train-fit-a and train-fit-b "
                         "(eventkg ingest --datasets r2r,reverie --split train-fit-a); needs --split train-fit")
    am.add_argument("--graph-k", type=int, default=5, help="similar events pooled per subtask (graph features)")
    am.add_argument("--seed", type=int, default=0)
    am.add_argument("--threads", type=int, default=1, help="torch threads (default 1: a shared machine)")
    am.add_argument("--quiet", action="store_true", help="no progress bars or log lines")
    am.add_argument("--json", action="store_true", help="print the card as JSON")
    am.set_defaults(handler=_action_model)
