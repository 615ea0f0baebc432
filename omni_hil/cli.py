"""The ``omni-hil`` command. ``main(argv) -> exit code``; 2 for bad usage or a bad config."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from datetime import datetime
from pathlib import Path

from . import __version__
from .config import ConfigError, OmniConfig, load_config, parse_overrides

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return v


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides",
                   help="override one config field, e.g. --set loop.rate_hz=1000 (repeatable)")


def _load(args: argparse.Namespace) -> OmniConfig:
    return load_config(args.config, parse_overrides(args.overrides))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-hil", description="PHANToM Omni hardware-in-the-loop controller")
    parser.add_argument("--version", action="version", version=f"omni-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("sim", help="lock-step simulation of the paper's experiment in simulated time")
    _add_config_args(p)
    p.add_argument("--duration", type=_positive_seconds, default=130.0, metavar="S",
                   help="simulated seconds (default 130, the paper's run)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/sim-<time>)")

    p = sub.add_parser("check-config", help="validate a config file and print it as resolved")
    _add_config_args(p)
    return parser


def cmd_sim(args: argparse.Namespace) -> int:
    from . import sim
    from .summary import format_table

    cfg = _load(args)
    out = Path(args.out) if args.out else Path("out") / datetime.now().strftime("sim-%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"omni-hil sim: cannot create output directory {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.perf_counter()
    summary = sim.run(cfg, args.duration)
    wall = time.perf_counter() - t0
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"omni-hil sim: {args.config or 'default config'}, {summary['duration_s']:g} s simulated")
    print(format_table(summary))
    print(f"  {'speed':<24}  {summary['duration_s'] / wall:.1f}x real time ({wall:.2f} s wall)")
    print(f"wrote {path}")
    return EXIT_OK


def cmd_check_config(args: argparse.Namespace) -> int:
    import yaml

    cfg = _load(args)
    print(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), end="")
    return EXIT_OK


COMMANDS = {"sim": cmd_sim, "check-config": cmd_check_config}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except ConfigError as exc:
        print(f"omni-hil {args.command}: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
