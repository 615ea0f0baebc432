"""``omni-hil excite``: its command line, its search's progress on stderr, its report and its
exit codes; the design itself is omni_hil.tools.excite."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, EXIT_USAGE, add_config_args, positive_seconds

NAME = "excite"
HELP = "design an excitation trajectory for identify: a config that runs it"
DESCRIPTION = (
    "Design an excitation motion for omni-hil identify: Fourier coefficients that make the "
    "regressor well conditioned within the joint, speed and torque limits, searched from 4 random "
    "starts (--seed). Writes --out, a config fragment that extends --config and runs the motion "
    "(omni-hil run --config FILE). The search takes 1 to 3 minutes for the default --duration 60 "
    "(72 s and 153 s measured on a shared 2-core VM), longer in proportion to --duration; its "
    "progress is on stderr (a bar on a terminal, else a line per start).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    p.add_argument("--duration", type=positive_seconds, default=60.0, metavar="S", help="the trajectory's length (default 60); the search takes longer in proportion")
    p.add_argument("--seed", type=int, default=1, metavar="N",
                   help="the search's seed (default 1); another seed gives another motion, to validate on")
    p.add_argument("--out", metavar="FILE", required=True, help="the config fragment to write (e.g. exc.yaml)")


def main(args: argparse.Namespace) -> int:
    from omni_hil.config import parse_overrides
    from omni_hil.config.loading import is_config_name
    from omni_hil.tools import excite

    cfg = cli_args.config(args)
    design = excite.Design(duration_s=args.duration, seed=args.seed)
    try:
        excite.check(cfg, design)
    except ValueError as exc:
        print(f"omni-hil excite: --duration {args.duration:g}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.monotonic()
    with search_progress(design) as update:
        ec, ev = excite.design(cfg, design, update)
    print(f"omni-hil excite: searched in {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    print(f"omni-hil excite: {design.harmonics} harmonics of {design.base_frequency_hz:g} Hz over {ec.duration_s:g} s")
    print(f"  cond(Y)                 {ev['cond']:.1f}")
    print(f"  peak speeds             {', '.join(f'{v:.2f}' for v in ev['peak_speed_rad_s'])} rad/s")
    print(f"  peak torques (nominal)  {', '.join(f'{v * 1e3:.0f}' for v in ev['peak_torque_nm'])} mN·m")
    print(f"  joint range used        {', '.join(f'[{a:.2f}, {b:.2f}]' for a, b in zip(ev['q_min_rad'], ev['q_max_rad']))} rad")
    if not ev["within_limits"]:
        print(f"omni-hil excite: no design within the limits was found ({ev['over']}); nothing written", file=sys.stderr)
        return EXIT_FAIL
    given = args.config or "default"
    ref = f"{given}.yaml" if is_config_name(given) else str(Path(given).resolve())   # from wherever exc.yaml is
    out = Path(args.out)
    try:
        excite.write(out, ref, ec, ev, parse_overrides(args.overrides))
    except OSError as exc:
        print(f"omni-hil excite: cannot write {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {out} (omni-hil run --config {out}, or sim --config {out} --duration {ec.duration_s:g})")
    return EXIT_OK


@contextlib.contextmanager
def search_progress(design):
    """excite's search on stderr: a line at its start, then a bar on a terminal, else a
    line as each of its starts ends (a log shows it is alive, a few lines in all)."""
    from omni_hil.tools import progress

    print(f"omni-hil excite: searching for a {design.duration_s:g} s motion from {design.starts} random starts "
          f"(1 to 3 minutes for 60 s, in proportion to --duration)", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    per = design.evaluations_per_start
    if progress.on_terminal():
        with progress.bar(True, design.starts * per, "searching") as update:
            yield lambda done, total: update(done)
        return

    said = [0]

    def line(done: int, total: int) -> None:
        starts_done = done // per
        if starts_done > said[0]:
            said[0] = starts_done
            print(f"omni-hil excite: start {starts_done} of {design.starts} done "
                  f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    yield line
