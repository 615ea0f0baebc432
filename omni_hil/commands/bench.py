"""``omni-hil bench``: its command line and its exit codes; the measurements are
omni_hil.tools.bench."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.runtime.cli_args import EXIT_FAIL, positive_seconds

NAME = "bench"
HELP = "measure the loop against the transport's floor on this machine"
DESCRIPTION = (
    "Measure the loop on this machine against its floor (a stand-in in the daemon's place), in "
    "interleaved pairs at 100 Hz and 1 kHz, with the bridge on a fake HD library, and print every "
    "figure beside its target (--json FILE: all of them). A benchmark: reports, asserts nothing. "
    "About 7 minutes; --quick about a minute.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="short runs (about a minute in all)")
    p.add_argument("--soak", type=positive_seconds, metavar="MINUTES", help="also run the 100 Hz loop this long; adds memory growth")
    p.add_argument("--json", metavar="FILE", help="write every figure to FILE")
    p.add_argument("--profile", action="store_true",
                   help="only the 1 kHz loop with the daemon timing each stage of its cycles (omni-hil run --profile)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides", help="override a config field (both rates)")


def main(args: argparse.Namespace) -> int:
    from omni_hil.config import parse_overrides
    from omni_hil.tools import bench

    try:
        return bench.main_bench(args.quick, args.soak, Path(args.json) if args.json else None,
                                parse_overrides(args.overrides), with_profile=args.profile)
    except RuntimeError as exc:   # a loop that could not run: say why, in one line
        print(f"omni-hil bench: {exc}", file=sys.stderr)
        return EXIT_FAIL
