"""``omni-hil replay``: its command line, what it says of a log's replay and its exit codes;
the replay itself is omni_hil.tools.replay."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, EXIT_USAGE

NAME = "replay"
HELP = "run a log's recorded inputs through the controller again, compare bit for bit"
DESCRIPTION = (
    "Re-run a log's recorded inputs through the controller and the daemon's decisions and compare "
    "them with the recorded ones, bit for bit (exit 1 on a divergence); writes nothing. With --config "
    "or --set: what-if, the recorded inputs re-run open loop with another config, written to a new "
    "MCAP, <log>-whatif.mcap beside the log (or in --out). Faster than real time: seconds for a run "
    "of minutes.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--check", action="store_true", help="only compare (the default); exit 1 on a divergence")
    p.add_argument("--config", metavar="OTHER", help="what-if: re-run the recorded inputs with this config and write a new MCAP")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides", help="what-if override of one field")
    p.add_argument("--out", metavar="DIR", help="where the what-if MCAP goes (default: beside the log)")


def main(args: argparse.Namespace) -> int:
    from omni_hil.config import override_labels, parse_overrides, with_overrides
    from omni_hil.recording.logs import LogError, read_info
    from omni_hil.tools.replay import replay, replay_decisions

    log = Path(args.log)
    try:
        info = read_info(log)
        what_if = None
        if args.config or args.overrides:
            what_if = (cli_args.config(args) if args.config
                       else with_overrides(info.config, parse_overrides(args.overrides), override_labels(args.overrides)))
    except LogError as exc:
        print(f"omni-hil replay: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if info.defaults_filled:
        print(f"omni-hil replay: {info.defaults_note()}", file=sys.stderr)
    t0 = time.perf_counter()
    if what_if is None:
        r = replay(log)
        wall = time.perf_counter() - t0
        rate = r.cycles / wall if wall > 0 else float("inf")
        trunc = f" (truncated log: {info.end_note})" if r.info.truncated else ""
        if r.divergence is not None:
            print(f"omni-hil replay: {log}: {r.divergence}")
            return EXIT_FAIL
        d = replay_decisions(log, info)
        if d.divergence is not None:
            print(f"omni-hil replay: {log}: torques identical, {r.cycles} cycles; {d.divergence}")
            return EXIT_FAIL
        print(f"omni-hil replay: {log}: identical, {r.cycles} cycles, {rate:,.0f} cycles/s{trunc}")
        if d.skipped:
            print(f"omni-hil replay: {log}: the daemon's decisions not replayed: {d.skipped}")
        else:
            print(f"omni-hil replay: {log}: decisions identical, {d.inputs} inputs, {d.decisions} decisions")
        return EXIT_OK
    from omni_hil.recording.recorder import Recorder

    out = Path(args.out) if args.out else log.parent
    rec = Recorder(what_if, out, log.stem + "-whatif", "replay")
    try:
        r = replay(log, config=what_if, recorder=rec)
    finally:
        counters = rec.close()
    print(f"omni-hil replay: {r.cycles} cycles of {log} re-run open loop with the other config")
    print(f"wrote {counters['files'][0]}")
    return EXIT_OK
