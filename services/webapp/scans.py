"""A scan's navigation graph as the page draws it: viewpoints top-down (x, y) grouped into floors.

The connectivity files have no floor field, so floors come from heights, by this rule:
1. a viewpoint's floor level is its camera height minus the camera's height above the floor it stands
   on (`pose[11] - height`): cameras stood on tripods of different heights in one house;
2. the levels, sorted, are cut into bands wherever two neighbours are more than `BAND_GAP_M` apart;
3. a band holding at least `MIN_FLOOR_SHARE` of the viewpoints (and `MIN_FLOOR_VIEWPOINTS`) is a
   floor's band; the rest are stairs and landings between floors;
4. a floor band starting less than `STOREY_M` above the lowest band of the storey below joins it (a
   sunken room, a split level, a ramp); else it starts a storey;
5. every viewpoint belongs to the storey whose bands' levels are nearest its own (stairs to the
   nearer floor); a scan without any floor band is one storey.
Storeys are numbered from the lowest, 0.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, Field

from services.agent.environments.mp3d_graph import Mp3dWorld, UnknownScan

BAND_GAP_M = 0.25
MIN_FLOOR_SHARE = 0.05
MIN_FLOOR_VIEWPOINTS = 3
STOREY_M = 1.5


class Viewpoint(BaseModel):
    id: str
    x: float = Field(description="metres, east")
    y: float = Field(description="metres, north (heading 0)")
    z: float = Field(description="the camera's height, metres")
    level: float = Field(description="the floor under the camera, metres (z minus the camera's height above it)")
    floor: int = Field(description="the storey by the rule of docs/web.md, from 0 (lowest)")


class Floor(BaseModel):
    index: int
    level: float = Field(description="the lowest floor band's level, metres")
    viewpoints: int


class ScanView(BaseModel):
    scan: str
    viewpoints: list[Viewpoint] = Field(description="the scan's included viewpoints")
    edges: list[tuple[int, int]] = Field(description="navigable edges, as indices into viewpoints")
    floors: list[Floor] = Field(description="storeys, lowest first")


@dataclass(frozen=True)
class _Band:
    low: float
    high: float
    size: int


def _bands(levels: list[float]) -> list[_Band]:
    ordered = sorted(levels)
    bands: list[list[float]] = [[ordered[0]]]
    for a, b in itertools.pairwise(ordered):
        if b - a > BAND_GAP_M:
            bands.append([b])
        else:
            bands[-1].append(b)
    return [_Band(band[0], band[-1], len(band)) for band in bands]


def storeys(levels: list[float]) -> list[tuple[float, float]]:
    """The storeys of a scan's floor levels (the module docstring's rule): each as the (low, high)
    range of its floor bands' levels, lowest first."""
    if not levels:
        return []
    need = max(MIN_FLOOR_VIEWPOINTS, math.ceil(MIN_FLOOR_SHARE * len(levels)))
    floors = [b for b in _bands(levels) if b.size >= need]
    if not floors:
        return [(min(levels), max(levels))]
    out = [(floors[0].low, floors[0].high)]
    for band in floors[1:]:
        if band.low - out[-1][0] < STOREY_M:
            out[-1] = (out[-1][0], band.high)
        else:
            out.append((band.low, band.high))
    return out


def storey_of(level: float, ranges: list[tuple[float, float]]) -> int:
    def distance(r: tuple[float, float]) -> float:
        return max(r[0] - level, 0.0, level - r[1])
    return min(range(len(ranges)), key=lambda i: (distance(ranges[i]), i))


def _camera_heights(file: Path) -> dict[str, float]:
    """Each viewpoint's camera height above its floor (the connectivity files' `height`; 0 when absent)."""
    entries = json.loads(file.read_text())
    return {str(e["image_id"]): float(e.get("height") or 0.0) for e in entries if e.get("included")}


def scan_view(world: Mp3dWorld, scan: str) -> ScanView:
    graph = world.graph(scan)  # UnknownScan (a NotFound-like BadInput) for a scan without a file
    heights = _camera_heights(Path(graph.file))
    ids = sorted(graph.positions)
    levels = [graph.positions[v][2] - heights.get(v, 0.0) for v in ids]
    ranges = storeys(levels)
    floor_of = [storey_of(level, ranges) for level in levels]
    index = {v: i for i, v in enumerate(ids)}
    viewpoints = [Viewpoint(id=v, x=graph.positions[v][0], y=graph.positions[v][1], z=graph.positions[v][2],
                            level=round(levels[i], 3), floor=floor_of[i]) for i, v in enumerate(ids)]
    edges = sorted((min(index[a], index[b]), max(index[a], index[b])) for a, b in graph.graph.edges)
    floors = [Floor(index=i, level=round(low, 3), viewpoints=floor_of.count(i)) for i, (low, _) in enumerate(ranges)]
    return ScanView(scan=scan, viewpoints=viewpoints, edges=edges, floors=floors)


__all__ = ["ScanView", "UnknownScan", "scan_view", "storey_of", "storeys"]
