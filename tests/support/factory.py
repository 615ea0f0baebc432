"""The shape of the project's factory fixtures: ``make(...)`` builds a harness, and every
one it built is closed at teardown. A fixture yields from ``closing_factory(build)``."""

from __future__ import annotations

from typing import Callable, Iterator, TypeVar

T = TypeVar("T")


def closing_factory(build: Callable[..., T]) -> Iterator[Callable[..., T]]:
    """Yield make(*args, **kw) -> build(*args, **kw); then close what it made, in order."""
    made: list = []

    def make(*args, **kw) -> T:
        obj = build(*args, **kw)
        made.append(obj)
        return obj

    yield make
    for obj in made:
        obj.close()
