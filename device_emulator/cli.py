"""The ``omni-emulator`` command. ``main(argv) -> exit code``; 2 for bad usage or config.

``omni-emulator model`` prints the emulated arm's model at a pose, so a user can check a
plant config (masses, inertias, gravity) against what they expect before running it."""

from __future__ import annotations

import argparse
import sys

from omni_hil.config import ConfigError, load_config, parse_overrides
from omni_hil.kinematics import forward

from . import dynamics


def _model(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, parse_overrides(args.overrides))
    q = tuple(args.q) if args.q else cfg.emulator.initial_q_rad
    b = dynamics.body(cfg.emulator.plant, cfg.emulator.mismatch)
    p = cfg.emulator.plant
    m = dynamics.mass_matrix(b, q)
    g = dynamics.gravity(b, q)
    x = forward(q, p.l1_m, p.l2_m, cfg.kinematics.ly_m, cfg.kinematics.lz_m)
    print(f"pose q = [{', '.join(f'{v:.4f}' for v in q)}] rad")
    print(f"  tip x          [{', '.join(f'{v * 1e3:.2f}' for v in x)}] mm")
    print(f"  gravity G      [{', '.join(f'{v * 1e3:.2f}' for v in g)}] mN·m")
    print(f"  diag M         [{', '.join(f'{m[i][i]:.3e}' for i in range(3))}] kg·m²")
    print(f"  M23            {m[1][2]:.3e} kg·m²")
    print(f"  device clamp   [{', '.join(f'{v * 1e3:.0f}' for v in cfg.device.torque_limit_nm)}] mN·m")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="omni-emulator", description="emulated PHANToM Omni")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    p = sub.add_parser("model", help="print the emulated arm's model (FK, M, G) at a pose")
    p.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides", help="override a config field")
    p.add_argument("--q", type=float, nargs=3, metavar=("Q1", "Q2", "Q3"), help="pose [rad] (default: initial_q_rad)")
    args = parser.parse_args(argv)
    try:
        return _model(args)
    except ConfigError as exc:
        print(f"omni-emulator {args.command}: config error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
