"""The fake HD library, built once per session, and a harness that runs omni-bridge on it
beside a real daemon (tests/conftest.py's LoopHarness)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import LoopHarness

from omni_bridge.fakelib import build

from .fakehd import Control


@pytest.fixture(scope="session")
def fake_hd_lib(tmp_path_factory):
    out = build(tmp_path_factory.mktemp("fakehd"))
    if isinstance(out, str):
        pytest.skip(f"the fake OpenHaptics library cannot be built: {out}")
    return out


class BridgeHarness(LoopHarness):
    """LoopHarness whose device side is omni-bridge on the fake HD library."""

    def __init__(self, tmp_path, lib, overrides=None):
        super().__init__(tmp_path, {"bridge.library": str(lib), **(overrides or {})})
        self.fake = Control(tmp_path / "fakehd.ctl")
        self.bridge_log = tmp_path / "bridge.log"

    def start_bridge(self, *args: str, env: dict | None = None) -> subprocess.Popen:
        log = open(self.bridge_log, "a")
        p = subprocess.Popen([sys.executable, "-m", "omni_bridge.cli", "--config", str(self.cfg_path), *args],
                             env=self._env({"FAKEHD_CONTROL": str(self.fake.path), **(env or {})}), stdout=log,
                             stderr=subprocess.STDOUT)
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


@pytest.fixture
def bridge_loop(tmp_path, fake_hd_lib):
    harnesses: list[BridgeHarness] = []

    def make(**dotted) -> BridgeHarness:
        h = BridgeHarness(tmp_path, fake_hd_lib, {k.replace("__", "."): v for k, v in dotted.items()})
        harnesses.append(h)
        return h

    yield make
    for h in harnesses:
        h.close()
