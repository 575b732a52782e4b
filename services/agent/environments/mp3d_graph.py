"""The Matterport3D navigation graphs as an environment: R2R and REVERIE episodes, moves between
viewpoints, text-and-number observations, and the benchmarks' own metrics.

This is the connectivity graph of the Matterport3D Simulator without its images: the agent moves
from viewpoint to navigable viewpoint (the simulator's panoramic action space) and sees, for each
neighbour, its direction and distance and the names of the objects annotated in that direction.

- Graph (`mp3d/connectivity/<scan>_connectivity.json`): i -> j navigable when `unobstructed[j]` and
  `included[j]` (and i itself is included); position `(pose[3], pose[7], pose[11])` (metres, z up);
  heading to a neighbour `atan2(dx, dy)` (0 along +y, clockwise), elevation `atan2(dz, hypot(dx, dy))`;
  edge length the 3-D distance. Shortest paths by distance with networkx (Dijkstra).
- Objects (`reverie/BBox/<scan>_<viewpoint>.json`): `{vp: {objId: {name, visible_pos, bbox2d}}}`, the
  objects within 3 m annotated in each of the 36 discrete views (view index = row x 12 + heading step,
  30 degree steps, row 0 = -30 degrees elevation). These are oracle annotations, not detections.
- Episode: starts at `path[0]` with the record's `heading`; an action is a move to a navigable
  neighbour or STOP; at most `max_moves` moves (15 by default), walking back included.
- Observation (`NavObservation`): per neighbour its heading relative to the agent's, its elevation
  and distance, whether the agent has been there, and the object names seen in that direction; plus
  every object name around. Never a viewpoint id, an object id, the goal or the gold path.

The loaders are lazy and cached per scan (graphs, shortest-path distances) and per viewpoint (objects).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import networkx as nx

from kg_schema.errors import BadInput
from kg_schema.viewpoint_objects import BBOX_DIR, VIEWS_PER_ROW, ViewObject, bbox_file, read_objects
from services.agent import metrics

ENVIRONMENT_NAME = "mp3d-navigation-graph (Matterport3D connectivity + REVERIE object boxes, no images)"
HEADING_STEP = math.radians(30)           # the simulator's discrete heading increment
DEFAULT_MAX_MOVES = 15


class UnknownScan(BadInput):
    """No connectivity file for the scan."""


class MissingViewpoint(BadInput):
    """A viewpoint is not an included node of its scan's graph."""


def wrap_angle(a: float) -> float:
    """An angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def heading_step(heading: float) -> int:
    """The discrete heading index (0-11) nearest to an absolute heading."""
    return round((heading % (2 * math.pi)) / HEADING_STEP) % VIEWS_PER_ROW


# --- the graph of one scan ---

class ScanGraph:
    """One scan's navigation graph: positions, navigable edges, shortest-path distances (cached)."""

    def __init__(self, scan: str, positions: dict[str, tuple[float, float, float]], graph: nx.Graph,
                 file: str = "") -> None:
        self.scan = scan
        self.positions = positions
        self.graph = graph
        self.file = file
        self._dist: dict[str, dict[str, float]] = {}

    def __contains__(self, viewpoint: object) -> bool:
        return viewpoint in self.positions

    def require(self, viewpoint: str) -> None:
        if viewpoint not in self.positions:
            raise MissingViewpoint(f"{self.file or self.scan}: viewpoint {viewpoint} is not an included "
                                   f"viewpoint of scan {self.scan}")

    def neighbours(self, viewpoint: str) -> list[str]:
        self.require(viewpoint)
        return sorted(self.graph.neighbors(viewpoint))

    def edge_length(self, a: str, b: str) -> float:
        return float(self.graph.edges[a, b]["weight"])

    def heading(self, a: str, b: str) -> float:
        (xa, ya, _), (xb, yb, _) = self.positions[a], self.positions[b]
        return math.atan2(xb - xa, yb - ya)

    def elevation(self, a: str, b: str) -> float:
        (xa, ya, za), (xb, yb, zb) = self.positions[a], self.positions[b]
        return math.atan2(zb - za, math.hypot(xb - xa, yb - ya))

    def distances_to(self, target: str) -> dict[str, float]:
        """Shortest-path distance of every reachable viewpoint to `target` (cached; the graph is undirected)."""
        self.require(target)
        found = self._dist.get(target)
        if found is None:
            found = nx.single_source_dijkstra_path_length(self.graph, target, weight="weight")
            self._dist[target] = found
        return found

    def distance(self, a: str, b: str) -> float:
        """Shortest-path length in metres; inf when b cannot be reached from a."""
        self.require(a)
        return float(self.distances_to(b).get(a, math.inf))

    def closer(self, there: str, here: str, goal: str) -> bool:
        """Whether `there` is nearer `goal` than `here` by shortest path: what "a move brought the agent
        closer" means for the backtracking audit and the ORACLE R."""
        return self.distance(there, goal) < self.distance(here, goal)

    def shortest_path(self, a: str, b: str) -> list[str]:
        self.require(a)
        self.require(b)
        return list(nx.dijkstra_path(self.graph, a, b, weight="weight"))


