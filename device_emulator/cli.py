"""The ``omni-emulator`` command. ``main(argv) -> exit code``; 2 for bad usage or config.

  omni-emulator [--config FILE] [--mode realtime|lockstep] [--duration S] [--trace FILE]
      run the emulated device on Zenoh until SIGTERM/SIGINT (or for S seconds of device time)
  omni-emulator --print-model [--q Q1 Q2 Q3]
      print the emulated arm's model at a pose (FK, M, G): a check of a plant config
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import add_config_args, positive_seconds
from omni_hil.config import OmniConfig
from omni_hil.control.kinematics import forward

from . import dynamics
from omni_hil.types import Vec3


def print_model(cfg: OmniConfig, q: Vec3 | None) -> int:
    q = q or cfg.emulator.initial_q_rad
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
    parser = argparse.ArgumentParser(prog="omni-emulator", description=(
        "The emulated PHANToM Omni on Zenoh, the device side for omni-hil run: realtime (its own clock "
        "at loop.rate_hz) or lockstep (a step for each command). Runs until SIGTERM or Ctrl-C (or "
        "--duration S of device time) and prints one JSON line of counters at exit; --trace FILE writes "
        "every applied command. --print-model prints the arm's model at a pose and exits."))
    cli_args.add_version_arg(parser)
    add_config_args(parser)
    parser.add_argument("--mode", choices=["realtime", "lockstep"], help="override emulator.mode")
    parser.add_argument("--duration", type=positive_seconds, metavar="S", help="stop after S seconds of device time")
    parser.add_argument("--trace", metavar="FILE", type=Path,
                        help="write every applied command (seq and torques as hex floats) to FILE")
    parser.add_argument("--print-model", action="store_true", help="print the model at a pose and exit")
    parser.add_argument("--q", type=float, nargs=3, metavar=("Q1", "Q2", "Q3"), help="pose for --print-model [rad]")
    args = parser.parse_args(argv)
    cfg = cli_args.load("omni-emulator", args, "emulator")
    if cfg is None:
        return 2
    if args.print_model:
        return print_model(cfg, tuple(args.q) if args.q else None)
    from . import server

    return cli_args.serve("omni-emulator", lambda: server.run(cfg, args.mode, args.duration, args.trace))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
