"""``omni-hil conformance``: plays the controller against a running device side (the
emulator, omni-bridge, or anyone's bridge) and checks it against the contract
(docs/wire-protocol.md), one clause at a time. It sends only zero torques (ENABLE on or off), so it
is safe on a real arm; no daemon may run on the same device id meanwhile.

Each clause scripts how the tester answers the states (``Tester.policy``) and judges
the states that come back. The result is one row per clause, pass or fail with what was
seen; the exit code is 0 only if every clause passed.
"""

from __future__ import annotations

import struct
import threading
import time
from typing import Callable, NamedTuple

from omni_hil.control import safety
from omni_hil.runtime import security
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.types import ZERO3
from omni_hil.runtime.transport import Link


class Clause(NamedTuple):
    name: str
    ok: bool
    detail: str


class Rx(NamedTuple):
    rx_ns: int
    raw: bytes
    msg: wire.StateMsg | None     # None when it did not decode
    error: str


Policy = Callable[[Rx], "list[bytes] | None"]


class Tester:
    """A controller stand-in: every state is kept with its receive time and answered by
    the current policy, right on the receiving thread (as the daemon does)."""

    def __init__(self, cfg: OmniConfig):
        self.cfg = cfg
        self.codec = wire.Codec.from_config(cfg)
        self.keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
        self.period_ns = cfg.loop.period_ns
        self.rx: list[Rx] = []
        self._lock = threading.Lock()
        self.policy: Policy = lambda rx: None
        self.device_alive = False
        self._link: Link | None = None
        self._put: Callable[[bytes], None] = lambda data: None

    def open(self) -> "Tester":
        self._link = Link(self.cfg.transport, "daemon", login=security.login(self.cfg, "controller")).open()
        self._put = self._link.publisher(self.keys.command)
        self._link.watch_liveliness(self.keys.alive_device, self._on_alive)
        self._link.token(self.keys.alive_controller)
        self._link.subscribe(self.keys.state, self._on_state)
        return self

    def close(self) -> None:
        if self._link is not None:
            self._link.close()

    def _on_alive(self, alive: bool) -> None:
        self.device_alive = alive

    def _on_state(self, payload: bytes) -> None:
        now = time.monotonic_ns()
        try:
            rx = Rx(now, payload, self.codec.decode_state(payload), "")
        except wire.WireError as exc:
            rx = Rx(now, payload, None, str(exc))
        with self._lock:
            self.rx.append(rx)
            out = self.policy(rx)
        for data in out or ():
            self._put(data)

    def put(self, data: bytes) -> None:
        self._put(data)

    def command(self, answers_seq: int, enable: bool) -> bytes:
        cmd = safety.ZERO if not enable else safety.Command(ZERO3, True)
        return self.codec.encode_command(answers_seq, time.monotonic_ns(), cmd)

    def collect(self, seconds: float, policy: Policy | None = None) -> list[Rx]:
        """The states received over the next `seconds`, answered by `policy` meanwhile."""
        with self._lock:
            if policy is not None:
                self.policy = policy
            start = len(self.rx)
        time.sleep(seconds)
        with self._lock:
            return self.rx[start:]

    def wait_for_states(self, timeout_s: float) -> None:
        """Until states come (or timeout_s: the first clause then says none came)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and len(self.rx) < 5:
            time.sleep(0.02)

    def last(self) -> Rx | None:
        with self._lock:
            return self.rx[-1] if self.rx else None


def _states(rxs: list[Rx]) -> list[wire.StateMsg]:
    return [r.msg for r in rxs if r.msg is not None]


def _answer(t: Tester, enable: bool) -> Policy:
    return lambda rx: [t.command(rx.msg.seq, enable)] if rx.msg is not None else None


# Malformed commands, each a byte string the device must reject and count.
def malformed_commands(t: Tester, seq: int) -> list[tuple[str, bytes]]:
    good = t.command(seq, False)
    nan = t.codec.encode_command(seq, 0, safety.ZERO)
    nan = nan[:40] + struct.pack("<d", float("nan")) + nan[48:]
    other = wire.Codec.from_config(t.cfg, "not-" + t.cfg.transport.device_id[:12]).encode_command(
        seq, 0, safety.ZERO)
    return [
        ("short", good[:-1]), ("long", good + b"\0"), ("magic", b"XMNI" + good[4:]),
        ("version", good[:4] + struct.pack("<H", 2) + good[6:]), ("kind", good[:6] + struct.pack("<H", 1) + good[8:]),
        ("device_id", other), ("non_finite", nan), ("flags", good[:64] + struct.pack("<I", 0x80) + good[68:]),
        ("reserved", good[:68] + struct.pack("<I", 1)),
        ("unsent_state", t.command(seq + 1_000_000, True)),
    ]


def _stream(t: Tester, clause) -> bool | None:
    """States at the rate, all valid."""
    cfg, period_s = t.cfg, t.period_ns * 1e-9
    tol = cfg.safety.device_time_tolerance_periods
    t.collect(max(0.5, 20 * period_s), _answer(t, False))      # warm up: answered, not judged
    rxs = t.collect(max(1.0, 100 * period_s))
    bad = [r.error for r in rxs if r.msg is None]
    clause("states decode (layout, magic, version, kind, device id, counts, time, flags, reserved)",
           rxs and not bad, f"{len(rxs)} states, {len(bad)} rejected {sorted(set(bad))}")
    ms = _states(rxs)
    if len(ms) < 10:
        clause("a device side answers", False, f"only {len(ms)} valid states in {max(1.0, 100 * period_s):.1f} s")
        return False
    span_s = (rxs[-1].rx_ns - rxs[0].rx_ns) * 1e-9
    steps = ms[-1].seq - ms[0].seq
    rate = steps / span_s if span_s > 0 else 0.0
    clause("one state per period at loop.rate_hz", abs(rate - cfg.loop.rate_hz) <= 0.05 * cfg.loop.rate_hz,
           f"{rate:.1f} Hz by seq over {span_s:.2f} s (loop.rate_hz {cfg.loop.rate_hz:g})")
    diffs = [b.seq - a.seq for a, b in zip(ms, ms[1:])]
    clause("seq +1 per state (a gap: lost periods; never back)", all(d >= 1 for d in diffs) and
           sum(d == 1 for d in diffs) >= 0.95 * len(diffs),
           f"{sum(d == 1 for d in diffs)}/{len(diffs)} steps of +1, min step {min(diffs)}")
    clock = [abs((b.device_time_ns - a.device_time_ns) - (b.seq - a.seq) * t.period_ns) / t.period_ns
             for a, b in zip(ms, ms[1:])]
    clause("device time advances one period per seq step", max(clock) <= tol,
           f"largest deviation {max(clock):.3f} periods (tolerance {tol:g})")
    clause("liveliness token alive/bridge", t.device_alive, t.keys.alive_device)


def _fresh_disabled(t: Tester, clause) -> bool | None:
    """A fresh disabled command: no watchdog, no torque, applied seq and latency."""
    period_s = t.period_ns * 1e-9
    # Judged on the states whose previous state was answered in time (applied_cmd_seq is
    # seq − 1): a stall of this tester's machine must not fail the device.
    ms = _states(t.collect(max(0.5, 30 * period_s), _answer(t, False)))[5:]
    timely = [m for m in ms if m.applied_cmd_seq == m.seq - 1]
    clause("applied_cmd_seq is the answered seq (the state before, when answered in time)",
           len(timely) >= 0.8 * len(ms) > 0, f"{len(timely)}/{len(ms)} states report the previous seq")
    clause("fresh command, ENABLE off: WATCHDOG and TORQUE_ON clear",
           timely and all(not m.flags & (wire.FLAG_WATCHDOG | wire.FLAG_TORQUE_ON) for m in timely),
           f"flags seen {sorted({m.flags for m in timely})} in {len(timely)} states answered in time")
    lat = [m.applied_cmd_latency_ns for m in ms]
    clause("applied_cmd_latency_ns: state sent -> command received, 0 <= latency < one period when in time",
           lat and min(lat) >= 0 and sorted(lat)[len(lat) // 2] < t.period_ns,
           f"min {min(lat) / 1e3:.0f} us, median {sorted(lat)[len(lat) // 2] / 1e3:.0f} us" if lat else "none")


def _fresh_enabled(t: Tester, clause) -> bool | None:
    """A fresh enabled command (zero torque)."""
    period_s = t.period_ns * 1e-9
    ms = _states(t.collect(max(0.5, 30 * period_s), _answer(t, True)))[5:]
    timely = [m for m in ms if m.applied_cmd_seq == m.seq - 1]
    clause("fresh command, ENABLE on: TORQUE_ON set, WATCHDOG clear",
           len(timely) >= 0.5 * len(ms) > 0 and
           all(m.flags & wire.FLAG_TORQUE_ON and not m.flags & wire.FLAG_WATCHDOG for m in timely),
           f"flags seen {sorted({m.flags for m in timely})} in {len(timely)}/{len(ms)} states answered in time")


def _watchdogs(t: Tester, clause) -> bool | None:
    """Watchdog, ENABLE on and off."""
    period_s = t.period_ns * 1e-9
    watchdog_s = t.cfg.device.watchdog_periods * period_s
    for enable in (True, False):
        t.collect(max(0.3, 20 * period_s), _answer(t, enable))
        stop_ns = time.monotonic_ns()
        rxs = t.collect(watchdog_s + max(0.3, 20 * period_s), lambda rx: None)
        due = stop_ns + round((watchdog_s + 2 * period_s) * 1e9)
        after = [r.msg for r in rxs if r.msg is not None and r.rx_ns >= due]
        first_wd = next((r.rx_ns for r in rxs if r.msg is not None and r.msg.flags & wire.FLAG_WATCHDOG), None)
        clause(f"watchdog, ENABLE {'on' if enable else 'off'}: no command for watchdog_periods -> WATCHDOG, no TORQUE_ON",
               after and all(m.flags & wire.FLAG_WATCHDOG and not m.flags & wire.FLAG_TORQUE_ON for m in after),
               f"WATCHDOG after {((first_wd - stop_ns) * 1e-6) if first_wd else float('nan'):.1f} ms "
               f"(watchdog {watchdog_s * 1e3:.1f} ms)")


def _newest(t: Tester, clause) -> bool | None:
    """Newest by seq: an older command after a newer one is not applied, and is late."""
    period_s = t.period_ns * 1e-9
    t.collect(max(0.3, 20 * period_s), _answer(t, True))
    base = t.last()
    late0 = base.msg.late_commands if base and base.msg else 0
    def newer_then_older(rx: Rx) -> list[bytes] | None:
        if rx.msg is None:
            return None
        return [t.command(rx.msg.seq, True), t.command(rx.msg.seq - 1, False)]
    ms = _states(t.collect(max(0.3, 20 * period_s), newer_then_older))[3:]
    kept = [m for m in ms if m.flags & wire.FLAG_TORQUE_ON and m.applied_cmd_seq == m.seq - 1]
    clause("newest = highest answered seq: an older command arriving later is not applied",
           len(kept) >= 0.8 * len(ms) > 0, f"{len(kept)}/{len(ms)} states kept the newer, enabled command")
    grew = (ms[-1].late_commands - late0) if ms else 0
    clause("late_commands counts a command answering an older state than the newest published",
           grew >= len(ms), f"+{grew} late over {len(ms)} states, each with one old command")


def _late(t: Tester, clause) -> bool | None:
    """Late: each command sent after the next state."""
    period_s = t.period_ns * 1e-9
    t.collect(max(0.3, 20 * period_s), _answer(t, False))
    held: list[int] = []
    def one_behind(rx: Rx) -> list[bytes] | None:
        if rx.msg is None:
            return None
        held.append(rx.msg.seq)
        return [t.command(held[-2], False)] if len(held) >= 2 else None
    base = t.last()
    late0 = base.msg.late_commands if base and base.msg else 0
    ms = _states(t.collect(max(0.3, 20 * period_s), one_behind))
    n_sent = max(0, len(held) - 1)
    grew = (ms[-1].late_commands - late0) if ms else 0
    clause("late_commands counts a command that arrives after the next state, once each",
           n_sent > 0 and n_sent - 2 <= grew <= n_sent + 1, f"+{grew} late for {n_sent} commands sent one state late")


def _rejects(t: Tester, clause) -> bool | None:
    """Malformed commands and one answering an unsent state: rejected, counted, not acted on."""
    period_s = t.period_ns * 1e-9
    t.collect(max(0.3, 20 * period_s), _answer(t, False))
    base = t.last()
    assert base is not None and base.msg is not None
    rej0, seq0 = base.msg.rejected_commands, base.msg.seq
    bad = malformed_commands(t, seq0)
    t.policy = lambda rx: None
    for _, data in bad:
        # one a period, as a daemon puts: a burst on a congestion-control-DROP publisher
        # lost some on a loaded host, and the count came out short
        t.put(data)
        time.sleep(period_s)
    ms = _states(t.collect(max(0.3, 10 * period_s)))
    got = (ms[-1].rejected_commands - rej0) if ms else 0
    clause("malformed commands and one answering an unsent state are rejected and counted",
           got == len(bad), f"+{got} rejected for {len(bad)} sent ({', '.join(k for k, _ in bad)})")
    clause("a rejected command is never acted on (no TORQUE_ON, applied_cmd_seq not beyond the last answer)",
           ms and all(not m.flags & wire.FLAG_TORQUE_ON and m.applied_cmd_seq <= seq0 for m in ms),
           f"applied_cmd_seq seen {sorted({m.applied_cmd_seq for m in ms})[-3:]}")
    t.policy = _answer(t, False)


# The clauses, in order; a group returning False ends the run (no device side answers).
CLAUSE_GROUPS = (_stream, _fresh_disabled, _fresh_enabled, _watchdogs, _newest, _late, _rejects)


def run_clauses(t: Tester) -> list[Clause]:
    out: list[Clause] = []

    def clause(name: str, ok: bool, detail: str) -> None:
        out.append(Clause(name, bool(ok), detail))

    for group in CLAUSE_GROUPS:
        if group(t, clause) is False:
            break
    return out


def run(cfg: OmniConfig, print_row: Callable[[Clause], None]) -> list[Clause]:
    t = Tester(cfg).open()
    try:
        t.wait_for_states(5.0)      # the session and the device side find each other
        results = run_clauses(t)
        t.collect(max(0.1, 5 * t.period_ns * 1e-9), _answer(t, False))   # leave it with "disabled"
    finally:
        t.close()
    for c in results:
        print_row(c)
    return results
