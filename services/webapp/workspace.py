"""What the web app reads from the datasets' folder, read once and kept: the scans' navigation graphs
(and their drawings by floor) and, for trajectories files, the splits' instructions by instr_id."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from kg_schema.splits import vln_split
from services.agent.environments.mp3d_graph import Mp3dWorld, NavEpisode
from services.agent.nav_split import read_episodes
from services.webapp.scans import ScanView


class Workspace:
    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self.world = Mp3dWorld(self.data_dir)
        self._splits: dict[tuple[str, str], dict[str, NavEpisode]] = {}
        self._scans: dict[str, ScanView] = {}
        self._lock = threading.Lock()   # routes that read files run in the threadpool

    def split_episodes(self, dataset: str, split: str) -> dict[str, NavEpisode]:
        key = (dataset, vln_split(split))
        with self._lock:
            found = self._splits.get(key)
        if found is None:
            episodes, _ = read_episodes(self.data_dir, dataset, split)
            found = {ep.instr_id: ep for ep in episodes}
            with self._lock:
                self._splits[key] = found
        return found

    def scan(self, scan: str, draw: Callable[[Mp3dWorld, str], ScanView]) -> ScanView:
        with self._lock:
            found = self._scans.get(scan)
        if found is None:
            found = draw(self.world, scan)
            with self._lock:
                self._scans[scan] = found
        return found
