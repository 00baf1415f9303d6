"""A progress bar on stderr for long work: samples done / total, rate, time left."""

from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from typing import Iterator

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn, TextColumn,
                           TimeRemainingColumn)


class Reporter:
    """Told the total once it is known, then how many samples each finished piece held."""

    def __init__(self, bar: Progress | None = None):
        self._bar = bar
        self._task = bar.add_task("", total=None, rate="") if bar is not None else None
        self._lock = threading.Lock()   # process-pool callbacks arrive on another thread

    def set_total(self, total: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, total=total)

    def __call__(self, samples: int) -> None:
        if self._bar is None:
            return
        with self._lock:
            self._bar.advance(self._task, samples)
            speed = self._bar.tasks[0].speed
            self._bar.update(self._task, rate=f"{speed:,.0f} samples/s" if speed else "")


@contextmanager
def progress_bar(label: str, enabled: bool = True) -> Iterator[Reporter]:
    """A Reporter drawing on stderr; silent when disabled or stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        yield Reporter()
        return
    columns = (TextColumn(label), BarColumn(), MofNCompleteColumn(), TaskProgressColumn(),
               TextColumn("{task.fields[rate]}"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        yield Reporter(bar)
