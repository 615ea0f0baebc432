"""``omni-hil twin``: its command line, what it writes and its exit codes; the comparison and
its report are omni_hil.tools.twin."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from omni_hil.commands._common import out_dir
from omni_hil.runtime.cli_args import EXIT_OK, EXIT_USAGE

NAME = "twin"
HELP = "re-run a log's controller on the identified plant and on the nominal one: the gap"
DESCRIPTION = (
    "The sim-to-real gap: re-run the log's controller on the identified plant (--plant) and on the "
    "nominal emulator, and compare each with the log. Prints the report, writes DIR/twin.json and "
    "DIR/twin.png. Two sims of the log's length: seconds for a run of a minute; a bar on a terminal.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG", help="the run to compare (.mcap)")
    p.add_argument("--plant", metavar="FILE", required=True, help="the identified plant (DIR/twin.yaml of identify)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: beside the log, LOG-twin)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import json_safe
    from omni_hil.tools import twin
    from omni_hil.tools import progress

    log = Path(args.log)
    out = out_dir(args.out or str(log.with_name(log.stem + "-twin")), "twin")
    if out is None:
        return EXIT_USAGE
    try:
        twin.plant_sections(Path(args.plant))        # a bad plant file is refused before anything runs
        run = twin.logged_run(log)
        with progress.bar(not args.no_progress, 2 * len(run[1]), "re-running on the twin, then the nominal") as update:
            r = twin.compare(log, Path(args.plant), update, run)
    except twin.TwinError as exc:
        print(f"omni-hil twin: {exc}", file=sys.stderr)
        return EXIT_USAGE
    (out / "twin.json").write_text(json.dumps(json_safe(twin.body(r)), indent=2) + "\n", encoding="utf-8")
    print(f"omni-hil twin: {log}, {r['cycles']} cycles, on {args.plant} and on the log's own emulator")
    print(twin.format_report(r))
    print(f"wrote {out / 'twin.json'}")
    print(f"wrote {twin.draw(r, out)}")
    return EXIT_OK
