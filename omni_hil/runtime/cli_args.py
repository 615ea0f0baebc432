"""Command-line pieces every command of the project shares (omni-hil, omni-emulator,
omni-bridge): argument types, the config options, the config they name and the one way a
bad config ends a command (``config_error``)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Callable

EXIT_OK, EXIT_FAIL = 0, 1   # done; failed (a fault, a divergence, a refusal, no answer)
EXIT_USAGE = 2              # bad usage or a bad config


def _positive(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return v


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    return _positive(text, "a positive number of seconds")


def positive_hz(text: str) -> float:
    """argparse type: a finite rate > 0, in Hz."""
    return _positive(text, "a positive rate in Hz")


def positive_mm(text: str) -> float:
    """argparse type: a finite length > 0, in mm."""
    return _positive(text, "a positive length in mm")


def positive_rad_s(text: str) -> float:
    """argparse type: a finite speed > 0, in rad/s."""
    return _positive(text, "a positive speed in rad/s")


def positive_int(text: str) -> int:
    """argparse type: a whole number ≥ 1 (a count of processes, of runs)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return v


def add_version_arg(p: argparse.ArgumentParser) -> None:
    """--version: the program's name and omni_hil.__version__, the one version of all three."""
    from omni_hil import __version__

    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE|NAME",
                   help="YAML config: a file, or the name of a shipped config (default, real-omni, 1khz, ...; "
                        "default: default)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides",
                   help="override one config field, e.g. --set loop.rate_hz=1000 (repeatable)")


def config(args: argparse.Namespace, section: str | None = None, extra: dict[str, Any] | None = None,
           extra_labels: dict[str, str] | None = None):
    """The config of --config and --set, then ``extra`` (a command's own options, e.g. demo's
    --rate), with the section a command needs. Raises ConfigError; an error a --set made
    names that --set, not the file (``extra_labels``: how each extra key was given, e.g.
    {"loop.rate_hz": "--rate 333"})."""
    from omni_hil.config import load_config, override_labels, parse_overrides

    labels = {**override_labels(args.overrides), **(extra_labels or {})}
    cfg = load_config(args.config, {**parse_overrides(args.overrides), **(extra or {})}, labels)
    if section is not None:
        cfg.require(section)
    return cfg


def config_error(prog: str, exc: Exception) -> int:
    """Every command's answer to a bad config (omni-hil, omni-emulator, omni-bridge): one
    line on stderr, and the exit code, 2."""
    print(f"{prog}: config error: {exc}", file=sys.stderr)
    return EXIT_USAGE


def load(prog: str, args: argparse.Namespace, section: str | None = None):
    """``config``; None after ``config_error`` (the caller exits 2)."""
    from omni_hil.config import ConfigError

    try:
        return config(args, section)
    except ConfigError as exc:
        config_error(prog, exc)
        return None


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
