"""The ``omni-bridge`` command. ``main(argv) -> exit code``; 2 for bad usage or config.

  omni-bridge [--config FILE] [--set KEY=VALUE ...] [--duration S]
      serve every device of bridge.devices on Zenoh until SIGTERM/SIGINT
  omni-bridge --check-pose [--config FILE] [--count N]
      without force output: print the HD angles, θ in the paper's frame, x = f(θ), the
      device's own tip position beside it and their difference, and the nominal gravity
      torque, live, to check the joint map on the unit before any torque
  omni-bridge --fit-joint-map [--config FILE] [--duration S] [--out FILE]
      without force output: record a slow sweep moved by hand and fit the joint map (signs,
      offsets, elbow convention, the frame offset) to the device's own tip position
  omni-bridge --calibrate [...]
      with any of the above: before the servo loop, an encoder reset of each device that
      offers one, once the operator has put the arm at its reset pose and typed yes (the
      only encoder reset the bridge does: the servo tick never does one)
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from omni_hil.config import OmniConfig
from omni_hil.control.kinematics import forward
from omni_hil.control.metrics import no_negative_zero
from omni_hil.control.laws import pd_gravity
from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import add_config_args, positive_seconds
from omni_hil.runtime.lifecycle import Process

from . import hd


def _vec(v, scale: float = 1.0, fmt: str = "+.1f") -> str:
    """[a, b, c] of v×scale; a negative value that rounds to zero shows as +0.0, not -0.0."""
    return "[" + ", ".join(no_negative_zero(x * scale, "{:" + fmt + "}") for x in v) + "]"


def confirm_reset(dev) -> bool:
    """--calibrate's question before a device's encoder reset, on the terminal: True only
    for a typed yes (end of input, as under systemd: no)."""
    from .device import RESET_POSE

    print(f"{dev.device_id}: encoder reset: the encoders are set to the reset pose's angles wherever the arm is. "
          f"Put the arm at {RESET_POSE}, then type yes and Enter (anything else: nothing is reset)", flush=True)
    try:
        answer = input()
    except EOFError:
        print(f"{dev.device_id}: no answer (no terminal): nothing is reset", flush=True)
        return False
    return answer.strip().lower() == "yes"


def calibrate_command(args: argparse.Namespace) -> str:
    """The command a unit that needs an encoder reset is told to run: this one's config,
    with --calibrate."""
    words = ["omni-bridge", "--calibrate"]
    if args.config:
        words += ["--config", args.config]
    for o in args.overrides or []:
        words += ["--set", o]
    return " ".join(shlex.quote(w) for w in words)


def _force_off(cfg: OmniConfig, lib, intro: str, body, calibrate=None, command: str = "omni-bridge --calibrate") -> int:
    """A bridge with force output off (the servo tick only reads) in the process lifecycle:
    the intro printed, then ``body(bridge, proc)`` until it returns. 1 when the scheduler
    did not start or an HD error was fatal, else 0."""
    from .bridge import Bridge

    bridge = Bridge(cfg, lib, force=False, confirm_reset=calibrate, calibrate_command=command)
    with Process("omni-bridge") as proc:
        proc.catch_signals()
        print(intro, flush=True)
        proc.on_exit(bridge.teardown)
        try:
            bridge.start()
        except Exception as exc:
            proc.say(str(exc))
            return 1
        body(bridge, proc)
    if bridge.fatal is not None:
        print(f"omni-bridge: {bridge.fatal}", file=sys.stderr)
        return 1
    return 0


def check_pose(cfg: OmniConfig, lib, count: int | None, calibrate=None, command: str = "omni-bridge --calibrate") -> int:
    """One line per device and sample at bridge.check_pose_rate_hz."""
    k, pd = cfg.kinematics, cfg.controller.pd_gravity

    def body(bridge, proc) -> None:
        n = 0
        while not proc.stop.is_set() and (count is None or n < count) and bridge.fatal is None:
            time.sleep(1.0 / cfg.bridge.check_pose_rate_hz)
            for s in bridge.served:
                pose = bridge.pose(s)
                if pose is None:                # the read gave up: no line from half a tick
                    continue
                q, th, pos, calibration = pose
                x = forward(th, k.l1_m, k.l2_m, k.ly_m, k.lz_m)
                mine = tuple(1e3 * x[i] + s.frame_offset_mm[i] for i in range(3))
                diff = sum((mine[i] - pos[i]) ** 2 for i in range(3)) ** 0.5
                # the nominal gravity of the PD baseline's model, where the config has one
                grav = "" if pd is None else "  gravity_mNm " + _vec(pd_gravity.gravity_nm(pd.gravity_nm, th), 1e3)
                cal = "" if calibration == hd.HD_CALIBRATION_OK else "  CALIBRATION NEEDED: stylus into the inkwell"
                print(f"{s.device_id}: hd_rad {_vec(q, fmt='+.4f')}  theta_rad {_vec(th, fmt='+.4f')}  "
                      f"x_mm {_vec(x, 1e3)}  device_mm {_vec(pos)}  diff_mm {diff:.1f}{grav}{cal}", flush=True)
            n += 1

    return _force_off(cfg, lib, (
        "force output OFF. With the stylus in its inkwell θ should read the paper's θ(0) = "
        f"{list(cfg.bridge.inkwell_theta_rad)} rad; fix bridge.devices[].joint_map until it does (or run "
        "--fit-joint-map), then check two or three known poses: device_mm and x_mm + frame offset should "
        f"agree within bridge.pose_tolerance_mm = {cfg.bridge.pose_tolerance_mm:g} mm."), body, calibrate, command)


def fit_joint_map(cfg: OmniConfig, lib, duration_s: float, out: Path | None, calibrate=None,
                  command: str = "omni-bridge --calibrate") -> int:
    """Samples the HD angles and the device's tip position at bridge.check_pose_rate_hz × 10
    while the operator moves the stylus slowly through the workspace (every joint well over
    0.2 rad), then fits each device's joint map."""
    from .joint_fit import Geometry, fit_joint_map as fit, fit_to_yaml

    samples: dict[str, list] = {d.device_id or cfg.transport.device_id: [] for d in cfg.bridge.devices}

    def body(bridge, proc) -> None:
        end = time.monotonic() + duration_s
        while not proc.stop.is_set() and time.monotonic() < end and bridge.fatal is None:
            time.sleep(0.1 / cfg.bridge.check_pose_rate_hz)
            for s in bridge.served:
                pose = bridge.pose(s)
                if pose is None:                # the read gave up: no sample from half a tick
                    continue
                q, _th, pos, calibration = pose
                if calibration == hd.HD_CALIBRATION_OK:
                    samples[s.device_id].append((q, pos))

    code = _force_off(cfg, lib, (
        f"force output OFF. Move the stylus slowly through the workspace for {duration_s:g} s: turret, "
        "shoulder and elbow each through most of their range."), body, calibrate, command)
    if code != 0:
        return code
    texts = []
    for dev_id, rows in samples.items():
        try:
            f = fit(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), Geometry.from_kinematics(cfg.kinematics))
        except ValueError as exc:
            print(f"omni-bridge: {dev_id}: {exc}", file=sys.stderr)
            return 1
        texts.append(f"# device {dev_id}\n" + fit_to_yaml(f))
        print(f"{dev_id}: sign {list(f.sign)}, offset_rad {_vec(f.offset_rad, fmt='+.4f')}, hd_elbow {f.hd_elbow}, "
              f"frame_offset_mm {_vec(f.frame_offset_mm)}: rms {f.rms_mm:.2f} mm over {f.n} samples "
              f"(the next best map: {f.runner_up_rms_mm:.1f} mm)", flush=True)
    text = "\n".join(texts)
    if out is not None:
        out.write_text(text, encoding="utf-8")
        print(f"wrote {out}: paste each block into bridge.devices[].joint_map", flush=True)
    else:
        print(text, end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-bridge", description=(
        "The device side on a real Omni through OpenHaptics HD: serves every device of bridge.devices "
        "on Zenoh until SIGTERM or Ctrl-C (or --duration S), then zero torque and the HD teardown; one "
        "JSON line of counters at exit. With force output off: --check-pose prints the pose live (--count "
        "N lines), --fit-joint-map fits the joint map to a sweep moved by hand for --duration (default 60 "
        "s) and prints it or writes --out FILE. --calibrate: an encoder reset at start, once you confirm the "
        "arm's pose (the only one the bridge does)."))
    cli_args.add_version_arg(parser)
    add_config_args(parser)
    parser.add_argument("--duration", type=positive_seconds, metavar="S", help="stop after S seconds")
    parser.add_argument("--check-pose", action="store_true", help="print the pose live, force output off")
    parser.add_argument("--count", type=int, metavar="N", help="with --check-pose: stop after N lines per device")
    parser.add_argument("--fit-joint-map", action="store_true",
                        help="force output off: record a hand-moved sweep for --duration S (default 60) and fit the joint map")
    parser.add_argument("--out", type=Path, metavar="FILE", help="with --fit-joint-map: write the fitted joint_map blocks here")
    parser.add_argument("--calibrate", action="store_true",
                        help="before the servo loop: an encoder reset of each device that offers one, after you put the "
                             "arm at its reset pose and type yes")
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
    calibrate, command = (confirm_reset if args.calibrate else None), calibrate_command(args)
    if args.check_pose:
        return check_pose(cfg, lib, args.count, calibrate, command)
    if args.fit_joint_map:
        return fit_joint_map(cfg, lib, args.duration or 60.0, args.out, calibrate, command)
    from . import bridge

    try:
        return cli_args.serve("omni-bridge", lambda: bridge.run(cfg, lib, args.duration, calibrate, command))
    except Exception as exc:   # the bridge has zeroed and closed the devices on its way out
        print(f"omni-bridge: {exc.__class__.__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
