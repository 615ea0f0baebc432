"""The ``omni-bridge`` command. ``main(argv) -> exit code``; 2 for bad usage or config.

  omni-bridge [--config FILE] [--set KEY=VALUE ...] [--duration S]
      serve every device of bridge.devices on Zenoh until SIGTERM/SIGINT
  omni-bridge --check-pose [--config FILE] [--count N]
      without force output: print the HD angles, θ in the paper's frame, x = f(θ) and the
      nominal gravity torque, live, to check the joint map on the unit before any torque
"""

from __future__ import annotations

import argparse
import sys
import time

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import add_config_args, positive_seconds
from omni_hil.config import OmniConfig
from omni_hil.runtime.lifecycle import Process
from omni_hil.control.kinematics import forward
from omni_hil.control.laws import pd_gravity

from . import hd


def check_pose(cfg: OmniConfig, lib, count: int | None) -> int:
    """Force output stays off; the servo callback only reads. One line per device and
    sample at bridge.check_pose_rate_hz."""
    from .bridge import Bridge

    bridge = Bridge(cfg, lib, force=False)
    k, pd = cfg.kinematics, cfg.controller.pd_gravity
    with Process("omni-bridge") as proc:
        proc.catch_signals()
        print("force output OFF. With the stylus in its inkwell θ should read the paper's θ(0) = "
              f"{list(cfg.bridge.inkwell_theta_rad)} rad; fix bridge.devices[].joint_map until it does, "
              "then check two or three known poses.", flush=True)
        proc.on_exit(bridge.stop)
        try:
            bridge.start()
        except Exception as exc:
            proc.say(str(exc))
            return 1
        n = 0
        while not proc.stop.is_set() and (count is None or n < count) and bridge.fatal is None:
            time.sleep(1.0 / cfg.bridge.check_pose_rate_hz)
            for s in bridge.served:
                d = s.dev
                q, th = d.q_hd, d.theta
                x = forward(th, k.l1_m, k.l2_m, k.ly_m, k.lz_m)
                # the nominal gravity of the PD baseline's model, where the config has one
                grav = "" if pd is None else "  gravity_mNm [" + ", ".join(
                    f"{v * 1e3:+.1f}" for v in pd_gravity.gravity_nm(pd.gravity_nm, th)) + "]"
                cal = "" if d.calibration == hd.HD_CALIBRATION_OK else "  CALIBRATION NEEDED: stylus into the inkwell"
                print(f"{d.device_id}: hd_rad [{', '.join(f'{v:+.4f}' for v in q)}]  "
                      f"theta_rad [{', '.join(f'{v:+.4f}' for v in th)}]  "
                      f"x_mm [{', '.join(f'{v * 1e3:+.1f}' for v in x)}]{grav}{cal}", flush=True)
            n += 1
    if bridge.fatal is not None:
        print(f"omni-bridge: {bridge.fatal}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-bridge", description="the device side on a real Omni (OpenHaptics HD)")
    add_config_args(parser)
    parser.add_argument("--duration", type=positive_seconds, metavar="S", help="stop after S seconds")
    parser.add_argument("--check-pose", action="store_true", help="print the pose live, force output off")
    parser.add_argument("--count", type=int, metavar="N", help="with --check-pose: stop after N lines per device")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = cli_args.load("omni-bridge", args, "bridge")
    if cfg is None:
        return 2
    try:
        lib = hd.load(cfg.bridge.library)
    except hd.HDLibraryError as exc:
        print(f"omni-bridge: {exc}", file=sys.stderr)
        return 1
    if args.check_pose:
        return check_pose(cfg, lib, args.count)
    from . import bridge

    try:
        return cli_args.serve("omni-bridge", lambda: bridge.run(cfg, lib, args.duration))
    except Exception as exc:   # the bridge has zeroed and closed the devices on its way out
        print(f"omni-bridge: {exc.__class__.__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