def read_scan_graph(file: Path, scan: str) -> ScanGraph:
    """Parse a connectivity file (see the module docstring for the rules)."""
    try:
        entries = json.loads(Path(file).read_text())
    except FileNotFoundError as exc:
        raise UnknownScan(f"unknown scan {scan}: no {file}") from exc
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{file} is not a readable connectivity file: {exc}") from exc
    if not isinstance(entries, list):
        raise BadInput(f"{file} does not hold a list of viewpoints")
    ids = [e.get("image_id") for e in entries]
    positions: dict[str, tuple[float, float, float]] = {}
    for e in entries:
        if e.get("included"):
            pose = e["pose"]
            positions[e["image_id"]] = (float(pose[3]), float(pose[7]), float(pose[11]))
    graph = nx.Graph()
    graph.add_nodes_from(positions)
    for i, e in enumerate(entries):
        a = ids[i]
        if a not in positions:
            continue
        for j, free in enumerate(e.get("unobstructed", [])):
            b = ids[j] if j < len(ids) else None
            if free and b in positions and b != a and entries[j].get("included"):
                graph.add_edge(a, b, weight=math.dist(positions[a], positions[b]))
    return ScanGraph(scan, positions, graph, str(file))


# --- objects annotated around a viewpoint ---

class Mp3dWorld:
    """The data of all scans under `data_dir`, loaded lazily and cached."""

    def __init__(self, data_dir: Path, object_cache: int = 20_000) -> None:
        self.data_dir = Path(data_dir)
        self.connectivity_dir = self.data_dir / "mp3d" / "connectivity"
        self.bbox_dir = self.data_dir / BBOX_DIR
        self._graphs: dict[str, ScanGraph] = {}
        self._objects = lru_cache(maxsize=object_cache)(self._load_objects)
        self._house_names: dict[str, tuple[str, ...]] = {}

    def graph(self, scan: str) -> ScanGraph:
        found = self._graphs.get(scan)
        if found is None:
            if not scan or "/" in scan or scan.startswith("."):
                raise UnknownScan(f"unknown scan {scan!r}")
            found = read_scan_graph(self.connectivity_dir / f"{scan}_connectivity.json", scan)
            self._graphs[scan] = found
        return found

    def objects(self, scan: str, viewpoint: str) -> tuple[ViewObject, ...]:
        return self._objects(scan, viewpoint)

    def _load_objects(self, scan: str, viewpoint: str) -> tuple[ViewObject, ...]:
        return read_objects(bbox_file(self.bbox_dir, scan, viewpoint), viewpoint)

    def house_names(self, scan: str) -> tuple[str, ...]:
        """Every object name annotated at any viewpoint of the scan, sorted."""
        found = self._house_names.get(scan)
        if found is None:
            graph = self.graph(scan)
            found = tuple(sorted({o.name for vp in graph.positions for o in self.objects(scan, vp)}))
            self._house_names[scan] = found
        return found

    def target_visible(self, scan: str, viewpoint: str, obj_id: str) -> bool:
        """REVERIE's success test: the object has a non-empty `visible_pos` in the viewpoint's BBox file."""
        return any(o.obj_id == str(obj_id) for o in self.objects(scan, viewpoint))


# (scan, viewpoint, the annotated objects) -> the objects the agent is shown there
Detector = Callable[[str, str, tuple[ViewObject, ...]], tuple[ViewObject, ...]]


# --- episodes, observations ---

@dataclass(frozen=True)
class NavEpisode:
    """One instruction of R2R or REVERIE, as the benchmark scores it."""

    dataset: str                # "r2r" | "reverie"
    instr_id: str               # R2R `<path_id>_<i>`, REVERIE `<id>_<i>`
    scan: str
    path: tuple[str, ...]       # the gold path: path[0] the start, path[-1] the goal
    heading: float
    instruction: str
    obj_id: str | None = None   # REVERIE's target object
    file: str = ""


