"""Sanity baselines on the Matterport3D graph, as Matterport3DSimulator's tasks/R2R/agent.py defines them.

- shortest: the shortest path from path[0] to path[-1] (uses the goal: an upper bound; SR must be 1).
- stop: stays at the start.
- random (the simulator's RandomAgent): a random number k of right turns, k uniform in 0..11 (30
  degrees each), then up to 5 "forward" steps, then stop; within the simulator's 30-action episode.
  "Forward" on the graph is MatterSim's `navigableLocations[1]`: among the neighbours inside the
  camera's horizontal field of view, the one nearest the view centre. As MatterSim's
  `populateNavigable` does, a neighbour is in view when the angle between the camera heading and the
  horizontal direction to it is at most vfov x width / height / 2 = 60 x 640 / 480 / 2 = 40 degrees
  (the R2R camera: 640 x 480, VFOV 60), and the nearest is the smallest sqrt(rel_heading^2 +
  rel_elevation^2) (its ViewpointPtrComp; the camera is level). With no neighbour in view the agent
  turns right 30 degrees and tries again (that turn does not count as a forward step). Moving keeps the
  camera heading, as MatterSim's makeAction does. Seeded per (seed, instr_id).
"""

from __future__ import annotations

import math
import random
from typing import Any

from services.agent.environments.mp3d_graph import HEADING_STEP, Mp3dGraphEnvironment, NavEpisode

HALF_HFOV = math.radians(60.0 * 640 / 480 / 2)   # 40 degrees
RANDOM_FORWARD_STEPS = 5
SIMULATOR_ACTIONS = 30                           # RandomAgent's `for t in range(30)`


def run_shortest(env: Mp3dGraphEnvironment, episode: NavEpisode) -> dict[str, Any]:
    env.reset(episode)
    graph = env.state.graph
    for vp in graph.shortest_path(episode.path[0], episode.path[-1])[1:]:
        if env.moves_left == 0:
            break
        env.move(graph.neighbours(env.state.trajectory[-1]).index(vp))
    env.stop()
    return env.measure()


def run_stop(env: Mp3dGraphEnvironment, episode: NavEpisode) -> dict[str, Any]:
    env.reset(episode)
    env.stop()
    return env.measure()


def forward_candidate(env: Mp3dGraphEnvironment) -> int | None:
    """MatterSim's navigableLocations[1] on the graph: see the module docstring."""
    in_view = [c for c in env.observation().candidates if abs(c.heading) <= HALF_HFOV + 1e-9]
    if not in_view:
        return None
    return min(in_view, key=lambda c: (math.hypot(c.heading, c.elevation), c.index)).index


def run_random(env: Mp3dGraphEnvironment, episode: NavEpisode, seed: int = 0) -> dict[str, Any]:
    rng = random.Random(f"{seed}:{episode.instr_id}")
    env.reset(episode)
    counter = -rng.randrange(12)  # the simulator's random.sample(range(-11, 1)): k = 0..11 right turns
    for _ in range(SIMULATOR_ACTIONS):
        if counter >= RANDOM_FORWARD_STEPS:
            break
        if counter < 0:
            env.turn(HEADING_STEP)
            counter += 1
            continue
        index = forward_candidate(env)
        if index is None or env.moves_left == 0:
            env.turn(HEADING_STEP)  # turn right until something is ahead
            continue
        env.move(index, keep_heading=True)
        counter += 1
    env.stop()
    return env.measure()
