"""``omni-hil robustness``: its command line and its refusals; the sweep, the margins and
their reports are omni_hil.tools.robustness."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.commands._common import out_dir
from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_USAGE, add_config_args, positive_int, positive_mm, positive_seconds

NAME = "robustness"
HELP = (
    "the lock-step sim over a family of plants, in parallel: a table, robustness.json and the map; "
    "--margin: how far the plant can move before the loop fails")
DESCRIPTION = (
    "The lock-step sim of the config over a family of plausible plants, in parallel: which hold "
    "within the bounds. Prints a table, writes DIR/robustness.json and the map (robustness_map.png). The default "
    "family (123 plants of 40 s) takes about 25 s on 2 cores at 100 Hz, 97 s at 1 kHz. --margin "
    "instead bisects the config's own plant (torque unit, Coulomb and viscous friction, command "
    "delay) to where the loop fails: up to nine sims of --duration per search, about 10 s at 100 Hz.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    which = p.add_mutually_exclusive_group()
    which.add_argument("--family", choices=["default", "small"], help=(
        "a built-in family (default: default, a grid on friction, inertia and mass plus random corners; "
        "small: a handful, for a quick look)"))
    which.add_argument("--plants", metavar="FILE", help="a YAML plant file: plants: [{name, set: {emulator.KEY: VALUE}}]")
    p.add_argument("--margin", action="store_true", help=(
        "instead of a family: bisect the torque unit, Coulomb and viscous friction and the command delay of the "
        "config's own plant to where the loop fails, and print those margins"))
    p.add_argument("--duration", type=positive_seconds, default=40.0, metavar="S", help="simulated seconds per run (default 40)")
    p.add_argument("--jobs", type=positive_int, metavar="N", help="parallel processes (default: every core this process may use)")
    p.add_argument("--max-rms-mm", type=positive_mm, default=0.1, metavar="MM",
                   help="a plant passes with an rms error of the arm's true pose at most this, over loop.error_window_s (default 0.1)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/robustness-<time>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from omni_hil.tools.robustness import command
    from omni_hil.tools.robustness.sweep import Bounds

    cfg = cli_args.config(args, "emulator")
    if args.margin and (args.family or args.plants):
        print("omni-hil robustness: --margin searches the config's own plant; it takes no --family or --plants",
              file=sys.stderr)
        return EXIT_USAGE
    name, plants = ("", []) if args.margin else command.plants_of(cfg, args.family, Path(args.plants) if args.plants else None)
    out = out_dir(args.out, "robustness")
    if out is None:
        return EXIT_USAGE
    jobs = args.jobs or command.default_jobs()
    bounds = Bounds(max_rms_m=args.max_rms_mm * 1e-3)
    config_name = args.config or "default"
    if args.margin:
        return command.run_margin(cfg, config_name, args.duration, jobs, out, bounds, not args.no_progress)
    return command.run_sweep(cfg, config_name, name, plants, args.duration, jobs, out, bounds, not args.no_progress)
