"""``omni-hil bench``: its command line, which measurements it runs, the table it prints and
the JSON it writes, and its exit codes; the measurements are omni_hil.tools.bench, the rows
of the table omni_hil.tools.bench_report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, positive_seconds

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

    try:
        return _bench(args.quick, args.soak, Path(args.json) if args.json else None,
                      parse_overrides(args.overrides), with_profile=args.profile)
    except RuntimeError as exc:   # a loop that could not run: say why, in one line
        print(f"omni-hil bench: {exc}", file=sys.stderr)
        return EXIT_FAIL


def _bench(quick: bool, soak_min: float | None, json_path: Path | None, overrides: dict,
           with_profile: bool = False) -> int:
    from omni_hil.config import default_config_dir, load_config
    from omni_hil.control.metrics import json_safe
    from omni_hil.tools import bench
    from omni_hil.tools.bench_report import print_table, profile_rows, report

    base = load_config(None, overrides)
    one_khz = load_config(default_config_dir() / "1khz.yaml", overrides)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)   # noqa: E731
    if with_profile:
        r = {"profile": bench.profile(one_khz, bench.Durations(quick).loop1k_s, log)}
        print_table(profile_rows(r["profile"]), "omni-hil bench --profile: the daemon's stages per cycle, 1 kHz")
        if json_path is not None:
            json_path.write_text(json.dumps(json_safe(r), indent=2, sort_keys=True) + "\n")
        return EXIT_OK
    r = bench.run(base, one_khz, quick, soak_min, log=log)
    rows, derived = report(r)
    r["derived"] = derived
    print_table(rows)
    if json_path is not None:
        json_path.write_text(json.dumps(json_safe(r), indent=2, sort_keys=True) + "\n")
    return EXIT_OK
