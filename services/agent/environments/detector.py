"""A seeded stand-in for an object detector over REVERIE's box annotations.

The annotated boxes are oracle observations, and REVERIE's success test reads the same boxes, so an
agent that reads them sees exactly what decides success. `DetectorNoise` makes the observation a
detector's: each annotated object at a viewpoint is missed with probability `miss`, or, with
probability `swap`, named as a confusable object: another name annotated somewhere in the same house
(the objects a detector trained on such houses confuses it with), drawn uniformly. The draws are fixed
per (seed, scan, viewpoint, object), so a viewpoint looks the same on every visit, and independent
across viewpoints, as a detector's errors are per view. Scoring never goes through it.

The defaults, 30% missed and 10% swapped, are a mid-range detector on small indoor objects at the
distances of these panoramas; docs/navigation.md, "Observations", says why and how they are measured.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

from services.agent.environments.mp3d_graph import Detector, Mp3dWorld, ViewObject


class ObservationKind(StrEnum):
    ORACLE = "oracle"        # the annotated boxes themselves
    DETECTOR = "detector"    # through DetectorNoise


@dataclass(frozen=True)
class DetectorNoise:
    miss: float = 0.3
    swap: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.miss <= 1.0 and 0.0 <= self.swap <= 1.0 and self.miss + self.swap <= 1.0):
            raise ValueError(f"need 0 <= miss, swap and miss + swap <= 1, got miss {self.miss}, swap {self.swap}")

    def for_world(self, world: Mp3dWorld) -> Detector:
        """The environment's detector over a world's annotations (its houses' names for the swaps)."""
        return lambda scan, viewpoint, objects: self.observe(scan, viewpoint, objects,
                                                              lambda: world.house_names(scan))

    def observe(self, scan: str, viewpoint: str, objects: Sequence[ViewObject],
                house_names: Callable[[], Sequence[str]]) -> tuple[ViewObject, ...]:
        """What the detector reports of the annotated `objects` at a viewpoint; `house_names` gives
        the names annotated in the scan (asked only when a swap needs them)."""
        out = []
        for obj in objects:
            rng = random.Random(f"{self.seed}:{scan}:{viewpoint}:{obj.obj_id}")
            u = rng.random()
            if u < self.miss:
                continue
            if u < self.miss + self.swap:
                others = [n for n in house_names() if n != obj.name]
                if others:
                    obj = replace(obj, name=rng.choice(others))
            out.append(obj)
        return tuple(sorted(out, key=lambda o: (o.name, o.obj_id)))


@dataclass
class ObjectDropout:
    """A training augmentation, not an observation model: every time a viewpoint is observed, each
    annotated object is left out with probability `rate`, drawn afresh (seeded once per run). The same
    viewpoint then looks different from one visit to the next, so the object names around it stop
    working as a fingerprint of the house, and the model leans on what the instruction says instead."""

    rate: float
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.rate < 1.0:
            raise ValueError(f"object dropout must be in [0, 1), got {self.rate}")
        self._rng = random.Random(f"dropout:{self.seed}")

    def __call__(self, scan: str, viewpoint: str, objects: Sequence[ViewObject]) -> tuple[ViewObject, ...]:
        return tuple(o for o in objects if self._rng.random() >= self.rate)
