"""A progress bar on stderr for long work: samples done / total, rate, time left."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn


class _Quiet:
    def __call__(self, n: int) -> None:
        return None


@contextmanager
def progress_bar(total: int, label: str, enabled: bool = True) -> Iterator:
    """Yield a callable advance(n_samples). Silent when disabled or stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty() or total <= 0:
        yield _Quiet()
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("samples"), TaskProgressColumn(),
               TextColumn("{task.fields[rate]}"), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(label, total=total, rate="")

        def advance(n: int) -> None:
            bar.advance(task, n)
            speed = bar.tasks[0].speed
            bar.update(task, rate=f"{speed:,.0f}/s" if speed else "")

        yield advance
