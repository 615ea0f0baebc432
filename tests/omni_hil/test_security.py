"""Security: the daemon and the emulator as Zenoh clients of a real router process
(``omni-hil router``) with users, passwords and access control; rogue clients that
forge torque commands and device states; the router killed and restarted."""

from __future__ import annotations

import json
import re
import shutil
import signal
import struct
import subprocess
import sys
import time

import pytest

from omni_hil.runtime import security
from omni_hil.protocol import wire
from omni_hil.config import ConfigError, EndpointsConfig, with_overrides
from omni_hil.tools.demo import write_config
from omni_hil.runtime.transport import Link, TransportError
from tests.support.cli import run_cli
from tests.support.config import TOLERANT, make_config
from tests.support.credentials import write_credentials
from tests.support.factory import closing_factory
from tests.support.faults import assert_rearm_without_a_step, assert_zero_after, stop_and_read_log
from tests.support.guard import process_fixture
from tests.support.harness import LoopHarness, StateWatcher
from tests.support.net import free_port

pytestmark = pytest.mark.process

PASSWORDS = {"controller": "c0ntr0l-pw", "device": "br1dge-pw", "operator": "0perat0r-pw"}
FORGED_NM = (0.123456789, -0.123456789, 0.0987654321)


def make_certificates(d, names, ca_name: str = "ca") -> None:
    """A CA and, for each name, a key and a certificate it signs (CN = name, valid for
    127.0.0.1 and localhost), with openssl."""
    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True)

    run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-days", "2",
        "-subj", f"/CN=omni-hil test {ca_name}", "-keyout", str(d / f"{ca_name}.key"), "-out", str(d / f"{ca_name}.pem"))
    (d / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n")
    for n in names:
        run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-subj", f"/CN={n}",
            "-keyout", str(d / f"{n}.key"), "-out", str(d / f"{n}.csr"))
        run("x509", "-req", "-in", str(d / f"{n}.csr"), "-CA", str(d / f"{ca_name}.pem"), "-CAkey",
            str(d / f"{ca_name}.key"), "-CAcreateserial", "-days", "2", "-extfile", str(d / "san.cnf"),
            "-out", str(d / f"{n}.pem"))


