"""The learned action model (services/agent/nav_model): its labels (paper section 5.3), the aligner,
a training step on a tiny slice of R2R train, the checkpoint round trip and its errors.

The tiny model trains with the default text input, the learned vocabulary. The sentence-vector
path runs on hashed bags of words (`HashVectors`, 32 dimensions), not MiniLM: the tests exercise the
model and its training, not the sentence encoder, and stay fast."""

from __future__ import annotations

import json
import random
import re
import zipfile
import zlib
from collections.abc import Iterable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cli.main import main as cli_main
from evaluation.nav_baselines import run_random
from kg_schema.errors import BadInput
from kg_schema.instructions import RuleExtractor
from services.agent.backtracking import BacktrackingController, r_labels
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from services.agent.environments.mp3d_navigation import NAV_MAX_SUBTASKS, Mp3dNavigation
from services.agent.episode import run_episode
from services.agent.heuristic_model import HeuristicActionModel
from services.agent.http_planner import WholeInstructionPlanner
from services.agent.metrics import auc
from services.agent.nav_model.align import accuracy_vs_fgr2r, align, edge_counts
from services.agent.nav_model.checkpoint import VERSION, Checkpoint, CheckpointError, load_checkpoint
from services.agent.nav_model.features import STOP, Featurizer
from services.agent.nav_model.model import LearnedActionModel
from services.agent.nav_model.text import MAX_SET_TOKENS, UNK, TextVectors, Vocabulary, tokens
from services.agent.nav_model.training import (
    Samples,
    TrainConfig,
    _r_label,
    dagger_rollouts,
    expert_and_negatives,
    net_policy,
    next_hop,
    train,
    units_of,
)
from services.agent.nav_split import read_episodes
from tests.unit.agent.conftest import DATA_DIR

pytestmark = pytest.mark.skipif(not (DATA_DIR / "r2r" / "R2R_train.json").is_file(), reason="needs the R2R data")

DIM = 32


class HashVectors(TextVectors):
    """Deterministic bag-of-words vectors: each word a fixed random vector (seeded by its crc32)."""

    def __init__(self, dim: int = DIM) -> None:
        super().__init__("hash-bow", dim=dim, cache_dir=None)

    def ensure(self, texts: Iterable[str], batch_size: int = 128) -> None:
        for t in texts:
            if t not in self._vectors:
                v = np.zeros(self.dim, np.float32)
                for w in t.lower().split():
                    v += np.random.default_rng(zlib.crc32(w.encode())).standard_normal(self.dim).astype(np.float32)
                n = float(np.linalg.norm(v))
                self._vectors[t] = v / n if n > 0 else v


@pytest.fixture(scope="module")
def world() -> Mp3dWorld:
    return Mp3dWorld(DATA_DIR)


@pytest.fixture(scope="module")
def r2r_train() -> list:
    return read_episodes(DATA_DIR, "r2r", "train")[0]


# --- labels ---

def test_r_labels_run_from_half_to_one_or_zero_and_clip_past_w() -> None:
    assert r_labels(3, True) == pytest.approx([0.5 + 1 / 6, 0.5 + 2 / 6, 1.0])
    assert r_labels(3, False) == pytest.approx([0.5 - 1 / 6, 0.5 - 2 / 6, 0.0])
    pos, neg = r_labels(2, True), r_labels(2, False)
    assert [_r_label(pos, i, True) for i in (1, 2, 3, 7)] == pytest.approx([0.75, 1.0, 1.0, 1.0])
    assert [_r_label(neg, i, False) for i in (1, 2, 3)] == pytest.approx([0.25, 0.0, 0.0])


def test_samples_of_a_real_episode_carry_the_papers_labels(world: Mp3dWorld, r2r_train: list) -> None:
    ep = next(e for e in r2r_train if len(RuleExtractor().split(e.instruction)) >= 3)
    env = Mp3dGraphEnvironment(world)
    feat = Featurizer(HashVectors(), {"r2r": 1.39})
    out = Samples()
    units = expert_and_negatives(ep, env, feat, 3, random.Random(0), out, RuleExtractor())
    pieces, _ = units_of(ep, RuleExtractor())
    assert units[0].text == ep.instruction and (units[0].start, units[0].end) == (0, len(ep.path) - 1)
    assert [u.text for u in units[1:]] == pieces and units[-1].end == len(ep.path) - 1
    rows = list(zip(out.act, out.taken, out.s, out.r, out.kind, strict=True))
    # The whole instruction's expert steps first: the gold next hops, S only on the last move.
    n = len(ep.path) - 1
    whole = rows[:n + 1]
    assert all(k == 0 for *_, k in whole)
    assert [s for _, _, s, _, _ in whole] == [0.0] * (n - 1) + [1.0, 1.0]
    assert whole[-1][:2] == (STOP, STOP) and whole[-1][3] == 1.0
    expected = [_r_label(r_labels(3, True), i, True) for i in range(1, n + 1)]
    assert [r for *_, r, _ in whole[:n]] == pytest.approx(expected)
    # The gold hops really are the gold path.
    env.reset(ep)
    for j, (act, taken, *_rest) in enumerate(whole[:n]):
        assert act == taken and env.state.neighbours[act] == ep.path[j + 1]
        env.move(act)
    # Negatives: R = 0.5 - i/(2W) along each random rollout; its first move is not the expert's.
    negatives = [i for i, row in enumerate(rows) if row[4] == 1]
    assert negatives
    first = [i for i in negatives if i == 0 or rows[i - 1][4] != 1]
    for i in first:
        run = [rows[j] for j in range(i, len(rows)) if j in set(negatives)][:3]
        assert [r for *_, r, _ in run][:1] == pytest.approx([0.5 - 1 / 6])
        assert run[0][1] != run[0][0] or run[0][0] == STOP  # off the expert's hop (the label points back)
    assert all(0.0 <= r <= 0.5 - 1 / 6 + 1e-9 for _, _, _, r, k in rows if k == 1)


