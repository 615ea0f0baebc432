"""Command-line pieces every command of the project shares (omni-hil, omni-emulator,
omni-bridge): argument types and the config options."""

from __future__ import annotations

import argparse
import math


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
