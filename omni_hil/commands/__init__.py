"""The omni-hil subcommands, one module each, and the one registry of them (``COMMANDS``).

A command's module owns its command line: ``NAME``, ``HELP`` (its line in ``omni-hil
--help``), ``DESCRIPTION`` (its own ``--help``), ``add_arguments(parser)`` and
``main(args) -> exit code``, with its messages and its report; the work itself is in
omni_hil.tools. A module imports its tool inside ``main``, so that building the parser
(``omni-hil --help``, every command's start) imports none of them.

Adding a command: one module here and its line in ``COMMANDS`` (with the import above it:
static, as tests/test_layers.py reads every import). A module whose name starts with ``_``
is not a command (``_common``: what several share); every other module must be in
``COMMANDS`` (tests/test_docs.py fails on one that is not)."""

from __future__ import annotations

import argparse
from typing import Protocol

from omni_hil.commands import (analyze, bench, check_config, compare, conformance, ctl, demo, excite, identify,
                               replay, robustness, router, run, sim, twin)


class Command(Protocol):
    NAME: str
    HELP: str
    DESCRIPTION: str

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def main(self, args: argparse.Namespace) -> int: ...


# The registry: every command once, in the order of omni-hil --help's list.
COMMANDS: tuple[Command, ...] = (
    sim,
    run,
    ctl,
    demo,
    replay,
    analyze,
    compare,
    robustness,
    excite,
    identify,
    twin,
    bench,
    router,
    check_config,
    conformance,
)


def by_name(name: str) -> Command:
    """The registered command called ``name`` (``check-config``: the module check_config)."""
    return next(c for c in COMMANDS if c.NAME == name)