@dataclass(frozen=True)
class NavCandidate:
    index: int                  # what `move` takes
    heading: float              # radians relative to the agent's heading, (-pi, pi], > 0 to the right
    elevation: float            # radians, > 0 up
    distance: float             # metres
    visited: bool               # the agent has already been there in this episode
    objects: tuple[str, ...]    # object names seen in that direction

    def text(self) -> str:
        objs = ", ".join(self.objects) if self.objects else "nothing annotated"
        return (f"[{self.index}] {math.degrees(self.heading):+.0f} deg, elevation "
                f"{math.degrees(self.elevation):+.0f} deg, {self.distance:.1f} m"
                f"{', visited' if self.visited else ''}: {objs}")


@dataclass(frozen=True)
class NavObservation:
    candidates: tuple[NavCandidate, ...]
    around: tuple[str, ...]     # every object name seen from here, sorted, unique
    moves: int                  # moves made so far
    moves_left: int
    back: int | None = None     # the candidate leading to the viewpoint the agent just came from (None at the start)

    def text(self) -> str:
        lines = [f"objects around: {', '.join(self.around) if self.around else 'none annotated'}",
                 f"moves made: {self.moves}, left: {self.moves_left}", "navigable directions:"]
        lines += [c.text() for c in self.candidates]
        return "\n".join(lines)


@dataclass
class _State:
    episode: NavEpisode
    graph: ScanGraph
    trajectory: list[str]
    heading: float
    stopped: bool = False
    neighbours: list[str] = field(default_factory=list)
    walked_back: int = 0             # moves spent walking back after backtracks (all counted in TL)


