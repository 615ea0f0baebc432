"""Command-line pieces every command of the project shares (omni-hil, omni-emulator,
omni-bridge): argument types and the config options."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Callable


def positive_seconds(text: str) -> float:
    """argparse type: a finite number > 0 (seconds, or a rate)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return v


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides",
                   help="override one config field, e.g. --set loop.rate_hz=1000 (repeatable)")


def load(prog: str, args: argparse.Namespace, section: str | None = None):
    """The config of --config and --set, with the section a command needs; None after
    printing the one-line error (the caller exits 2)."""
    from omni_hil.config import ConfigError, load_config, parse_overrides

    try:
        cfg = load_config(args.config, parse_overrides(args.overrides))
        if section is not None:
            cfg.require(section)
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        return None
    return cfg


def serve(prog: str, run: Callable[[], int]) -> int:
    """Run a device side's loop; a bad login is exit 2, a transport that cannot open exit 1,
    each one line."""
    from omni_hil.runtime.security import SecurityError
    from omni_hil.runtime.transport import TransportError

    try:
        return run()
    except SecurityError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except TransportError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
