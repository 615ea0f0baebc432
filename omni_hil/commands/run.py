"""``omni-hil run``: the daemon's command line and its exit codes; the daemon itself is
omni_hil.daemon.runner (its start and exit lines too)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, add_config_args, positive_seconds

NAME = "run"
HELP = "the controller daemon: serve the device over Zenoh until SIGTERM"
DESCRIPTION = (
    "The controller daemon: serves the device side (omni-emulator or omni-bridge) over Zenoh until "
    "SIGTERM or Ctrl-C (or --duration). It starts IDLE: nothing moves before `omni-hil ctl enable`. "
    "One line on stderr at start (config, device, rate, endpoints, recording) and one at exit "
    "(states, cycles, faults, what it wrote); exit 1 if its --duration ended and no device answered (a signal still exits 0). "
    "With --out DIR it records DIR/run-<time>.mcap and writes DIR/summary.json at exit.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    p.add_argument("--out", metavar="DIR", help=(
        "record: the log DIR/run-<time>.mcap (with recording.enabled, the default) and DIR/summary.json at exit; "
        "without --out the daemon records nothing and writes no summary"))
    p.add_argument("--duration", type=positive_seconds, metavar="S", help="stop after S seconds (default: run until signalled)")
    p.add_argument("--foxglove", action="store_true", help="stream the recorded channels live to Foxglove (WebSocket, 127.0.0.1)")
    p.add_argument("--profile", action="store_true",
                   help="time each stage of every cycle, into summary.json's profile (docs/timing.md)")


def main(args: argparse.Namespace) -> int:
    from omni_hil.daemon.runner import Daemon, run
    from omni_hil.runtime.transport import TransportError

    cfg = cli_args.config(args)
    try:
        d = Daemon(cfg, Path(args.out) if args.out else None, live=args.foxglove)
        if args.profile:
            from omni_hil.daemon.profile import instrument

            d.profile = instrument(d)
        return run(d, args.duration, args.config or "default")
    except TransportError as exc:
        print(f"omni-hil run: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except OSError as exc:
        print(f"omni-hil run: cannot record to {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAIL
