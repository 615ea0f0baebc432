"""omni-bridge as a real process on the fake HD library, beside a real daemon (the
``bridge_loop`` fixture of tests/omni_bridge/conftest.py makes them)."""

from __future__ import annotations

import json
import subprocess
import sys

from .fakehd import Control
from .harness import LoopHarness


class BridgeHarness(LoopHarness):
    """LoopHarness whose device side is omni-bridge on the fake HD library."""

    def __init__(self, tmp_path, cfg):
        super().__init__(tmp_path, cfg)
        self.fake = Control(tmp_path / "fakehd.ctl")
        self.bridge_log = tmp_path / "bridge.log"

    def start_bridge(self, *args: str, env: dict | None = None, stdin: str | None = None) -> subprocess.Popen:
        """omni-bridge with this config; ``stdin``: what the operator types (then end of
        input), else nothing (end of input at once)."""
        log = open(self.bridge_log, "a")
        p = subprocess.Popen([sys.executable, "-m", "omni_bridge.cli", "--config", str(self.cfg_path), *args],
                             env=self._env({"FAKEHD_CONTROL": str(self.fake.path), **(env or {})}), stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.PIPE)
        p.stdin.write((stdin or "").encode())
        p.stdin.close()
        self.procs.append(p)
        return p

    def bridge_report(self) -> dict:
        """The JSON line the bridge printed at exit."""
        lines = [ln for ln in self.bridge_log.read_text().splitlines() if ln.startswith("{")]
        return json.loads(lines[-1])

    def running(self, timeout_s: float = 20.0) -> dict:
        """Link up, enable, and wait for RUNNING."""
        self.wait_status(lambda s: s["link_up"], what="link up")
        assert self.ctl("enable")["ok"]
        return self.wait_status(lambda s: s["mode"] == "RUNNING", timeout_s, "RUNNING")

    def close(self) -> None:
        super().close()
        self.fake.close()
