"""What a build shows while it runs: a line when a phase starts and a bar named for what it counts,
readable in a terminal and in a log file alike (off a terminal a bar redraws every 30 s, no faster)."""

from __future__ import annotations

import sys
from typing import Any, TextIO


class BuildProgress:
    def __init__(self, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.enabled = enabled
        self.stream = stream or sys.stderr

    def phase(self, what: str) -> None:
        if self.enabled:
            print(f"ingest: {what}", file=self.stream, flush=True)

    def bar(self, total: int, desc: str, unit: str) -> Any:
        """A tqdm bar (a no-op one when disabled): use it as a context manager and `update(n)`."""
        from tqdm import tqdm

        tty = self.stream.isatty()
        return tqdm(total=total, desc=desc, unit=unit, file=self.stream, disable=not self.enabled,
                    leave=not tty, mininterval=0.5 if tty else 30.0, ascii=not tty, dynamic_ncols=tty)


QUIET = BuildProgress(enabled=False)
