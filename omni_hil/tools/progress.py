"""The tools' one progress bar (rich): transient, on stderr when stderr is a terminal,
nothing at all otherwise (a log or a pipe gets no bar, and stdout never does)."""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterator


def stderr_console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def on_terminal() -> bool:
    """stderr is a terminal (as rich sees it: FORCE_COLOR, TTY_INTERACTIVE honoured)."""
    return stderr_console().is_terminal


@contextlib.contextmanager
def bar(show: bool, total: int | None, what: str, console: Any = None) -> Iterator[Callable[..., None]]:
    """Yields update: update(done) sets the bar to `done`, update() advances it by one (a
    finished job); a no-op when not shown or stderr (``console``) is not a terminal. total
    None: a bar without an end."""
    console = console if console is not None else (stderr_console() if show else None)
    if not show or not console.is_terminal:
        yield lambda done=None: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    progress = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        TimeRemainingColumn(), transient=True, console=console)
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
