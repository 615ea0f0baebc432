"""Two hosts on one machine: a device host (router and emulator) and a control host (the
daemon), each a network namespace, joined by a veth pair, with security on, as a lab with
a device PC and a control PC deploys it. The link between them is then cut and restored.
Skipped, with the reason, where network namespaces cannot be made (not root, no iproute2)."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest

from omni_hil.config import load_config
from omni_hil.tools.demo import write_config
from tests.support import CONFIGS, REPO
from tests.support.config import TOLERANT, make_config
from tests.support.credentials import write_credentials
from tests.support.guard import process_fixture

pytestmark = pytest.mark.process

PASSWORDS = {"controller": "mh-c", "device": "mh-b", "operator": "mh-o"}


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
@process_fixture
def hosts():
    if shutil.which("ip") is None:
        pytest.skip("no iproute2 'ip' command: cannot make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_SYS_ADMIN); run as root to test two hosts")
    tag = f"{os.getpid() % 10000}{random.randrange(100)}"
    dev, ctl = f"ohdev{tag}", f"ohctl{tag}"
    veth_dev, veth_ctl = f"ohd{tag}", f"ohc{tag}"
    net = random.randrange(1, 250)
    dev_ip, ctl_ip = f"10.203.{net}.1", f"10.203.{net}.2"
    made = []
    try:
        for ns in (dev, ctl):
            r = _ip("netns", "add", ns)
            if r.returncode != 0:
                pytest.skip(f"cannot make a network namespace here: {r.stderr.strip()}")
            made.append(ns)
        steps = [
            ("link", "add", veth_dev, "type", "veth", "peer", "name", veth_ctl),
            ("link", "set", veth_dev, "netns", dev), ("link", "set", veth_ctl, "netns", ctl),
            ("-n", dev, "addr", "add", f"{dev_ip}/30", "dev", veth_dev),
            ("-n", ctl, "addr", "add", f"{ctl_ip}/30", "dev", veth_ctl),
            ("-n", dev, "link", "set", veth_dev, "up"), ("-n", ctl, "link", "set", veth_ctl, "up"),
            ("-n", dev, "link", "set", "lo", "up"), ("-n", ctl, "link", "set", "lo", "up"),
        ]
        for s in steps:
            r = _ip(*s)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth link: ip {' '.join(s)}: {r.stderr.strip()}")
        yield {"dev": dev, "ctl": ctl, "dev_ip": dev_ip, "veth_dev": veth_dev}
    finally:
        for ns in made:
            _ip("netns", "del", ns)   # its processes are gone by then; the veth pair goes with it


class TwoHosts:
    def __init__(self, tmp, hosts):
        self.tmp, self.h = tmp, hosts
        ep = f"tcp/{hosts['dev_ip']}:7449"
        base = load_config(CONFIGS / "secure.yaml")
        credentials = write_credentials(tmp, base.security, PASSWORDS)
        self.cfg = make_config(base, **{
            "transport.daemon.connect": [ep], "transport.device.connect": [ep],
            "security.router.listen": [ep], **credentials,
            **TOLERANT,   # this VM's stalls; the cut below is 1.5 s
        })
        self.path = write_config(self.cfg, tmp / "config.yaml")
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, ns: str, *args: str) -> subprocess.Popen:
        env = dict(os.environ, PYTHONPATH=str(REPO), NO_COLOR="1")
        p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", *args, "--config", str(self.path)],
                             env=env, stdout=open(self.tmp / f"{name}.log", "w"), stderr=subprocess.STDOUT)
        self.procs[name] = p
        return p

    def ctl(self, request: str) -> dict | None:
        """omni-hil ctl on the control host."""
        r = subprocess.run(["ip", "netns", "exec", self.h["ctl"], sys.executable, "-m", "omni_hil.cli", "ctl",
                            request, "--config", str(self.path)], env=dict(os.environ, PYTHONPATH=str(REPO)),
                           capture_output=True, text=True, timeout=30)
        return json.loads(r.stdout) if r.stdout.strip() else None

    def wait(self, pred, what: str, timeout_s: float = 30.0) -> dict:
        end, last = time.monotonic() + timeout_s, None
        while time.monotonic() < end:
            reply = self.ctl("status")
            if reply is not None:
                last = reply["status"]
                if pred(last):
                    return last
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {what}: {last}")

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


@pytest.mark.slow     # two network namespaces, a TLS router and the whole loop: 11-14 s
def test_device_host_and_control_host_in_two_namespaces_through_a_secured_router(hosts, tmp_path):
    t = TwoHosts(tmp_path, hosts)
    try:
        t.start("router", hosts["dev"], "omni_hil.cli", "router")
        time.sleep(1.5)
        emulator = t.start("emulator", hosts["dev"], "device_emulator.cli")
        daemon = t.start("daemon", hosts["ctl"], "omni_hil.cli", "run", "--out", str(tmp_path / "out"))
        t.wait(lambda s: s["link_up"] and s["bridge_alive"], "the link across the hosts")
        assert t.ctl("enable")["ok"]
        t.wait(lambda s: s["mode"] == "RUNNING" and s["cycles_this_run"] > 200, "running across the hosts")

        # the cable between the hosts is pulled for 1.5 s, then plugged back
        assert _ip("-n", hosts["dev"], "link", "set", hosts["veth_dev"], "down").returncode == 0
        time.sleep(1.5)
        assert _ip("-n", hosts["dev"], "link", "set", hosts["veth_dev"], "up").returncode == 0
        st = t.wait(lambda s: s["mode"] == "FAULT" and s["link_up"], "FAULT, and the link back")
        assert st["fault"] == "stale_input", st["faults"]
        assert t.ctl("enable")["ok"] is False               # latched until reset
        assert t.ctl("reset")["ok"] and t.ctl("enable")["ok"]
        t.wait(lambda s: s["mode"] == "RUNNING" and s["cycles_this_run"] > 100, "re-armed across the hosts")

        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=20) == 0
        emulator.send_signal(signal.SIGTERM)
        assert emulator.wait(timeout=20) == 0
        report = json.loads((tmp_path / "emulator.log").read_text().strip().splitlines()[-1])
        # the device zeroed the torque itself while the cable was out: ~1.5 s of ticks
        assert report["watchdog_ticks"] >= 0.5 * 1.5 * t.cfg.loop.rate_hz, report
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert [tr["to"] for tr in summary["transitions"]].count("RUNNING") == 2
        assert summary["faults"][0]["reason"] == "stale_input"
    finally:
        t.close()