class SecureHarness(LoopHarness):
    """LoopHarness behind a router: both sides clients of it, neither listening; users
    file, password files and (with tls) certificates written here; the router is procs[0]."""

    def __init__(self, tmp_path, cfg, audit: bool = False, tls: bool = False):
        super().__init__(tmp_path, cfg)
        self.tls = tls
        self.router_ep = f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_port()}"
        sec = self.cfg.security
        users = {r: getattr(sec, r).user for r in security.ROLES}
        credentials = write_credentials(tmp_path, sec, PASSWORDS)
        tls_files = {}
        if tls:
            make_certificates(tmp_path, ["router", *users.values(), "mallory"])
            make_certificates(tmp_path, ["outsider"], ca_name="other-ca")
            tls_files = {"security.tls": True, "security.ca_file": str(tmp_path / "ca.pem"),
                         "security.router.cert_file": str(tmp_path / "router.pem"),
                         "security.router.key_file": str(tmp_path / "router.key"),
                         **{f"security.{r}.cert_file": str(tmp_path / f"{users[r]}.pem") for r in security.ROLES},
                         **{f"security.{r}.key_file": str(tmp_path / f"{users[r]}.key") for r in security.ROLES}}
        self.cfg = with_overrides(self.cfg, {
            "transport.mode": "client",
            "transport.daemon.connect": [self.router_ep], "transport.daemon.listen": [],
            "transport.device.connect": [self.router_ep], "transport.device.listen": [],
            "security.enabled": True,
            "security.router.listen": [self.router_ep],
            **credentials,
            **tls_files,
        })
        self.cfg_path = write_config(self.cfg, tmp_path / "config.yaml")
        self.audit = audit

    def start_router(self, name: str = "router") -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "a")
        p = subprocess.Popen([sys.executable, "-m", "omni_hil.cli", "router", "--config", str(self.cfg_path),
                              *(["--audit"] if self.audit else [])],
                             env=self._env({"NO_COLOR": "1"}), stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        deadline = time.monotonic() + 20
        while "listening on" not in (self.tmp / f"{name}.log").read_text():
            assert p.poll() is None and time.monotonic() < deadline, (self.tmp / f"{name}.log").read_text()
            time.sleep(0.05)
        return p

    def login(self, user: str | None, password: str | None, cert: str | None = None, ca: str = "ca") -> dict:
        """Zenoh login entries for a test client: a user and password (or none), and with
        tls the named certificate (or none) and the CA it trusts."""
        entries: dict = {} if user is None else {"transport/auth/usrpwd": {"user": user, "password": password}}
        if self.tls:
            t = {"root_ca_certificate": str(self.tmp / f"{ca}.pem")}
            if cert is not None:
                t |= {"connect_certificate": str(self.tmp / f"{cert}.pem"),
                      "connect_private_key": str(self.tmp / f"{cert}.key"), "enable_mtls": True}
            entries["transport/link/tls"] = t
        return entries

    def watcher(self, role: str = "operator") -> StateWatcher:
        user = getattr(self.cfg.security, role).user
        w = StateWatcher(self.cfg, EndpointsConfig(connect=[self.router_ep], listen=[]),
                         login=self.login(user, PASSWORDS[role], cert=user))
        self.links.append(w)
        return w

    def client(self, user: str | None, password: str | None, cert: str | None = "<user>") -> Link:
        """A Zenoh client of the router; with tls it presents the certificate named like
        its user unless told another (None: none)."""
        link = Link(self.cfg.transport, "daemon", EndpointsConfig(connect=[self.router_ep], listen=[]),
                    self.login(user, password, user if cert == "<user>" else cert)).open()
        self.links.append(link)
        return link

    def router_log(self) -> str:
        return re.sub(r"\x1b\[[0-9;]*m", "", (self.tmp / "router.log").read_text())


@pytest.fixture
@process_fixture
def secure(tmp_path):
    def build(audit: bool = False, tls: bool = False, **dotted) -> SecureHarness:
        return SecureHarness(tmp_path, make_config(**dotted), audit, tls)

    yield from closing_factory(build)


def test_the_router_config_denies_by_default_and_lets_each_role_only_its_own_puts(cfg, tmp_path):
    users = tmp_path / "u.txt"
    users.write_text("omni-controller:a\nomni-bridge:b\nomni-operator:c\n")
    c = with_overrides(cfg, {"transport.mode": "client", "transport.daemon.listen": [], "transport.device.listen": [],
                             "transport.device.connect": ["tcp/127.0.0.1:7449"],
                             "transport.daemon.connect": ["tcp/127.0.0.1:7449"],
                             "security.enabled": True, "security.router.users_file": str(users)})
    acl = security.router_config(c)["access_control"]
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    k = wire.keys(c.transport.key_prefix, c.transport.device_id)

    def may_put_in(role: str) -> set[str]:
        pol = next(p for p in acl["policies"] if p["subjects"] == [role])
        return {key for rid in pol["rules"] for key in rules[rid]["key_exprs"]
                if rules[rid]["messages"] == ["put"] and rules[rid]["flows"] == ["ingress"]}

    assert may_put_in("controller") == {k.command, k.status}
    assert may_put_in("device") == {k.state}
    assert may_put_in("operator") == set()
    # with tls: every subject needs the certificate's common name as well, and the router mutual TLS
    for name in ("ca.pem", "router.pem", "router.key"):
        (tmp_path / name).write_text("-")
    t = with_overrides(c, {"security.tls": True, "security.ca_file": str(tmp_path / "ca.pem"),
                           "security.router.cert_file": str(tmp_path / "router.pem"),
                           "security.router.key_file": str(tmp_path / "router.key"),
                           "security.router.listen": ["tls/127.0.0.1:7449"],
                           "transport.device.connect": ["tls/127.0.0.1:7449"],
                           "transport.daemon.connect": ["tls/127.0.0.1:7449"]})
    rc = security.router_config(t)
    assert rc["transport"]["link"]["tls"]["enable_mtls"] is True
    assert all(sub["cert_common_names"] == sub["usernames"] for sub in rc["access_control"]["subjects"])
    with pytest.raises(ConfigError, match="tls/ endpoints everywhere"):
        with_overrides(t, {"transport.daemon.connect": ["tcp/127.0.0.1:7449"]})
    # a users file without a role's user, or a security config that leaves a listener open
    users.write_text("omni-controller:a\n")
    with pytest.raises(security.SecurityError, match="no line for omni-bridge, omni-operator"):
        security.router_config(c)
    res = run_cli("omni_hil.cli", "check-config", "--set", "security.enabled=true")
    assert res.returncode == 2 and "transport.mode: client" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_a_missing_password_file_is_a_clear_error_and_opens_nothing(secure, tmp_path):
    h = secure()
    (tmp_path / "controller.password").unlink()
    res = run_cli("omni_hil.cli", "run", "--config", str(h.cfg_path), "--out", str(tmp_path / "o"), timeout=60)
    assert res.returncode == 2
    assert "security.controller.password_file: cannot read" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("tls", [False, True], ids=["password", "password+mTLS"])
def test_rogue_clients_move_nothing_and_their_attempts_are_logged(secure, tmp_path, tls):
    if tls and shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    # timing is not this test's subject: the router's audit log slows every hop, so late
    # replies must not fault the run (a forged state would, by its clock or sequence)
    h = secure(audit=True, tls=tls, **{**TOLERANT, "daemon__max_consecutive_misses": 100_000})
    h.start_router()
    trace = tmp_path / "applied.txt"
    watcher = h.watcher()
    h.start_daemon()
    h.start_emulator("--trace", str(trace))
    h.wait_status(lambda s: s["link_up"], what="link up through the router")
    assert h.ctl("enable")["ok"]
    h.wait_status(lambda s: s["mode"] == "RUNNING" and s["cycles_this_run"] > 50, what="running")

    # 1. no credentials, a wrong password, an unknown user: no session at all
    for user, pw in ((None, None), ("omni-operator", "guess"), ("mallory", "x")):
        with pytest.raises(TransportError):
            h.client(user, pw)
    if tls:   # the right password, but no certificate, or one the CA did not sign: no link
        for cert in (None, "outsider"):
            with pytest.raises(TransportError):
                h.client("omni-operator", PASSWORDS["operator"], cert=cert)

    # 2. known users, wrong keys: the operator forges both; the bridge's identity puts
    #    commands, the controller's puts states
    keys = wire.keys(h.cfg.transport.key_prefix, h.cfg.transport.device_id)
    codec = wire.Codec.from_config(h.cfg)
    rogues = {r: h.client(getattr(h.cfg.security, r).user, PASSWORDS[r]) for r in security.ROLES}
    mallory_heard: list[bytes] = []
    if tls:   # a certificate of the lab's CA, but not the operator's, with the operator's password
        rogues["mallory"] = h.client("omni-operator", PASSWORDS["operator"], cert="mallory")
        # an operator may read the states; this is no operator (its own forgeries, delivered
        # inside its own session, are left out)
        rogues["mallory"].subscribe(keys.state, lambda b: None if b[40:52] == struct.pack("<3i", 900, 900, 900)
                                    else mallory_heard.append(b))
    time.sleep(0.5)
    before = h.status()
    put_cmd = {r: rogues[r].publisher(keys.command) for r in ("operator", "device", "mallory") if r in rogues}
    put_state = {r: rogues[r].publisher(keys.state) for r in ("operator", "controller", "mallory") if r in rogues}
    from omni_hil.control import safety

    forged = safety.Command(FORGED_NM, True)   # built here only to forge: a rogue has its own encoder
    for _ in range(100):
        last = watcher.samples[-1][1]
        for put in put_cmd.values():
            put(codec.encode_command(last.seq, time.monotonic_ns(), forged))
            put(codec.encode_command(last.seq + 1, time.monotonic_ns(), forged))
        ahead = last._replace(seq=last.seq + 3, device_time_ns=last.device_time_ns + 10**10, counts=(900, 900, 900))
        for put in put_state.values():
            put(codec.encode_state(ahead))
        time.sleep(0.01)
    time.sleep(0.5)
    st = h.status()
    # the daemon saw no forged state: no fault, nothing rejected, no clock jump, no gap
    assert st["mode"] == "RUNNING" and st["fault"] is None, st["faults"]
    assert st["rejected"] == before["rejected"] == {}
    # the device applied no forged torque, and no operator saw one go by
    h.procs[2].send_signal(signal.SIGTERM)   # the emulator: flush its trace
    h.procs[2].wait(timeout=15)
    # every sequence gap the daemon saw is a tick the device itself skipped (a stall of this
    # machine), none a forged sample ahead in sequence
    report = json.loads((h.tmp / "emulator.log").read_text().strip().splitlines()[-1])
    assert st["seq_gaps"] - before["seq_gaps"] <= report["skipped_ticks"]
    applied = [float.fromhex(x) for line in trace.read_text().splitlines() for x in line.split()[1:]]
    assert len(applied) > 3 * 100 and not any(t in FORGED_NM for t in applied)
    assert not any(m.torque_nm == FORGED_NM for _, m in watcher.commands)
    assert not any(m.counts == (900, 900, 900) for _, m in watcher.samples)
    assert mallory_heard == [] and len(watcher.samples) > 100   # the CN must match the user, or nothing
    # and the router says who tried what
    log = h.router_log()
    assert "Invalid password" in log
    for user, key in (("omni-operator", keys.command), ("omni-operator", keys.state),
                      ("omni-bridge", keys.command), ("omni-controller", keys.state)):
        assert re.search(rf"Username\({user}\).*is unauthorized to Put \(ingress\) on {re.escape(key)}", log), (user, key)
    # (the lab certificate with another's password matches no subject at all: Zenoh 1.10
    # denies such a session everything without a log line; its forgeries went nowhere above)


def test_router_killed_and_restarted_faults_the_daemon_and_rearms_without_a_step(secure):
    h = secure(**TOLERANT)
    router = h.start_router()
    watcher = h.watcher()
    _running_behind(h)
    t_kill = time.monotonic()
    router.send_signal(signal.SIGKILL)
    router.wait()
    # the daemon hears nothing: stale; the device hears nothing: its watchdog
    st = _status_eventually(h, lambda s: s["mode"] == "FAULT", "FAULT", after_router=lambda: h.start_router("router2"))
    assert st["fault"] == "stale_input", st["faults"]
    h.wait_status(lambda s: s["link_up"], what="link up again through the restarted router")
    time.sleep(0.5)
    fresh = watcher.since(time.monotonic() - 0.4)
    assert fresh and not any(m.flags & wire.FLAG_TORQUE_ON for _, m in fresh)
    assert any(m.flags & wire.FLAG_WATCHDOG for _, m in fresh) or all(not m.flags & wire.FLAG_TORQUE_ON for _, m in fresh)
    assert_zero_after(watcher, t_kill + 1.0, settle_s=0.1)
    assert_rearm_without_a_step(h, watcher)
    stop_and_read_log(h, "stale_input", daemon=h.procs[1])


def _running_behind(h) -> None:
    h.start_daemon()
    h.start_emulator()
    h.wait_status(lambda s: s["link_up"], what="link up")
    assert h.ctl("enable")["ok"]
    h.wait_status(lambda s: s["mode"] == "RUNNING" and s["cycles_this_run"] > 50, what="running")


def _status_eventually(h, pred, what: str, after_router) -> dict:
    """With the router gone nobody can ask the daemon: restart it, then ask."""
    time.sleep(1.0)
    after_router()
    return h.wait_status(pred, timeout_s=20.0, what=what)


def test_the_loop_runs_through_the_router_over_tls_with_low_latency(secure):
    """transport.low_latency with security: the router's links to both sides open the
    low-latency transport too (router_config), and the loop runs through it."""
    h = secure(tls=True, transport__low_latency=True, **TOLERANT)
    assert security.router_config(h.cfg)["transport"]["unicast"] == {"lowlatency": True, "qos": {"enabled": False}}
    h.start_router()
    _running_behind(h)
    st = h.wait_status(lambda s: s["cycles_this_run"] > 200, what="200 cycles")
    assert st["mode"] == "RUNNING" and not st["fault"]
