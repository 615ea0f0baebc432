"""The floor of the loop: a controller that does nothing, in the daemon's place.

``python -m omni_hil.tools.standin --config C --duration S`` answers every state at once
with a zero command (ENABLE off), through the daemon's own transport (``DaemonPort``) and
codec, and judges every cycle by the daemon's own rule (``misses.MissClassifier``,
``deadlines.TimingStats``), after the put, as the daemon's journal comes after its put.
What it does per state is what any controller in Python must do: a decode, an encode and
a put. So its misses and latencies are the floor that the daemon's are measured against
(``omni-hil bench``, section b: interleaved pairs). It prints one JSON line, the daemon's
summary fields, when the duration is over; the duration counts from the first state.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from omni_hil.config import OmniConfig, load_config
from omni_hil.control import safety
from omni_hil.control.metrics import json_safe
from omni_hil.daemon.deadlines import TimingStats
from omni_hil.daemon.misses import MissClassifier
from omni_hil.protocol import wire
from omni_hil.runtime import realtime, security
from omni_hil.runtime.transport import DaemonPort


class StandIn:
    """The per-state work of the stand-in: decode, encode, put; then the daemon's rule."""

    def __init__(self, cfg: OmniConfig, put):
        self.codec = wire.Codec.from_config(cfg)
        self.put = put
        self.stats = TimingStats()
        self.misses = MissClassifier(round(cfg.daemon.reply_deadline_periods * cfg.loop.period_ns), 1 << 30)
        self.cycles = 0
        self.rejected = 0
        self.first_rx_ns: int | None = None
        self._last_seq: int | None = None
        self._last_rx_ns: int | None = None

    def on_state(self, payload: bytes, rx_ns: int) -> None:
        try:
            m = self.codec.decode_state(payload)
        except wire.WireError:
            self.rejected += 1
            return
        self.put(self.codec.encode_command(m.seq, time.monotonic_ns(), safety.ZERO))
        done_ns = time.monotonic_ns()
        # the daemon's judgement, in its order (deadlines.DeadlineMonitor._running_sample)
        if self._last_seq is not None:
            gap = m.seq - self._last_seq - 1
            if gap > 0:
                self.stats.seq_gaps += gap
                self.misses.gap(m.seq, gap)
            self.stats.interval(rx_ns - self._last_rx_ns)
            self.misses.reply_fared(m)
            self.stats.reply_latency(m)
        else:
            self.first_rx_ns = rx_ns
        self.stats.seen(m)
        self.stats.compute.add_ns(done_ns - rx_ns)
        self.misses.replied(m.seq, done_ns - rx_ns, True)
        self._last_seq, self._last_rx_ns = m.seq, rx_ns
        self.cycles += 1

    def summary(self) -> dict:
        return {"cycles": self.cycles, "deadline_misses": self.misses.total,
                "deadline_misses_by_kind": self.misses.counts(), "seq_gaps": self.stats.seq_gaps,
                "rejected": self.rejected, "latency_us": self.stats.latency.summary(),
                "compute_us": self.stats.compute.summary(), "period_us": self.stats.period.summary(),
                "faults": []}


def run(cfg: OmniConfig, duration_s: float, first_state_timeout_s: float = 30.0) -> dict:
    rt = cfg.realtime
    notes = realtime.apply_os_settings(rt, rt.daemon_cpus, "standin")
    port = DaemonPort(cfg.transport, wire.keys(cfg.transport.key_prefix, cfg.transport.device_id),
                      security.login(cfg, "controller"))
    lock = threading.Lock()       # the daemon's lock, taken per state as the daemon takes it
    standin: StandIn | None = None
    try:
        port.open(lambda alive: None)
        standin = StandIn(cfg, port.put_command)

        def on_state(payload: bytes, rx_ns: int) -> None:
            with lock:
                standin.on_state(payload, rx_ns)

        realtime.prepare_loop(cfg.realtime)
        port.receive_states(on_state)
        end = time.monotonic() + first_state_timeout_s
        while standin.first_rx_ns is None:
            if time.monotonic() > end:
                raise RuntimeError(f"standin: no state within {first_state_timeout_s:g} s")
            time.sleep(0.01)
        time.sleep(duration_s)
        with lock:
            s = standin.summary()
    finally:
        port.close()
    s["os_settings"] = notes
    return s


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m omni_hil.tools.standin", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True)
    p.add_argument("--duration", type=float, required=True, help="seconds from the first state")
    a = p.parse_args(argv)
    print(json.dumps(json_safe(run(load_config(a.config), a.duration))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