class Mp3dGraphEnvironment:
    """mp3d-navigation-graph: one episode at a time (`reset`, `move`/`walk_back`/`stop`, `measure`)."""

    name = ENVIRONMENT_NAME

    def __init__(self, world: Mp3dWorld, max_moves: int = DEFAULT_MAX_MOVES, walk_back_in_budget: bool = True,
                 detector: Detector | None = None) -> None:
        """`walk_back_in_budget` False: the moves of a walk back count in TL (the benchmarks' rule: every
        walked edge is trajectory length) but not in the `max_moves` budget, which then limits the
        agent's own decisions only (the budget is this project's setting, not a benchmark rule)."""
        if max_moves < 0:
            raise ValueError(f"max_moves must be >= 0, got {max_moves}")
        self.world = world
        self.max_moves = max_moves
        self.walk_back_in_budget = walk_back_in_budget
        # What the agent sees of the annotated objects (services.agent.environments.detector); None:
        # the annotations themselves (oracle). Scoring always reads the annotations.
        self.detector = detector
        self._state: _State | None = None

    def check(self, episode: NavEpisode) -> ScanGraph:
        """The episode's graph; BadInput (naming the file and record) when it cannot be run or scored."""
        where = f"{episode.file}: {episode.instr_id}"
        try:
            graph = self.world.graph(episode.scan)
            for vp in episode.path:
                graph.require(vp)
        except BadInput as exc:
            raise BadInput(f"{where}: {exc}") from exc
        if not math.isfinite(graph.distance(episode.path[0], episode.path[-1])):
            raise BadInput(f"{where}: the goal cannot be reached from the start in scan {episode.scan}")
        return graph

    def reset(self, episode: NavEpisode) -> NavObservation:
        graph = self.check(episode)
        self._state = _State(episode, graph, [episode.path[0]], float(episode.heading))
        return self.observation()

    # --- what the agent may know ---

    @property
    def state(self) -> _State:
        if self._state is None:
            raise RuntimeError("reset(episode) first")
        return self._state

    @property
    def moves(self) -> int:
        return len(self.state.trajectory) - 1

    @property
    def budget_used(self) -> int:
        """The moves the budget counts: all of them, or without the walks back."""
        return self.moves if self.walk_back_in_budget else self.moves - self.state.walked_back

    @property
    def moves_left(self) -> int:
        return max(0, self.max_moves - self.budget_used)

    @property
    def done(self) -> bool:
        return self.state.stopped or self.moves_left == 0

    @property
    def position(self) -> int:
        """Index of the current position in the agent's own trajectory (where a walk back returns to)."""
        return len(self.state.trajectory) - 1

    def observation(self) -> NavObservation:
        st = self.state
        here = st.trajectory[-1]
        st.neighbours = st.graph.neighbours(here)
        objects = self.world.objects(st.episode.scan, here)
        if self.detector is not None:
            objects = self.detector(st.episode.scan, here, objects)
        visited = set(st.trajectory)
        candidates = []
        for i, vp in enumerate(st.neighbours):
            absolute = st.graph.heading(here, vp)
            step = heading_step(absolute)
            names = tuple(sorted({o.name for o in objects if step in o.headings}))
            candidates.append(NavCandidate(
                index=i, heading=wrap_angle(absolute - st.heading), elevation=st.graph.elevation(here, vp),
                distance=st.graph.edge_length(here, vp), visited=vp in visited, objects=names))
        came_from = st.trajectory[-2] if len(st.trajectory) > 1 else None
        back = st.neighbours.index(came_from) if came_from in st.neighbours else None
        return NavObservation(tuple(candidates), tuple(sorted({o.name for o in objects})), self.budget_used,
                              self.moves_left, back)

    # --- actions ---

    def move(self, index: int, keep_heading: bool = False) -> NavObservation:
        """Move to candidate `index` of the last observation. The agent then faces the direction it
        moved in, or keeps its heading (`keep_heading`, as the simulator's forward action does)."""
        st = self.state
        if st.stopped:
            raise RuntimeError("the episode has stopped")
        if self.moves_left == 0:
            raise RuntimeError(f"no moves left (budget {self.max_moves})")
        if not 0 <= index < len(st.neighbours):
            raise ValueError(f"no candidate {index}: {len(st.neighbours)} navigable neighbours")
        here, there = st.trajectory[-1], st.neighbours[index]
        if not keep_heading:
            st.heading = st.graph.heading(here, there)
        st.trajectory.append(there)
        return self.observation()

    def turn(self, delta: float) -> None:
        self.state.heading = (self.state.heading + delta) % (2 * math.pi)

    def walk_back(self, position: int) -> int:
        """Walk back along the agent's own trajectory to trajectory[position], edge by edge (every
        step is a move: it counts in TL, and in the budget unless `walk_back_in_budget` is off).
        Returns the moves made; stops early when the budget ends."""
        st = self.state
        if not 0 <= position < len(st.trajectory):
            raise ValueError(f"position {position} is not on the trajectory")
        return self.retrace(st.trajectory[position:-1][::-1])  # the viewpoints to revisit, most recent first

    def retrace(self, route: Sequence[str], past_budget: bool = False) -> int:
        """Walk back through `route` (viewpoints the agent came through, most recent first, each a
        neighbour of the one before): moves of a walk back, counted as `walk_back` counts them.
        `past_budget`: go on once the budget is spent when walking back is not in it (the rewind at
        the budget's end); otherwise a walk back never starts or goes on with no moves left."""
        st = self.state
        made = 0
        free = past_budget and not self.walk_back_in_budget
        for vp in route:
            if self.moves_left == 0 and not free:
                break
            if vp not in st.graph.neighbours(st.trajectory[-1]):
                raise ValueError(f"{vp} is not a neighbour of {st.trajectory[-1]}: not a walk back")
            st.heading = st.graph.heading(st.trajectory[-1], vp)
            st.trajectory.append(vp)
            st.walked_back += 1
            made += 1
        self.observation()
        return made

    @property
    def heading(self) -> float:
        """The direction the agent faces (radians; its own state, as the simulator reports it)."""
        return self.state.heading

    def stop(self) -> None:
        self.state.stopped = True

    # --- scoring (the environment knows the goal; the agent never sees this) ---

    def measure(self) -> dict[str, Any]:
        st = self.state
        return score_trajectory(self.world, st.episode, st.graph, st.trajectory)

    @property
    def trajectory(self) -> list[str]:
        """The viewpoints visited, start included (for scoring and result files; not an observation)."""
        return list(self.state.trajectory)


def score_trajectory(world: Mp3dWorld, episode: NavEpisode, graph: ScanGraph,
                     trajectory: Sequence[str]) -> dict[str, Any]:
    """TL, NE, SR, SPL, OSR of one trajectory by the benchmark's rules (services.agent.metrics)."""
    goal = episode.path[-1]
    tl = metrics.trajectory_length(graph.edge_length(a, b) for a, b in itertools.pairwise(trajectory))
    shortest = graph.distance(episode.path[0], goal)
    to_goal = graph.distances_to(goal)
    distances = [to_goal.get(vp, math.inf) for vp in trajectory]
    if episode.dataset == "reverie":
        if episode.obj_id is None:
            raise BadInput(f"{episode.file}: {episode.instr_id}: REVERIE episode without objId")
        visible = [world.target_visible(episode.scan, vp, episode.obj_id) for vp in trajectory]
        out = metrics.reverie_episode(tl, shortest, distances[-1], visible[-1], any(visible))
    else:
        out = metrics.r2r_episode(tl, shortest, distances)
    return {"instr_id": episode.instr_id, **out, "moves": len(trajectory) - 1}
