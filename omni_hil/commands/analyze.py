"""``omni-hil analyze``: its command line and its report (the table, the timing, the figures
it drew or left out); the analysis is omni_hil.tools.analyze."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.runtime.cli_args import EXIT_OK, EXIT_USAGE

NAME = "analyze"
HELP = "metrics.json and the paper's figures from a log"
DESCRIPTION = (
    "A log's metrics (those of the run's summary, computed from the log alone) and the paper's "
    "figures (Fig. 3-6) and timing.png: prints the table, writes DIR/metrics.json and the figures in DIR. "
    "Seconds for a run of minutes; a bar on a terminal.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--out", metavar="DIR", help="output directory (default: <log>-analysis beside the log)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import format_table, format_timing
    from omni_hil.tools.analyze import analyze
    from omni_hil.recording.logs import LogError, defaults_note

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_name(log.stem + "-analysis")
    try:
        m = analyze(log, out, show_progress=not args.no_progress)
    except LogError as exc:
        print(f"omni-hil analyze: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if m["config_defaults_filled"]:
        print(f"omni-hil analyze: {defaults_note(m['software'], m['config_defaults_filled'])}", file=sys.stderr)
    print(f"omni-hil analyze: {log}" + (f" — TRUNCATED: {m['end_note']}; the log ends at "
                                         f"{m['log_ends_at_s']:.3f} s after its first cycle" if m["truncated"] else ""))
    print(format_table(m))
    if m["kind"] != "sim":
        print(format_timing(m))
    print(f"wrote {out / 'metrics.json'} and {len(m['figures'])} figures in {out}")
    for name, why in m.get("figures_not_drawn", {}).items():
        print(f"omni-hil analyze: no {name}: {why}")
    return EXIT_OK
