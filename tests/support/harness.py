"""Real emulator and daemon processes on free loopback ports (the ``loop`` fixture of
tests/conftest.py makes them), a watcher of what goes over the wire, and the run-up to
RUNNING that most real-process tests begin with."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

from omni_hil.config import OmniConfig

from . import cli


class LoopHarness:
    """Real emulator and daemon processes on free loopback ports, multicast off, and a
    ctl client and state watcher in the test process. Everything is killed and every
    session closed at teardown."""

    def __init__(self, tmp_path: Path, cfg: OmniConfig):
        from omni_hil.tools.demo import loopback_config, write_config

        self.tmp = tmp_path
        self.cfg = loopback_config(cfg)
        self.cfg_path = write_config(self.cfg, tmp_path / "config.yaml")
        self.procs: list[subprocess.Popen] = []
        self.links: list = []
        self.period_s = 1.0 / self.cfg.loop.rate_hz

    def _env(self, extra: dict | None = None) -> dict:
        return cli.env(extra)

    def start_emulator(self, *args: str, name: str = "emulator", config: Path | None = None) -> subprocess.Popen:
        """The emulator on the loop's config, or on ``config`` (a file written by the test)."""
        log = open(self.tmp / f"{name}.log", "a")
        p = subprocess.Popen([sys.executable, "-m", "device_emulator.cli", "--config", str(config or self.cfg_path), *args],
                             env=self._env(), stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def start_daemon(self, *args: str, env: dict | None = None, preexec_fn=None) -> subprocess.Popen:
        log = open(self.tmp / "daemon.log", "a")
        p = subprocess.Popen([sys.executable, "-m", "omni_hil.cli", "run", "--config", str(self.cfg_path),
                              "--out", str(self.tmp / "out"), *args],
                             env=self._env(env), stdout=log, stderr=subprocess.STDOUT, preexec_fn=preexec_fn)
        self.procs.append(p)
        return p

    def ctl(self, cmd: str) -> dict:
        from omni_hil.tools import ctl

        return ctl.request(self.cfg, cmd, timeout_s=2.0)

    def status(self) -> dict:
        return self.ctl("status")["status"]

    def wait_status(self, pred, timeout_s: float = 20.0, what: str = "") -> dict:
        from omni_hil.tools import ctl

        end = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < end:
            try:
                last = self.status()
                if pred(last):
                    return last
            except ctl.NoDaemon:
                pass
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what or pred}: last status {last}")

    def publisher(self, key: str, connect: list[str]):
        """A second publisher on `key`, in a session of the test's connected to `connect`
        (one side's listener): what puts injected or malformed payloads in. Returns put."""
        from omni_hil.config import EndpointsConfig
        from omni_hil.runtime.transport import Link

        link = Link(self.cfg.transport, "daemon", EndpointsConfig(connect=list(connect), listen=[])).open()
        self.links.append(link)
        time.sleep(0.3)   # let the session come up before publishing
        return link.publisher(key, realtime=False)

    def watch_states(self) -> "StateWatcher":
        w = StateWatcher(self.cfg)
        self.links.append(w)
        return w

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
        for link in self.links:
            link.close()


class StateWatcher:
    """Subscribes to the device's state key and the daemon's command key (connected to
    both sides' listeners) and keeps (rx monotonic time, message) for each; states that
    do not decode (a test's own forgeries) are left out."""

    def __init__(self, cfg, endpoints=None, login=None):
        from omni_hil.protocol import wire
        from omni_hil.config import EndpointsConfig
        from omni_hil.runtime.transport import Link

        self.codec = wire.Codec.from_config(cfg)
        self.samples: list = []
        self.commands: list = []
        self._lock = threading.Lock()
        connect = list(cfg.transport.device.listen) + list(cfg.transport.daemon.listen)
        self.link = Link(cfg.transport, "daemon", endpoints or EndpointsConfig(connect=connect, listen=[]), login).open()
        keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.link.subscribe(keys.state, self._on)
        self.link.subscribe(keys.command, self._on_command)

    def _on(self, payload: bytes) -> None:
        from omni_hil.protocol import wire

        try:
            m = self.codec.decode_state(payload)
        except wire.WireError:
            return
        with self._lock:
            self.samples.append((time.monotonic(), m))

    def _on_command(self, payload: bytes) -> None:
        m = self.codec.decode_command(payload)
        with self._lock:
            self.commands.append((time.monotonic(), m))

    def since(self, t: float) -> list:
        with self._lock:
            return [(ts, m) for ts, m in self.samples if ts >= t]

    def commands_since(self, t: float) -> list:
        with self._lock:
            return [(ts, m) for ts, m in self.commands if ts >= t]

    def close(self) -> None:
        self.link.close()


def start_running(h: LoopHarness, attempts: int = 3) -> subprocess.Popen:
    """Daemon and emulator up, enabled and RUNNING for 50 cycles. A fault during the
    run-up (a stall of this machine) is reset and re-armed, up to ``attempts`` times.
    Returns the emulator's process (the daemon's is h.procs[0])."""
    h.start_daemon()
    emu = h.start_emulator()
    h.wait_status(lambda s: s["link_up"], what="link up")
    for _ in range(attempts):
        assert h.ctl("enable")["ok"]
        st = h.wait_status(lambda s: s["mode"] == "FAULT" or (s["mode"] == "RUNNING" and s["cycles_this_run"] > 50),
                           what="running")
        if st["mode"] == "RUNNING":
            return emu
        h.ctl("reset")
    raise AssertionError(f"could not run without a fault in {attempts} attempts: {st['faults']}")
