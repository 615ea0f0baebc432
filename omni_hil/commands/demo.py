"""``omni-hil demo``: its command line, its report (the table of the daemon's summary, its
timing) and its exit codes; the two processes are started by omni_hil.tools.demo."""

from __future__ import annotations

import argparse
import sys
from datetime import datetime
from pathlib import Path

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, add_config_args, positive_hz, positive_seconds

NAME = "demo"
HELP = "emulator and daemon as two real processes on loopback, in real time"
DESCRIPTION = (
    "omni-emulator and omni-hil run as two processes over Zenoh on loopback, in real time: the "
    "link, enable, --duration seconds running (a bar on a terminal), then the table of the "
    "daemon's summary with its timing. Writes DIR/summary.json, the daemon's log DIR/run-<time>.mcap, "
    "DIR/config.yaml and the two processes' output (emulator.log, daemon.log). Takes --duration "
    "(30 s) plus a few seconds to start; a run that faults ends there, exit 1.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    p.add_argument("--duration", type=positive_seconds, default=30.0, metavar="S", help="seconds enabled (default 30)")
    p.add_argument("--rate", type=positive_hz, metavar="HZ", help="loop rate (default: loop.rate_hz)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/demo-<time>)")
    p.add_argument("--foxglove", action="store_true", help="the daemon streams its channels live to Foxglove")
    p.add_argument("--plant-set", metavar="KEY=VALUE", action="append", dest="plant_overrides", help=(
        "an emulator.* field for the emulator process alone (repeatable): an arm the daemon's config does not know"))


def main(args: argparse.Namespace) -> int:
    from omni_hil.config import override_labels, parse_overrides
    from omni_hil.control.faults import Fault
    from omni_hil.control.metrics import format_table, format_timing
    from omni_hil.tools import demo

    rate = None if args.rate is None else {"loop.rate_hz": args.rate}
    cfg = cli_args.config(args, "emulator", rate, {"loop.rate_hz": f"--rate {args.rate:g}"} if rate else None)
    out = Path(args.out) if args.out else Path("out") / datetime.now().strftime("demo-%Y%m%d-%H%M%S")
    print(f"omni-hil demo: starting omni-emulator and omni-hil run on loopback (their output: {out}/emulator.log, "
          f"daemon.log)", flush=True)
    try:
        s = demo.run(cfg, args.duration, out, foxglove=args.foxglove,
                     plant_overrides=parse_overrides(args.plant_overrides),
                     plant_labels=override_labels(args.plant_overrides, "--plant-set"),
                     stop_on_fault=True, show_progress=True)
    except RuntimeError as exc:
        print(f"omni-hil demo: {exc} (logs in {out})", file=sys.stderr)
        return EXIT_FAIL
    print(f"omni-hil demo: emulator and daemon over Zenoh, {s['duration_s']:g} s running"
          + (" (fault times from the start of the run)" if s["faults"] else ""))
    print(format_table(demo.since_running(s)))
    print(format_timing(s))
    if any(f["reason"] == Fault.STALE_INPUT for f in s["faults"]):
        print(f"note: the largest gap between device samples was {s['max_sample_gap_ms']:.1f} ms, longer than "
              f"daemon.ride_through_s: see docs/timing.md, \"Timing on shared machines\"")
    print(f"wrote {out / 'summary.json'}")
    if s["faults"]:       # the run did not end as it should: say so in the exit code (README: exit codes)
        print(f"omni-hil demo: the run ended in FAULT ({s['faults'][-1]['reason']})", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK
