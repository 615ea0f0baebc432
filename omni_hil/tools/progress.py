"""The tools' one progress bar (rich): transient, on stderr's terminal, nothing when off
or when stderr is no terminal (rich's default console is stdout: a bar drawn there left a
blank line at the head of a command's output piped to a file)."""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator


@contextlib.contextmanager
def bar(show: bool, total: int | None, what: str) -> Iterator[Callable[..., None]]:
    """Yields update: update(done) sets the bar to `done`, update() advances it by one (a
    finished job); a no-op when not shown. total None: a bar without an end."""
    if not show or not sys.stderr.isatty():
        yield lambda done=None: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    progress = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        TimeRemainingColumn(), console=Console(stderr=True), transient=True)
    task = progress.add_task(what, total=total)
    progress.start()

    def update(done: int | None = None) -> None:
        if done is None:
            progress.advance(task)
        else:
            progress.update(task, completed=done)
    try:
        yield update
    finally:
        progress.stop()
