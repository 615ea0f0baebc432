"""``omni-hil demo``: the whole loop in real time on loopback, as two real processes.

Starts the emulator (realtime) and the daemon with one resolved config on free loopback
ports, waits for the link, enables, runs for the duration (or, with stop_on_fault, until
the daemon faults), stops both with SIGTERM and returns the daemon's summary."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from omni_hil.tools import ctl, progress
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
    # the fake HD library's settings are the caller's alone: a shell's FAKEHD_HAND (a
    # rehearsal's, docs/real-omni.md) must not reach the bench's fake
    inherited = {k: v for k, v in os.environ.items() if not k.startswith("FAKEHD_")}
    return ["-m", device[0], "--config", str(cfg_path)], {**inherited, **device[1]}


class _FaultWatch:
    """The daemon's status channel, watched from one operator session for the whole run:
    ``fault`` is set (with the status's last fault) once the daemon is in FAULT."""

    def __init__(self, cfg: OmniConfig):
        from omni_hil.protocol import wire
        from omni_hil.runtime import security
        from omni_hil.runtime.transport import operator_link

        self.fault = threading.Event()
        self.last: dict[str, Any] | None = None
        t = cfg.transport
        self.link = operator_link(t, security.login(cfg, "operator")).open()
        try:
            self.link.subscribe(wire.keys(t.key_prefix, t.device_id).status, self._on_status)
        except BaseException:
            self.link.close()
            raise

    def _on_status(self, payload: bytes) -> None:
        st = json.loads(payload)
        if st.get("mode") == "FAULT" and not self.fault.is_set():
            self.last = (st.get("faults") or [{"reason": st.get("fault"), "t_s": st.get("uptime_s")}])[-1]
            self.fault.set()

    def close(self) -> None:
        self.link.close()


def since_running(s: dict[str, Any]) -> dict[str, Any]:
    """The summary with its faults' times counted from the start of the run (the first
    RUNNING), as its duration is (cycles ÷ rate, RUNNING only), not from the daemon's
    start: the table's figures on one clock. summary.json keeps the daemon's uptime."""
    t0 = next((t["t_s"] for t in s.get("transitions", []) if t["to"] == "RUNNING"), None)
    if t0 is None:
        return s
    return {**s, "faults": [{**f, "t_s": max(0.0, f["t_s"] - t0)} for f in s["faults"]]}


def run(cfg: OmniConfig, duration_s: float, out_dir: Path, log=print, foxglove: bool = False,
        monitor=None, device: tuple[str, dict[str, str]] | None = None,
        plant_overrides: dict[str, Any] | None = None, daemon_args: tuple[str, ...] = (),
        stop_on_fault: bool = False, show_progress: bool = False,
        plant_labels: dict[str, str] | None = None) -> dict[str, Any]:
    """monitor(daemon, emulator, cfg), if given, is called about once a second while
    running, with the loopback config the two processes run with. ``device`` = (module,
    extra environment) of another device side than the emulator (the bench runs
    omni_bridge.cli on a fake HD library); its output goes to emulator.log all the same.
    ``plant_overrides`` (emulator.* keys) go to the emulator alone, in its own
    emulator-config.yaml: an arm the daemon's config does not know (``plant_labels``: how
    each was given, for an error). ``daemon_args`` go to ``omni-hil run`` (the bench's
    ``--profile``). ``stop_on_fault``: end the run as soon as the daemon faults (omni-hil
    demo; the bench re-arms instead). ``show_progress``: a bar of the running seconds on
    stderr, when it is a terminal."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = loopback_config(cfg)
    cfg_path = write_config(cfg, out_dir / "config.yaml")
    device_cfg_path = cfg_path
    if plant_overrides:
        bad = [k for k in plant_overrides if not k.startswith("emulator.")]
        if bad:
            raise ConfigError(f"--plant-set {bad[0]}: only emulator.* keys describe the emulated arm")
        device_cfg_path = write_config(with_overrides(cfg, plant_overrides, plant_labels),
                                       out_dir / "emulator-config.yaml")
    py = sys.executable
    emu_log = open(out_dir / "emulator.log", "w")
    dmn_log = open(out_dir / "daemon.log", "w")
    device_argv, device_env = device_command(device, device_cfg_path if device is None else cfg_path)
    emulator = subprocess.Popen([py, *device_argv], stdout=emu_log, stderr=subprocess.STDOUT, env=device_env)
    daemon = subprocess.Popen([py, "-m", "omni_hil.cli", "run", "--config", str(cfg_path), "--out", str(out_dir)]
                              + (["--foxglove"] if foxglove else []) + list(daemon_args), stdout=dmn_log, stderr=subprocess.STDOUT)
    watch: _FaultWatch | None = None
    try:
        wait_link(cfg, daemon, 30.0, out_dir / "daemon.log")
        if stop_on_fault:
            watch = _FaultWatch(cfg)
        reply = ctl.request(cfg, "enable")
        if not reply["ok"]:
            raise RuntimeError(f"enable refused: {reply['message']}")
        log(f"enabled; running {duration_s:g} s at {cfg.loop.rate_hz:g} Hz")
        start = time.monotonic()
        end = start + duration_s
        seconds = max(1, math.ceil(duration_s))
        with progress.bar(show_progress, seconds, "running") as update:
            while (left := end - time.monotonic()) > 0:
                if watch is not None:
                    if watch.fault.wait(min(left, 1.0)):
                        break
                else:
                    time.sleep(min(left, 1.0))
                update(min(seconds, round(time.monotonic() - start)))
                if monitor is not None:
                    monitor(daemon, emulator, cfg)
                if daemon.poll() is not None or emulator.poll() is not None:
                    raise RuntimeError("a process exited during the run: see daemon.log and emulator.log")
        if watch is not None and watch.fault.is_set():
            f = watch.last or {}
            log(f"the daemon faulted ({f.get('reason')}): stopping, {max(0.0, end - time.monotonic()):.0f} s "
                f"before the end of --duration")
    finally:
        if watch is not None:
            watch.close()
        rc_d = _stop(daemon)
        rc_e = _stop(emulator)
        emu_log.close()
        dmn_log.close()
    if rc_d != 0 or rc_e != 0:
        raise RuntimeError(f"unclean stop: daemon exit {rc_d}, emulator exit {rc_e}")
    return json.loads((out_dir / "summary.json").read_text())
