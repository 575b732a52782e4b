"""What the train plans teach about planning an ALFRED goal, as counts.

Built from train (goal, subgoal sequence) pairs, the sequences the graph holds:
- the vocabulary (every subgoal arg) and, for words naming several classes, which class they meant;
- the concept chain: role tokens (see `roles`) and what followed each prefix of them, per task type,
  with back-off to the last two tokens and the last one (the graph's concept transitions);
- the location prior: where the agent went before a subgoal, P(GotoLocation target | the next
  subgoal, the task's type and objects[, the scene]);
- role fillers the goal rarely names: which knife slices, which receptacle an object usually ends in.
Scene-conditioned tables are filled only when examples carry a scene; they are used only when a
scene is passed in, so every number can be reported with and without them.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

from kg_schema.records import NOOP, Subgoal
from services.planner.alfred.grounding import GroundingPriors, TaskFrame, ground, prior_keys, source_mention
from services.planner.alfred.roles import (
    ANYWHERE,
    END,
    GOTO,
    Roles,
    abstract,
    abstract_plan,
    instantiate,
    roles_of_plan,
)
from services.planner.alfred.scenes import ScenePrior
from services.planner.alfred.vocabulary import KNIVES, Mention, Vocabulary, normalise

MAX_LOOKAHEAD = 4
# A receptacle named as a landmark ("under the sink") gives way to where train goals that said so put
# the object (the cabinet), when at least this many did and they agree by half.
LANDMARK_MIN = 5
LANDMARK_SHARE = 0.5
_ROLE_NAMES = frozenset({"O", "R", "M", "T", "K"})


@dataclass(frozen=True)
class PlanExample:
    """One train goal and its expert subgoals (NoOp excluded)."""

    text: str
    task_type: str | None
    plan: tuple[Subgoal, ...]
    scene: str | None = None

    @classmethod
    def of(cls, text: str, task_type: str | None, steps: Iterable[tuple[str | None, Sequence[str] | None]],
           scene: str | None = None) -> PlanExample:
        """From (action, args) steps, a graph chain's or a record's: the structured ones, NoOp excluded."""
        plan = tuple((a, tuple(args or ())) for a, args in steps if a and a.strip().lower() != NOOP)
        return cls(text, task_type, plan, scene)


@dataclass(frozen=True)
class Proposal:
    """A ranked next step: a subgoal, or the end of the plan (`subgoal is None`)."""

    subgoal: Subgoal | None
    probability: float
    token: str  # the role token it came from (END for the end)


def _dist(counter: Counter | None) -> list[tuple[str, float]]:
    if not counter:
        return []
    total = sum(counter.values())
    # Highest count first, name breaking ties: the same counts always give the same plan.
    return [(k, v / total) for k, v in sorted(counter.items(), key=lambda kv: (-kv[1], kv[0]))]


class AlfredPlanModel:
    def __init__(self) -> None:
        self.vocabulary = Vocabulary.default()
        self.chain: dict[tuple, Counter] = defaultdict(Counter)
        self.location: dict[tuple, Counter] = defaultdict(Counter)
        self.fillers: dict[tuple, Counter] = defaultdict(Counter)
        self.grounding = GroundingPriors(defaultdict(Counter), defaultdict(Counter))
        self.landmarks: dict[tuple[str, str], Counter] = defaultdict(Counter)  # (kind, landmark) -> receptacle
        self.source_hits: Counter[bool] = Counter()
        self.scenes = ScenePrior()
        self.examples = 0

    # --- building ---

    @classmethod
    def build(cls, examples: Iterable[PlanExample]) -> AlfredPlanModel:
        model = cls()
        rows = list(examples)
        model.vocabulary = Vocabulary.from_names({a for ex in rows for _, args in ex.plan for a in args})
        for ex in rows:
            model._add(ex)
        model.examples = len(rows)
        return model

    def _add(self, ex: PlanExample) -> None:
        task_type = ex.task_type or ""
        roles = roles_of_plan(task_type, ex.plan)
        tokens = abstract_plan(ex.plan, roles)
        sliced = "SliceObject O" in tokens
        for i, nxt in enumerate((*tokens, END)):
            prefix = tokens[:i]
            self.chain[("prefix", task_type, sliced, prefix)][nxt] += 1
            self.chain[("last2", task_type, prefix[-2:])][nxt] += 1
            self.chain[("last1", task_type, prefix[-1:])][nxt] += 1
            self.chain[("any", prefix[-1:])][nxt] += 1
        by_value = {v: r for r, v in roles.by_role().items()}
        for i, (action, args) in enumerate(ex.plan):
            if action != GOTO or not args:
                continue
            j = next((j for j in range(i + 1, len(ex.plan)) if ex.plan[j][0] != GOTO), None)
            following = ex.plan[j] if j is not None else None
            token = tokens[j] if j is not None else END
            for key in self._location_keys(following, token, task_type, roles, ex.scene):
                # Token-level keys generalise across objects, so they count the role the target
                # plays ("R": wherever the object goes) rather than its name.
                target = by_value.get(args[0], args[0]) if key[0] == "token" else args[0]
                self.location[key][target] += 1
        if roles.knife:
            self.fillers[("knife", ex.scene)][roles.knife] += 1
            self.fillers[("knife", None)][roles.knife] += 1
        if roles.recep:
            self.fillers[("recep", task_type, roles.obj)][roles.recep] += 1
            self.fillers[("recep", task_type, None)][roles.recep] += 1
        if roles.obj:
            self.fillers[("obj", task_type, roles.recep)][roles.obj] += 1
            self.fillers[("obj", task_type, None)][roles.obj] += 1
        if roles.toggle:
            self.fillers[("toggle", ex.scene)][roles.toggle] += 1
        # The goal's mentions once: finding them is a third of the build (docs/benchmarks.md).
        mentions = self.vocabulary.mentions(ex.text)
        read = ground(ex.text, self.vocabulary, mentions=mentions)
        if read.landmark and read.recep and roles.recep:
            self.landmarks[(read.landmark, read.recep)][roles.recep] += 1
        self._add_source(ex, roles, read, mentions)
        self._add_grounding(ex, roles, mentions)
        self.scenes.add(ex.scene, ex.plan)

    def _add_source(self, ex: PlanExample, roles: Roles, read: TaskFrame, mentions: list[Mention]) -> None:
        """How often the place a goal says the object comes from is where the agent went to fetch it;
        and which class an ambiguous source word ("from the table") meant: the fetch location (role S)."""
        source = read.source
        fetch = fetch_location(ex.plan, roles.obj)
        if source is not None and fetch is not None:
            self.source_hits[fetch == source] += 1
        m = source_mention(mentions, normalise(ex.text).split())
        if m is not None and fetch is not None and len(m.candidates) > 1 and fetch in m.candidates:
            # The role's own keys only: the role-free one is the other roles' back-off.
            for key in prior_keys("S", m.surface, roles.obj or "")[:2]:
                self.grounding.counts[key][fetch] += 1  # type: ignore[index]
                if ex.scene:
                    self.grounding.scene_counts[key._replace(scene=ex.scene)][fetch] += 1  # type: ignore[index]

    def _add_grounding(self, ex: PlanExample, roles: Roles, mentions: list[Mention]) -> None:
        args = {a for _, sub_args in ex.plan for a in sub_args}
        by_value = {v: r for r, v in roles.by_role().items()}
        counts, scene_counts = self.grounding.counts, self.grounding.scene_counts
        for m in mentions:
            meant = [c for c in m.candidates if c in args]
            if len(m.candidates) < 2 or len(meant) != 1:
                continue
            role = by_value.get(meant[0], "")
            # The same context `ground` conditions on: the task type for the object, else the object.
            context = (ex.task_type or "") if role == "O" else (roles.obj or "")
            for key in prior_keys(role, m.surface, context):
                counts[key][meant[0]] += 1  # type: ignore[index]
                if ex.scene:
                    scene_counts[key._replace(scene=ex.scene)][meant[0]] += 1  # type: ignore[index]

    @staticmethod
    def _location_keys(following: Subgoal | None, token: str, task_type: str, roles: Roles,
                       scene: str | None) -> list[tuple]:
        """Most specific first: the next subgoal with the task's type, objects and scene, down to the
        next subgoal's role token alone."""
        nxt = following or ("<end>", ())
        keys: list[tuple] = []
        if scene:
            keys += [("scene", nxt, task_type, scene), ("scene", nxt, scene)]
        keys += [("params", nxt, task_type, roles.obj, roles.recep), ("type", nxt, task_type), ("next", nxt),
                 ("token", token, task_type), ("token", token)]
        return keys

    # --- using ---

    def ground(self, text: str, scene: str | None = None, hints: Mapping[str, float] | None = None,
               role_hints: Mapping[str, Mapping[str, float]] | None = None,
               task_type: str | None = None) -> TaskFrame:
        return self._past_landmark(ground(text, self.vocabulary, self.grounding, scene, hints, role_hints, task_type))

    def _past_landmark(self, frame: TaskFrame) -> TaskFrame:
        """"Put the mug under the sink": the cabinet, where train goals that said so put it."""
        if not frame.landmark or not frame.recep:
            return frame
        counts = self.landmarks.get((frame.landmark, frame.recep))
        if not counts or sum(counts.values()) < LANDMARK_MIN:
            return frame
        best, share = _dist(counts)[0]
        return replace(frame, recep=best) if best != frame.recep and share >= LANDMARK_SHARE else frame

    def roles_for(self, frame: TaskFrame, history: Sequence[Subgoal] = (), scene: str | None = None) -> Roles:
        """The frame's roles, completed from the history (what was actually done is evidence) and
        from the fillers the goal leaves implicit (the knife, a usual receptacle)."""
        roles = Roles(obj=frame.obj, recep=frame.recep, mrecep=frame.mrecep, toggle=frame.toggle)
        if roles.obj is None:
            roles = replace(roles, obj=self._filler(("obj", frame.task_type, roles.recep),
                                                    ("obj", frame.task_type, None)))
        seen = roles_of_plan(frame.task_type, history)
        if frame.sliced and seen.knife is None and seen.obj in KNIVES:
            # A sliced task picks up its knife before it slices: until the SliceObject, the knife
            # in hand is the knife, not the object (roles_of_plan only tells them apart after it).
            seen = replace(seen, obj=None, knife=seen.obj)
        roles = replace(roles, obj=seen.obj or roles.obj, mrecep=seen.mrecep or roles.mrecep,
                        toggle=seen.toggle or roles.toggle)
        if frame.sliced:
            knife = seen.knife or frame.knife or self._filler(("knife", scene), ("knife", None))
            roles = replace(roles, knife=knife if knife in KNIVES else "butterknife")
        if roles.recep is None:
            roles = replace(roles, recep=self._filler(("recep", frame.task_type, roles.obj),
                                                      ("recep", frame.task_type, None)))
        return roles

    def _filler(self, *keys: tuple) -> str | None:
        for key in keys:
            dist = _dist(self.fillers.get(key))
            if dist:
                return dist[0][0]
        return None

    def token_distribution(self, frame: TaskFrame, tokens: tuple[str, ...]) -> list[tuple[str, float]]:
        """P(next role token | task type, what was done), backing off to shorter contexts."""
        t = frame.task_type
        for key in (("prefix", t, frame.sliced, tokens), ("last2", t, tokens[-2:]), ("last1", t, tokens[-1:]),
                    ("any", tokens[-1:])):
            dist = _dist(self.chain.get(key))
            if dist:
                return dist
        return [(END, 1.0)]

    def location_distribution(self, following: Subgoal | None, token: str, frame: TaskFrame, roles: Roles,
                              scene: str | None) -> list[tuple[str, float]]:
        names = roles.by_role()
        for key in self._location_keys(following, token, frame.task_type, roles, scene):
            dist = _dist(self.location.get(key))
            if key[0] == "token":
                dist = [(names.get(t, t), p) for t, p in dist if t in names or t not in _ROLE_NAMES]
            if dist:
                return dist
        return []

    def propose(self, frame: TaskFrame, history: Sequence[Subgoal], scene: str | None = None,
                n: int = 5, scenes: Sequence[tuple[str, float]] = (), scene_share: float = 1.0,
                source_every_fetch: bool = False) -> list[Proposal]:
        """The most likely next steps after `history`, best first (END = the task is done). Without
        `scene`, `scenes` (a distribution over likely scenes, `ScenePrior.posterior`) mixes the
        scene-conditioned location priors, with `scene_share` of the mass (the rest: the scene-free prior).
        A source the goal names ("from the dresser") is mixed into the navigation before the object's
        first pickup; with `source_every_fetch` into every navigation before a pickup of the object (the
        second of a two-object task too: in train-fit it lies at the named source 223 of 299 times, the
        first 1,098 of 1,468; docs/experiments.md)."""
        roles = self.roles_for(frame, history, scene)
        tokens = tuple(abstract(s, roles) for s in history)
        out: list[Proposal] = []
        for token, p in self.token_distribution(frame, tokens):
            if token == END:
                out.append(Proposal(None, p, END))
            elif token == f"{GOTO} {ANYWHERE}":
                following, following_token = self._following(frame, (*tokens, token), roles)
                locations = self._locations(following, following_token, frame, roles, scene, scenes, scene_share)
                fetch = following == ("PickupObject", (roles.obj,))
                if frame.source and fetch and (source_every_fetch or following not in history):
                    locations = self._with_source(locations, frame.source)
                for loc, q in locations[:n]:
                    out.append(Proposal((GOTO, (loc,)), p * q, token))
            else:
                subgoal = instantiate(token, roles)
                if subgoal is not None:
                    out.append(Proposal(subgoal, p, token))
        return _merged(out)[:n]

    def _locations(self, following: Subgoal | None, token: str, frame: TaskFrame, roles: Roles,
                   scene: str | None, scenes: Sequence[tuple[str, float]], share: float) -> list[tuple[str, float]]:
        pooled = self.location_distribution(following, token, frame, roles, scene)
        if scene is not None or not scenes:
            return pooled
        mixed: defaultdict[str, float] = defaultdict(float)
        for loc, q in pooled:
            mixed[loc] += (1 - share) * q
        for guess, weight in ((g, share * w) for g, w in scenes):
            for loc, q in self.location_distribution(following, token, frame, roles, guess):
                mixed[loc] += weight * q
        return sorted(mixed.items(), key=lambda kv: (-kv[1], kv[0]))

    def _with_source(self, locations: list[tuple[str, float]], source: str) -> list[tuple[str, float]]:
        """Mix the named source in with its train hit rate: P = r [loc = source] + (1 - r) P_prior."""
        hits, misses = self.source_hits[True], self.source_hits[False]
        rate = hits / (hits + misses) if hits + misses else 0.0
        mixed = {loc: (1 - rate) * q for loc, q in locations}
        mixed[source] = mixed.get(source, 0.0) + rate
        return sorted(mixed.items(), key=lambda kv: (-kv[1], kv[0]))

    def _following(self, frame: TaskFrame, tokens: tuple[str, ...], roles: Roles) -> tuple[Subgoal | None, str]:
        """The interaction the navigation is for: the likeliest non-navigation token that follows."""
        for _ in range(MAX_LOOKAHEAD):
            token = self.token_distribution(frame, tokens)[0][0]
            if token == END:
                return None, END
            if not token.startswith(GOTO):
                return instantiate(token, roles), token
            tokens = (*tokens, token)
        return None, END


def _merged(proposals: Sequence[Proposal]) -> list[Proposal]:
    """One proposal per subgoal, best first, its probability the sum over the tokens that name it
    ("PutObject K R" and "PutObject K sinkbasin" are one subgoal when the receptacle is the sink),
    its token the likeliest one's."""
    best: dict[Subgoal | None, Proposal] = {}
    total: defaultdict[Subgoal | None, float] = defaultdict(float)
    for pr in sorted(proposals, key=lambda pr: -pr.probability):
        best.setdefault(pr.subgoal, pr)
        total[pr.subgoal] += pr.probability
    return sorted((replace(pr, probability=total[sub]) for sub, pr in best.items()), key=lambda pr: -pr.probability)


def fetch_location(plan: Sequence[Subgoal], obj: str | None) -> str | None:
    """The target of the navigation right before the object is first picked up."""
    for i, (action, args) in enumerate(plan):
        if action == "PickupObject" and args and args[0] == obj:
            return next((plan[j][1][0] for j in range(i - 1, -1, -1) if plan[j][0] == GOTO and plan[j][1]), None)
    return None
