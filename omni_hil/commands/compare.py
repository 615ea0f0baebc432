"""``omni-hil compare``: its command line, what it writes and its exit codes; the comparison
and its report are omni_hil.tools.compare."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.runtime.cli_args import EXIT_OK, EXIT_USAGE

NAME = "compare"
HELP = "runs side by side from their logs: metrics with deltas, config differences"
DESCRIPTION = (
    "Compare runs from their logs alone: the summary metrics one column per run with deltas "
    "against the first run (computed as analyze computes them, so sim, demo and daemon logs "
    "alike), the recorded config's differences from the first run's, and with --out the "
    "overlaid figures. A RUN is a log or a run directory: a run is read whole, its first file "
    "and the rotation's continuations beside it (stem-001.mcap ...) in order; a continuation "
    "named alone is read alone; a directory holding two runs is refused (name the file).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN", help="a log (.mcap) or a run directory holding one")
    p.add_argument("--out", metavar="DIR", help="write compare_error.png and compare_torque.png to DIR (default: no figures)")
    p.add_argument("--json", metavar="FILE", help="write everything printed, each run's metrics and the figures' paths to FILE")


def main(args: argparse.Namespace) -> int:
    from omni_hil.tools import compare

    try:
        result = compare.compare([Path(r) for r in args.runs], Path(args.out) if args.out else None)
        if args.json:
            Path(args.json).write_text(compare.to_json(result), encoding="utf-8")
    except compare.CompareError as exc:
        print(f"omni-hil compare: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"omni-hil compare: cannot write {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(compare.format_report(result))
    if args.json:
        print(f"wrote {args.json}")
    for f in result["figures"]:
        print(f"wrote {f}")
    return EXIT_OK
