"""``omni-hil demo``: the whole loop in real time on loopback, as two real processes.

Starts the emulator (realtime) and the daemon with one resolved config on free loopback
ports, waits for the link, enables, runs for the duration, stops both with SIGTERM and
returns the daemon's summary."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from omni_hil.tools import ctl
from omni_hil.config import ConfigError, OmniConfig, with_overrides


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_config(cfg: OmniConfig) -> OmniConfig:
    dev, ctl_port = free_port(), free_port()
    return with_overrides(cfg, {
        "transport.device.listen": [f"tcp/127.0.0.1:{dev}"],
        "transport.device.connect": [],
        "transport.daemon.connect": [f"tcp/127.0.0.1:{dev}"],
        "transport.daemon.listen": [f"tcp/127.0.0.1:{ctl_port}"],
        "transport.multicast_scouting": False,
    })


def write_config(cfg: OmniConfig, path: Path) -> Path:
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), encoding="utf-8")
    return path


def _stop(proc: subprocess.Popen, timeout_s: float = 15.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    return proc.returncode


def _last_line(log: Path | None) -> str:
    try:
        lines = log.read_text(errors="replace").strip().splitlines() if log is not None else []
    except OSError:
        return ""
    return f": {lines[-1]}" if lines else ""


def wait_link(cfg: OmniConfig, daemon: subprocess.Popen, timeout_s: float, daemon_log: Path | None = None) -> dict[str, Any]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if daemon.poll() is not None:
            raise RuntimeError(f"the daemon exited with code {daemon.returncode} before the link came up"
                               + _last_line(daemon_log))
        try:
            st = ctl.request(cfg, "status", timeout_s=1.0)["status"]
            if st["link_up"]:
                return st
        except ctl.NoDaemon:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"no link between daemon and emulator within {timeout_s:g} s")


def device_command(device: tuple[str, dict[str, str]] | None, cfg_path: Path) -> tuple[list[str], dict | None]:
    """(python arguments, environment or None) of the device side: the emulator in
    realtime, or ``device`` = (module, extra environment), with the config at cfg_path."""
    if device is None:
        return ["-m", "device_emulator.cli", "--config", str(cfg_path), "--mode", "realtime"], None
    return ["-m", device[0], "--config", str(cfg_path)], {**os.environ, **device[1]}


def run(cfg: OmniConfig, duration_s: float, out_dir: Path, log=print, foxglove: bool = False,
        monitor=None, device: tuple[str, dict[str, str]] | None = None,
        plant_overrides: dict[str, Any] | None = None, daemon_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """monitor(daemon, emulator, cfg), if given, is called about once a second while
    running, with the loopback config the two processes run with. ``device`` = (module,
    extra environment) of another device side than the emulator (the bench runs
    omni_bridge.cli on a fake HD library); its output goes to emulator.log all the same.
    ``plant_overrides`` (emulator.* keys) go to the emulator alone, in its own
    emulator-config.yaml: an arm the daemon's config does not know. ``daemon_args`` go to
    ``omni-hil run`` (the bench's ``--profile``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = loopback_config(cfg)
    cfg_path = write_config(cfg, out_dir / "config.yaml")
    device_cfg_path = cfg_path
    if plant_overrides:
        bad = [k for k in plant_overrides if not k.startswith("emulator.")]
        if bad:
            raise ConfigError(f"--plant-set {bad[0]}: only emulator.* keys describe the emulated arm")
        device_cfg_path = write_config(with_overrides(cfg, plant_overrides), out_dir / "emulator-config.yaml")
    py = sys.executable
    emu_log = open(out_dir / "emulator.log", "w")
    dmn_log = open(out_dir / "daemon.log", "w")
    device_argv, device_env = device_command(device, device_cfg_path if device is None else cfg_path)
    emulator = subprocess.Popen([py, *device_argv], stdout=emu_log, stderr=subprocess.STDOUT, env=device_env)
    daemon = subprocess.Popen([py, "-m", "omni_hil.cli", "run", "--config", str(cfg_path), "--out", str(out_dir)]
                              + (["--foxglove"] if foxglove else []) + list(daemon_args), stdout=dmn_log, stderr=subprocess.STDOUT)
    try:
        wait_link(cfg, daemon, 30.0, out_dir / "daemon.log")
        reply = ctl.request(cfg, "enable")
        if not reply["ok"]:
            raise RuntimeError(f"enable refused: {reply['message']}")
        log(f"enabled; running {duration_s:g} s at {cfg.loop.rate_hz:g} Hz")
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(left, 1.0))
            if monitor is not None:
                monitor(daemon, emulator, cfg)
            if daemon.poll() is not None or emulator.poll() is not None:
                raise RuntimeError("a process exited during the run: see daemon.log and emulator.log")
    finally:
        rc_d = _stop(daemon)
        rc_e = _stop(emulator)
        emu_log.close()
        dmn_log.close()
    if rc_d != 0 or rc_e != 0:
        raise RuntimeError(f"unclean stop: daemon exit {rc_d}, emulator exit {rc_e}")
    return json.loads((out_dir / "summary.json").read_text())
