"""``omni-hil sim``: its command line and its report (the table, the stalls, the speed); the
lock-step simulation itself is omni_hil.tools.sim."""

from __future__ import annotations

import argparse
import json
import sys
import time

from omni_hil.commands._common import out_dir
from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_OK, EXIT_USAGE, add_config_args, positive_seconds

NAME = "sim"
HELP = "lock-step simulation of the paper's experiment in simulated time"
DESCRIPTION = (
    "The controller and the emulated Omni in one process, in lock-step simulated time: the paper's "
    "experiment, deterministic. Prints the run's table and writes DIR/summary.json and, with "
    "recording.enabled, the log DIR/sim.mcap. The paper's 130 s take a few seconds (about 80x real "
    "time at 100 Hz on a 2-core VM).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    p.add_argument("--duration", type=positive_seconds, default=130.0, metavar="S",
                   help="simulated seconds (default 130, the paper's run)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/sim-<time>)")
    p.add_argument("--foxglove", action="store_true", help="stream the recorded channels live to Foxglove (WebSocket, 127.0.0.1)")
    p.add_argument("--stall", type=stall_arg, action="append", default=[], metavar="AT:S",
                   help="stop the controller at AT s for S s, as an OS stall stops the daemon (the device "
                        "keeps its watchdog's rule); repeatable, e.g. --stall 7.3:0.1")


def stall_arg(text: str):
    """argparse type of --stall: AT:S, as omni_hil.tools.sim.parse_stall reads it."""
    from omni_hil.tools import sim

    try:
        return sim.parse_stall(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import format_table
    from omni_hil.tools import sim

    cfg = cli_args.config(args)
    out = out_dir(args.out, "sim")
    if out is None:
        return EXIT_USAGE
    recorder = None
    if cfg.recording.enabled:
        from omni_hil.recording.recorder import Recorder

        recorder = Recorder(cfg, out, "sim", "sim", live=args.foxglove)
    t0 = time.perf_counter()
    try:
        summary = sim.run(cfg, args.duration, recorder=recorder, stalls=args.stall)
    finally:
        rec = recorder.close() if recorder is not None else None
    wall = time.perf_counter() - t0
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"omni-hil sim: {args.config or 'default config'}, {summary['duration_s']:g} s simulated")
    print(format_table(summary))
    for e in summary.get("stalls", {}).get("events", []):
        print(f"  {'stall':<24}  {e['duration_s'] * 1e3:.0f} ms at {e['at_s']:.2f} s"
              + (", the device zeroed the torque" if e["watchdog_zeroed"] else ", torque held by the device"))
    print(f"  {'speed':<24}  {summary['duration_s'] / wall:.1f}x real time ({wall:.2f} s wall)")
    print(f"wrote {path}")
    if rec is not None:
        if rec["error"]:
            print(f"omni-hil sim: recording failed: {rec['error']}", file=sys.stderr)
        for f in rec["files"]:
            print(f"wrote {f} ({rec['messages_written']} messages, {rec['records_dropped']} records dropped)")
    return EXIT_OK