def test_auc() -> None:
    assert auc([0.9, 0.8, 0.1], [True, True, False]) == 1.0
    assert auc([0.1, 0.9], [True, False]) == 0.0
    assert auc([0.5, 0.5], [True, False]) == 0.5
    assert auc([0.5], [True]) is None


# --- the aligner ---

def test_aligner_shares_the_edges_and_gives_bare_stops_none() -> None:
    pieces = ["walk down the hall", "turn left into the kitchen", "stop"]
    assert edge_counts(pieces, 5) == [3, 2, 0]
    assert align(pieces, 5) == [(0, 3), (3, 5), (5, 5)]
    assert sum(edge_counts(["a b c d e f", "g"], 4, "words")) == 4
    assert edge_counts(["a b c d e f", "g"], 4, "words")[0] > edge_counts(["a b c d e f", "g"], 4, "words")[1]
    with pytest.raises(ValueError, match="strategy"):
        edge_counts(pieces, 3, "magic")


def test_aligner_accuracy_against_a_chunk_view(tmp_path: Path) -> None:
    item = {"path": ["a", "b", "c", "d", "e"],
            "new_instructions": "[[['walk', 'ahead'], ['turn', 'left'], ['stop']], [['go'], ['go', 'on']]]",
            "chunk_view": [[[1, 3], [3, 5], [5, 5]], [[1, 2], [2, 5]]]}
    file = tmp_path / "fg.json"
    file.write_text(json.dumps([item]))
    out = accuracy_vs_fgr2r(file)
    # Instruction 1: predicted ends 2, 4, 4 (0-based) = gold 3-1, 5-1, 5-1: all exact.
    # Instruction 2: predicted (0,2), (2,4); gold ends 1, 4: the first is one off.
    assert out["sub_instructions"] == 5 and out["instructions"] == 2
    assert out["end_exact"] == pytest.approx(4 / 5) and out["end_within_1"] == 1.0
    assert out["all_exact"] == 0.5 and out["inner_end_exact"] == pytest.approx(2 / 3)


# --- training on a tiny slice ---

@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory, r2r_train: list) -> tuple[Path, dict, list]:
    out = tmp_path_factory.mktemp("am") / "tiny.pt"
    cfg = TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), epochs=6, dagger_rounds=1, dagger_units=60,
                      max_episodes=300, seed=3, progress=False, lr=3e-3,
                      priors={"r2r": {"d_avg": 1.39, "moves_per_clause": 1.39}})
    card = train(cfg)
    ids = {f"{i}" for i in card["episode_ids"]["r2r"]}
    episodes = [e for e in r2r_train if e.instr_id in ids]
    return out, card, episodes


def test_training_lowers_the_loss_and_writes_a_card(tiny: tuple[Path, dict, list]) -> None:
    out, card, episodes = tiny
    losses = card["losses"]
    assert losses[5] < losses[0] and len(losses) == 7
    assert json.loads(Path(str(out) + ".json").read_text())["rows"] == card["rows"] > 0
    assert card["windows"] == {"r2r": 3} and card["seed"] == 3 and len(episodes) == 300
    held = card["held_in"]
    assert held["expert_action_acc"] > 0.4 and held["r_auc_expert_vs_random"] > 0.6


def test_the_trained_tiny_model_beats_the_random_agent_on_its_episodes(world: Mp3dWorld,
                                                                       tiny: tuple[Path, dict, list]) -> None:
    out, _, episodes = tiny
    model = LearnedActionModel.load(out, "r2r")
    env = Mp3dGraphEnvironment(world)
    learned = random_sr = 0.0
    for ep in episodes:
        controller = BacktrackingController(3, backtracking=False)
        result = run_episode(WholeInstructionPlanner(), Mp3dNavigation(env, model), ep, controller,
                             max_subtasks=NAV_MAX_SUBTASKS)
        learned += result.metrics["SR"]
        random_sr += run_random(env, ep, 0)["SR"]
    assert learned > random_sr + 0.05 * len(episodes)


# --- checkpoints ---

def test_checkpoint_round_trip_predicts_the_same(world: Mp3dWorld, tiny: tuple[Path, dict, list]) -> None:
    out, _, episodes = tiny
    a = LearnedActionModel.load(out, "r2r")
    b = LearnedActionModel(load_checkpoint(out), "r2r")
    assert a.checkpoint.text_kind == "tokens" and a.vectors.words == b.vectors.words
    env = Mp3dGraphEnvironment(world)
    ep = episodes[0]
    obs = env.reset(ep)
    pa, sa, ra = a.outputs(obs, ep.instruction, ep.instruction, [])
    pb, sb, rb = b.outputs(obs, ep.instruction, ep.instruction, [])
    assert np.allclose(pa, pb) and np.allclose(sa, sb) and np.allclose(ra, rb)
    assert pa.shape == (STOP + 1,) and pa[len(obs.candidates):STOP].sum() == 0  # padding never chosen
    choice = a.act(obs, ep.instruction, ep.instruction, [])
    assert 0.0 <= choice.r <= 1.0 and (choice.move is None or choice.move < len(obs.candidates))
    # An avoided first move is never chosen.
    if choice.move is not None:
        again = a.act(obs, ep.instruction, ep.instruction, [], avoid=frozenset({choice.move}))
        assert again.move != choice.move


@pytest.fixture(scope="module")
def tiny_vectors(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint of the sentence-vector kind (32-dimensional hashed vectors), one quick epoch."""
    out = tmp_path_factory.mktemp("amv") / "tiny-vectors.pt"
    train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), epochs=1, dagger_rounds=0, max_episodes=20,
                      seed=0, progress=False, text="minilm", priors={"r2r": {"d_avg": 1.39, "moves_per_clause": 1.39}}),
          vectors=HashVectors())
    return out


def test_a_sentence_vector_checkpoint_round_trips(world: Mp3dWorld, tiny_vectors: Path, r2r_train: list) -> None:
    a = LearnedActionModel.load(tiny_vectors, "r2r", vectors=HashVectors())
    b = LearnedActionModel(load_checkpoint(tiny_vectors), "r2r", vectors=HashVectors())
    assert a.checkpoint.text_kind == "vectors" and a.checkpoint.embedding_model == "hash-bow"
    ep = r2r_train[0]
    obs = Mp3dGraphEnvironment(world).reset(ep)
    assert all(np.allclose(x, y) for x, y in zip(a.outputs(obs, ep.instruction, ep.instruction, []),
                                                 b.outputs(obs, ep.instruction, ep.instruction, []), strict=True))


def test_missing_or_incompatible_checkpoints_fail_clearly(tmp_path: Path, tiny_vectors: Path) -> None:
    out = tiny_vectors
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a torch checkpoint file"):
        load_checkpoint(junk)
    with pytest.raises(CheckpointError, match="is a folder"):
        load_checkpoint(tmp_path)
    cut = tmp_path / "cut.pt"                         # cut short: its zip directory is gone
    cut.write_bytes(out.read_bytes()[:-200])
    with pytest.raises(CheckpointError, match="not a torch checkpoint file"):
        load_checkpoint(cut)
    other = tmp_path / "other.zip"                    # a zip torch cannot read: one line, not torch's page
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("a.txt", "hello")
    with pytest.raises(CheckpointError, match="not a readable") as err:
        load_checkpoint(other)
    assert "\n" not in str(err.value)
    with pytest.raises(CheckpointError, match=f"^{re.escape(str(out))}.*32-dimensional"):
        LearnedActionModel.load(out, "r2r", vectors=HashVectors(dim=16))
    ckpt = load_checkpoint(out)
    with pytest.raises(CheckpointError, match="32-dimensional"):
        load_checkpoint(out, expect_dim=384)
    with pytest.raises(CheckpointError, match="32-dimensional"):
        LearnedActionModel(ckpt, "r2r", vectors=HashVectors(dim=16))
    old = tmp_path / "old.pt"
    Checkpoint(ckpt.state_dict, ckpt.embedding_model, ckpt.text_dim, ckpt.hidden, ckpt.moves_per_clause,
               ckpt.windows, version=VERSION + 1).save(old)
    with pytest.raises(CheckpointError, match=f"version {VERSION + 1}"):
        load_checkpoint(old)
    # A version-1 checkpoint (before word attention and the vocabulary) is refused, not misread.
    first = tmp_path / "v1.pt"
    Checkpoint(ckpt.state_dict, ckpt.embedding_model, ckpt.text_dim, ckpt.hidden, ckpt.moves_per_clause,
               ckpt.windows, version=1).save(first)
    with pytest.raises(CheckpointError, match="version 1; this build reads version"):
        load_checkpoint(first)


@pytest.mark.parametrize("field, value, message", [("holdout", -5, "holdout must be >= 0"),
                                                   ("dagger_rounds", -1, "dagger-rounds must be >= 0"),
                                                   ("dagger_units", 0, "dagger-units must be >= 1"),
                                                   ("threads", 0, "threads must be >= 1"),
                                                   ("max_episodes", -1, "max-episodes must be >= 1"),
                                                   ("object_dropout", 1.0, "object-dropout must be in")])
def test_bad_training_numbers_are_refused_before_any_work(tmp_path: Path, field: str, value: float,
                                                          message: str) -> None:
    with pytest.raises(BadInput, match=message):
        TrainConfig(data_dir=DATA_DIR, out=tmp_path / "x.pt", **{field: value})


def test_a_holdout_leaving_nothing_to_train_on_is_refused(tmp_path: Path) -> None:
    with pytest.raises(BadInput, match="leaves none of the"):
        train(TrainConfig(data_dir=DATA_DIR, out=tmp_path / "x.pt", datasets=("r2r",), holdout=100_000,
                          progress=False))


def test_calibration_refuses_what_it_cannot_measure(tmp_path: Path, tiny: tuple[Path, dict, list]) -> None:
    from evaluation.nav_calibration import calibrate

    out, _, _ = tiny
    with pytest.raises(BadInput, match="limit must be >= 1"):
        calibrate(out, DATA_DIR, "r2r", "val_seen", limit=0)
    with pytest.raises(BadInput, match="cannot calibrate on reverie"):
        calibrate(out, DATA_DIR, "reverie", "val_seen", fgr2r=DATA_DIR / "fgr2r" / "FGR2R_val_seen.json")
    with pytest.raises(BadInput, match="learned model"):
        calibrate("heuristic", DATA_DIR, "r2r", "val_seen")
    with pytest.raises(BadInput, match="cannot read it as JSON"):
        calibrate(out, DATA_DIR, "r2r", "val_seen", limit=2, fgr2r=tmp_path / "missing.json")
    fake = tmp_path / "fake.json"
    fake.write_text(json.dumps([{"path_id": 5, "new_instructions": "not python ["}]))
    with pytest.raises(BadInput, match="record 5: not an FGR2R record"):
        calibrate(out, DATA_DIR, "r2r", "val_seen", limit=2, fgr2r=fake)


def test_episodes_the_model_trained_on_are_counted_as_held_in(tiny: tuple[Path, dict, list]) -> None:
    from evaluation.nav import trained_on
    from services.agent.nav_model.model import EnsembleActionModel

    out, _, _ = tiny
    model = LearnedActionModel.load(out, "r2r")
    ids = model.checkpoint.card["episode_ids"]["r2r"][:3]
    assert trained_on(model, "r2r", "train", [*ids, "no_such_0"]) == 3
    assert trained_on(model, "r2r", "val_seen", ids) == 0          # the card's ids are of its own split
    pair = EnsembleActionModel([model, LearnedActionModel.load(out, "r2r")])
    assert trained_on(pair, "r2r", "train", ids) == 3
    assert trained_on(HeuristicActionModel(), "r2r", "train", ids) == 0


def test_eval_nav_with_a_missing_checkpoint_is_a_one_line_error(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", "val_seen",
                     "--model", str(tmp_path / "missing.pt"), "--limit", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and err.count("\n") == 1


# --- the learned vocabulary and the DAgger rows ---

def test_the_vocabulary_keeps_frequent_words_and_every_object_word() -> None:
    vocab = Vocabulary.build(["Walk past the sofa.", "walk to the sofa", "turn left at the piano"],
                             names=["coffee table", "piano"])
    assert tokens("Walk past the Sofa!") == ["walk", "past", "the", "sofa"]
    assert {"walk", "the", "sofa", "coffee", "table", "piano"} <= set(vocab.words)
    assert "past" not in vocab.words and "left" not in vocab.words    # seen once: UNK
    row = vocab.text_row("walk past the piano")
    assert list(row[:4]) == [vocab.index["walk"], UNK, vocab.index["the"], vocab.index["piano"]]
    assert not row[4:].any()
    names = vocab.set_row(["coffee table", "table", "piano"])       # distinct words, padded
    assert list(names[:3]) == [vocab.index["coffee"], vocab.index["table"], vocab.index["piano"]]
    assert names.shape == (MAX_SET_TOKENS,) and not names[3:].any()
    assert vocab.dim == len(vocab.words) + 2


def test_dagger_rows_label_r_by_the_models_own_moves(world: Mp3dWorld, tiny: tuple[Path, dict, list]) -> None:
    out, _, episodes = tiny
    model = LearnedActionModel.load(out, "r2r")
    env = Mp3dGraphEnvironment(world)
    pos, neg = r_labels(3, True), r_labels(3, False)
    seen_on = seen_off = 0
    rng = random.Random(0)
    for ep in episodes[:40]:
        unit = units_of(ep, RuleExtractor())[1][0]          # the whole instruction over the whole path
        rows = Samples()
        dagger_rollouts(net_policy(model.net, model.featurizer), model.featurizer, env, [(ep, unit)], rng, rows,
                        False, {"r2r": 3})
        assert rows.kind and set(rows.kind) == {2}
        # Replay the rollout: a move to a viewpoint further along the gold path is labelled
        # 0.5 + k/(2W) (k its index on the path), the i-th other move in a row 0.5 - i/(2W); the
        # action label is always the shortest-path next hop to the goal.
        env.reset(ep)
        along = {vp: j for j, vp in enumerate(ep.path)}
        at = off = 0
        for act, taken, r in zip(rows.act, rows.taken, rows.r, strict=True):
            assert act == next_hop(env, ep.path[-1])
            if taken == STOP:
                break
            dest = env.state.neighbours[taken]
            if along.get(dest, -1) > at:
                at, off = along[dest], 0
                assert r == pytest.approx(_r_label(pos, at, True))
                seen_on += 1
            else:
                off += 1
                assert r == pytest.approx(_r_label(neg, off, False))
                seen_off += 1
            env.move(taken)
    assert seen_on and seen_off


def test_greedy_dagger_rollouts_take_the_models_argmax(world: Mp3dWorld, tiny: tuple[Path, dict, list]) -> None:
    """`--dagger-greedy` adds the agent's own moves (the argmax), whatever the sampling seed."""
    out, _, episodes = tiny
    model = LearnedActionModel.load(out, "r2r")
    env = Mp3dGraphEnvironment(world)
    for ep in episodes[:10]:
        unit = units_of(ep, RuleExtractor())[1][0]
        runs = []
        for seed in (0, 1):
            rows = Samples()
            dagger_rollouts(net_policy(model.net, model.featurizer), model.featurizer, env, [(ep, unit)],
                            random.Random(seed), rows, False, {"r2r": 3}, greedy=True)
            runs.append(rows.taken)
        assert runs[0] == runs[1] and runs[0]
        probs, _, _ = model.outputs(env.reset(ep), ep.instruction, ep.instruction, [])
        assert runs[0][0] == int(np.argmax(probs))


# --- the target / room features and REVERIE's relabelling ---

def test_the_target_is_the_object_after_the_verb_not_the_last_words() -> None:
    from services.agent.nav_model.target_words import read_target

    cases = {
        "Go to the laundry room and open the cabinet above the washing machine": "cabinet",
        "Go to the bathroom on level 1 past the living room and bring me the plate on the counter": "plate",
        "Go to the dining room and pull out the first chair on the side with the giant mirror": "chair",
        "Go to the bathroom on first level and wipe and clean the circular mirror": "mirror",
        "go into the walk in closet and bring the stack of clothes from the top shelf": "clothe",
        "Go to the office on level 3 and bring me the pillow on the chair": "pillow",
        # v4: a participle or adverb ends the phrase, a determiner opens the next one
        "Go to the bathroom with wood paneling and bring me the towel hanging in front of the sink": "towel",
        "Go to the office on level 1 and move the coffee table completely onto the carpet": "table",
        "Go to the bathroom with the big white round bath tub and turn on the tv opposite the tub": "tv",
        "Go up to the living room on level 2 and fetch me a pillow the one nearest the table lamp": "pillow",
        # a pronoun object names it in the clause before; a vague head leaves it to the next phrase
        "Go to the lounge and take down the picture closest to the door and bring it to me": "picture",
        "Go inside of the office and remove the items from the shelf closest to the light switch": "shelf",
        "Go to the far corner of the living room and bring me one of the blue cushions": "cushion",
        # place phrases are passed over while the clause goes on
        "Go to the bathroom in the hallway to the right of the landing open one of the bathroom cabinets": "cabinet",
    }
    for text, head in cases.items():
        t = read_target(text)
        assert head in t.head and len(t.head) <= 4, (text, t.head)
    # Synonyms the boxes use, a compound's joined form, and a part's object.
    assert {"tv", "television"} <= read_target("Go to the den and turn off the television").head
    assert {"top", "countertop"} <= read_target("Go to the kitchen and clear the counter top across from the sink").head
    assert {"lid", "toilet"} <= read_target("Go to the bathroom and close the lid on the toilet").head
    rooms = read_target("Go to the laundry room and open the cabinet").rooms
    assert rooms and "washer" in rooms[0]        # a room word also matches its typical objects


def test_reverie_dagger_relabels_toward_any_viewpoint_that_sees_the_target(world: Mp3dWorld) -> None:
    from services.agent.nav_model.training import Unit, next_hop_any, success_viewpoints

    episodes = read_episodes(DATA_DIR, "reverie", "train")[0][:30]
    env = Mp3dGraphEnvironment(world)
    wider = 0
    for ep in episodes:
        whole = Unit(ep.instruction, 0, len(ep.path) - 1)
        done = success_viewpoints(world, ep, whole)
        assert ep.path[-1] in done
        assert all(world.target_visible(ep.scan, vp, ep.obj_id) for vp in done - {ep.path[-1]})
        wider += len(done) > 1
        # A piece's unit keeps its own end; an R2R unit too.
        assert success_viewpoints(world, ep, Unit("x", 0, 1)) == frozenset({ep.path[1]})
        env.reset(ep)
        label = next_hop_any(env, done)
        if ep.path[0] in done:
            assert label == STOP
        else:   # the next hop shortens the way to the nearest viewpoint that sees the target
            here = ep.path[0]
            g = env.state.graph
            best = min(g.distance(here, t) for t in done)
            nxt = env.state.neighbours[label]
            assert min(g.distance(nxt, t) for t in done) + g.edge_length(here, nxt) == pytest.approx(best)
    assert wider > 0


def test_an_ensemble_averages_its_members(world: Mp3dWorld, tiny: tuple[Path, dict, list]) -> None:
    from services.agent.nav_model.model import EnsembleActionModel

    out, _, episodes = tiny
    single = LearnedActionModel.load(out, "r2r")
    pair = EnsembleActionModel.load([out, out], "r2r")
    ep = episodes[1]
    obs = Mp3dGraphEnvironment(world).reset(ep)
    for x, y in zip(single.outputs(obs, ep.instruction, ep.instruction, []),
                    pair.outputs(obs, ep.instruction, ep.instruction, []), strict=True):
        assert np.allclose(x, y, atol=1e-6)
    assert single.act(obs, ep.instruction, ep.instruction, []) == pair.act(obs, ep.instruction, ep.instruction, [])
    with pytest.raises(CheckpointError):
        EnsembleActionModel([])


def test_calibration_reads_an_ensemble_as_the_agent_does(tiny: tuple[Path, dict, list], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """`eval calibration --model a.pt,b.pt` averages like `eval nav`: a checkpoint twice is the checkpoint."""
    from evaluation.nav_calibration import calibrate

    out, _, _ = tiny
    single = calibrate(out, DATA_DIR, "r2r", "val_seen", limit=8)
    pair = calibrate(f"{out},{out}", DATA_DIR, "r2r", "val_seen", limit=8)
    keys = ("expert_action_acc", "s_fires_at_end", "s_fires_before_end", "r_auc_expert_vs_random",
            "own_moves", "r_auc_own_on_vs_off", "r_mean_own_on")
    assert single["rows"] == pair["rows"] > 0 and single["own_moves"] > 0
    for key in keys:
        assert single[key] == pytest.approx(pair[key], abs=1e-6), key
    assert cli_main(["eval", "calibration", "--model", f"{out},{out}", "--data", str(DATA_DIR), "--dataset", "r2r",
                     "--split", "val_seen", "--limit", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == f"{out},{out}"
    code = cli_main(["eval", "calibration", "--model", str(out), "--data", str(DATA_DIR), "--dataset", "reverie",
                     "--split", "val_seen", "--limit", "3"])        # trained on R2R only: a one-line error
    err = capsys.readouterr().err
    assert code == 2 and "not trained on reverie" in err and err.count("\n") == 1


def test_done_needs_target_stops_and_ends_only_where_the_target_is_named() -> None:
    from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
    from services.agent.nav_model.model import done_only_at_target

    goal = "Go to the living room and wipe the coffee table"            # the target's head word: table
    cands = (NavCandidate(0, 0.0, 0.0, 2.0, False, ("coffee table",)), NavCandidate(1, 1.0, 0.0, 2.0, False, ("sofa",)))
    probs = np.zeros(STOP + 1)
    probs[[0, 1, STOP]] = [0.2, 0.3, 0.5]
    s = np.full(STOP + 1, 0.9)
    away = NavObservation(cands, ("sofa",), 3, 12)
    p, gated = done_only_at_target(probs, s, away, goal)
    assert p[STOP] < 0 and p[1] == 0.3                  # no STOP without the table in view: search on
    assert gated[0] == 0.9 and gated[1] == 0.0          # S only on the move toward the table
    here = NavObservation(cands, ("coffee table", "sofa"), 3, 12)
    p, _ = done_only_at_target(probs, s, here, goal)
    assert p[STOP] == 0.5                               # where it is named, the model's own STOP stands
    p, same = done_only_at_target(probs, s, away, "Walk around")   # no readable target: unchanged
    assert np.array_equal(p, probs) and np.array_equal(same, s)


class _FixedMember:
    """An ensemble member that answers fixed (probabilities, S, R) over two slots for every step."""

    dataset = "r2r"

    def __init__(self, probs: list[float], s: list[float], r: list[float]) -> None:
        self.out = (np.array([probs]), np.array([s]), np.array([r]))

    def outputs_many(self, steps: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.repeat(v, len(steps), axis=0) for v in self.out)  # type: ignore[return-value]


def test_an_ensemble_combines_its_members_r_and_s_as_asked() -> None:
    from services.agent.nav_model.model import COMBINES, EnsembleActionModel, combine_members

    members = [_FixedMember([0.6, 0.4], [0.2, 0.9], [0.9, 0.3]), _FixedMember([0.2, 0.8], [0.4, 0.7], [0.3, 0.5]),
               _FixedMember([0.4, 0.6], [0.9, 0.2], [0.6, 0.4])]
    # The members choose slot 0, 1, 1: slot 0 has a third of the votes, slot 1 two thirds.
    expected_r = {"mean": [0.6, 0.4], "min": [0.3, 0.3], "median": [0.6, 0.4], "max": [0.9, 0.5],
                  "mean-std": [0.6 - np.std([0.9, 0.3, 0.6]), 0.4 - np.std([0.3, 0.5, 0.4])],
                  "mean-agree": [0.6 / 3, 0.4 * 2 / 3]}
    assert set(expected_r) == set(COMBINES)
    steps = [SimpleNamespace(avoid=frozenset())] * 2
    for how, want in expected_r.items():
        probs, s, r = EnsembleActionModel(members, r_combine=how).outputs_many(steps)  # type: ignore[arg-type]
        assert np.allclose(probs, [[0.4, 0.6]] * 2)          # the actions always follow the mean
        assert np.allclose(s, [[0.5, 0.6]] * 2)              # S stays the mean unless asked
        assert np.allclose(r, [want] * 2), how
    _, s, r = EnsembleActionModel(members, s_combine="median").outputs_many(steps[:1])  # type: ignore[arg-type]
    assert np.allclose(s, [[0.4, 0.7]]) and np.allclose(r, [[0.6, 0.4]])   # the majority vote at 0.5
    # An avoided move is no member's choice (as in `choose`): all three then choose slot 0.
    _, _, r = EnsembleActionModel(members, r_combine="mean-agree").outputs_many(
        [SimpleNamespace(avoid=frozenset({1}))])  # type: ignore[list-item]
    assert np.allclose(r, [[0.6, 0.0]])
    # mean - std is clipped to [0, 1]: members far apart near 0 give 0, not a negative R.
    assert combine_members(np.array([[[0.0]], [[0.4]]]), "mean-std")[0, 0] == 0.0
    with pytest.raises(ValueError, match="R combine"):
        EnsembleActionModel(members, r_combine="mode")  # type: ignore[arg-type]


def test_eval_nav_rejects_an_unknown_or_single_model_ensemble_combine(tiny: tuple[Path, dict, list],
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from pydantic import ValidationError

    from evaluation.nav import NavEvalOptions, make_model
    from kg_schema.errors import BadInput
    from services.agent.nav_model.model import EnsembleActionModel

    out, _, _ = tiny
    pair = make_model(f"{out},{out}", 2.0, "r2r", ensemble_r="min", ensemble_s="median")
    assert isinstance(pair, EnsembleActionModel) and (pair.r_combine, pair.s_combine) == ("min", "median")
    with pytest.raises(BadInput, match="combine an ensemble"):
        make_model(str(out), 2.0, "r2r", ensemble_r="min")
    with pytest.raises(ValidationError, match="ensemble_r"):
        NavEvalOptions(data_dir=DATA_DIR, dataset="r2r", split="val_seen", ensemble_r="mode")
    code = cli_main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", "val_seen",
                     "--model", str(out), "--backtrack", "--set", "ensemble_r=min", "--limit", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "combine an ensemble" in err and err.count("\n") == 1


def test_choose_never_picks_an_empty_slot_and_leaves_a_dead_end_when_stop_is_ruled_out() -> None:
    from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
    from services.agent.nav_model.model import choose, done_only_at_target

    goal = "Go to the living room and wipe the coffee table"
    dead_end = NavObservation((NavCandidate(0, 0.0, 0.0, 2.0, False, ("sofa",)),), ("sofa",), 3, 12)
    probs = np.zeros(STOP + 1)
    probs[[0, STOP]] = [0.3, 0.7]
    s, r = np.full(STOP + 1, 0.1), np.full(STOP + 1, 0.6)
    # The retry avoids the only move: without the target rule the agent stops there, as before.
    assert choose(probs, s, r, dead_end, [], frozenset({0}), 0.5).move is None
    # With it STOP is ruled out (no table in view): the only exit is taken again, never slot 1
    # (an empty slot, which used to be the argmax and crashed the walk).
    gated, s_gated = done_only_at_target(probs, s, dead_end, goal)
    choice = choose(gated, s_gated, r, dead_end, [], frozenset({0}), 0.5)
    assert choice.move == 0 and not choice.stop
    assert choose(gated, s_gated, r, dead_end, [], frozenset(), 0.5).move == 0


def test_choose_reports_stops_probability_unless_the_target_rule_ruled_stop_out() -> None:
    from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
    from services.agent.nav_model.model import choose, done_only_at_target

    goal = "Go to the living room and wipe the coffee table"
    cands = (NavCandidate(0, 0.0, 0.0, 2.0, False, ("sofa",)), NavCandidate(1, 1.0, 0.0, 2.0, False, ("lamp",)))
    probs = np.zeros(STOP + 1)
    probs[[0, 1, STOP]] = [0.5, 0.2, 0.3]
    s, r = np.full(STOP + 1, 0.1), np.full(STOP + 1, 0.6)
    here = NavObservation(cands, ("coffee table",), 3, 12)
    away = NavObservation(cands, ("sofa",), 3, 12)
    assert choose(probs, s, r, away, [], frozenset(), 0.5).stop_p == pytest.approx(0.3)   # no target rule
    gated, s_gated = done_only_at_target(probs, s, here, goal)
    assert choose(gated, s_gated, r, here, [], frozenset(), 0.5).stop_p == pytest.approx(0.3)
    gated, s_gated = done_only_at_target(probs, s, away, goal)
    assert choose(gated, s_gated, r, away, [], frozenset(), 0.5).stop_p is None           # STOP ruled out here


def test_choose_reports_the_margin_over_the_allowed_options_only() -> None:
    from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
    from services.agent.nav_model.model import choose

    cands = tuple(NavCandidate(i, float(i), 0.0, 2.0, False, ()) for i in range(3))
    obs = NavObservation(cands, (), 3, 12)
    probs = np.zeros(STOP + 1)
    probs[[0, 1, 2, STOP]] = [0.5, 0.3, 0.15, 0.05]
    s, r = np.zeros(STOP + 1), np.full(STOP + 1, 0.6)
    assert choose(probs, s, r, obs, [], frozenset(), 0.5).margin == pytest.approx(0.2)     # 0.5 - 0.3
    avoided = choose(probs, s, r, obs, [], frozenset({0}), 0.5)                            # 0 is not an option
    assert avoided.move == 1 and avoided.margin == pytest.approx(0.15)                     # 0.3 - 0.15
    one = NavObservation(cands[:1], (), 3, 12)
    only = np.zeros(STOP + 1)
    only[[0, STOP]] = [0.8, -1.0]                                                          # STOP ruled out
    assert choose(only, s, r, one, [], frozenset(), 0.5).margin == pytest.approx(0.8)      # a single option


def test_the_r_readings_report_the_policys_probabilities(tiny: tuple[Path, dict, list],
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from services.agent.environments.mp3d_graph import NavCandidate, NavObservation
    from services.agent.nav_model.model import choose

    cands = tuple(NavCandidate(i, float(i), 0.0, 2.0, False, ()) for i in range(3))
    obs = NavObservation(cands, (), 3, 12)
    probs = np.zeros(STOP + 1)
    probs[[0, 1, 2, STOP]] = [0.5, 0.3, 0.15, 0.05]
    s, r = np.zeros(STOP + 1), np.full(STOP + 1, 0.6)
    assert choose(probs, s, r, obs, [], frozenset(), 0.5).r == pytest.approx(0.6)                 # the R head
    assert choose(probs, s, r, obs, [], frozenset(), 0.5, "policy").r == pytest.approx(0.5)
    assert choose(probs, s, r, obs, [], frozenset({0}), 0.5, "policy").r == pytest.approx(0.3)    # the move made
    came = NavObservation(cands, (), 3, 12, back=2)
    assert choose(probs, s, r, came, [], frozenset(), 0.5, "back").r == pytest.approx(0.85)       # 1 - p(back)
    assert choose(probs, s, r, obs, [], frozenset(), 0.5, "back").r == 1.0                        # at the start
    with pytest.raises(ValueError, match="r_reading must be one of"):
        choose(probs, s, r, obs, [], frozenset(), 0.5, "margin")
    # Through eval nav: a learned model reads it; the heuristic has no policy to read (one-line error).
    out, _, _ = tiny
    code = cli_main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", "val_seen",
                     "--model", str(out), "--backtrack", "--set", "r_reading=policy", "--limit", "2", "--quiet",
                     "--set", "baselines=false", "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["r_reading"] == "policy"
    code = cli_main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", "val_seen",
                     "--model", "heuristic", "--backtrack", "--set", "r_reading=policy", "--limit", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "reads a learned model's policy" in err and err.count("\n") == 1


def test_a_seeded_training_run_is_reproducible_to_the_weight_on_one_machine(tmp_path: Path) -> None:
    """Sampling, DAgger rollouts and object dropout draw from the seed; one torch thread keeps the
    arithmetic in one order (across CPU kinds the kernels may still differ: docs/navigation.md)."""
    import torch

    def weights(out: Path, seed: int) -> dict:
        train(TrainConfig(data_dir=DATA_DIR, out=out, datasets=("r2r",), epochs=1, dagger_rounds=1, dagger_units=20,
                          max_episodes=30, seed=seed, object_dropout=0.2, progress=False, cache_dir=None,
                          priors={"r2r": {"d_avg": 1.39, "moves_per_clause": 1.39}}))
        return load_checkpoint(out).state_dict

    first, again, other = (weights(tmp_path / f"{n}.pt", seed) for n, seed in (("a", 4), ("b", 4), ("c", 5)))
    assert first.keys() == again.keys()
    assert all(torch.equal(first[k], again[k]) for k in first)
    assert not all(torch.equal(first[k], other[k]) for k in first)
