"""The floor of the loop: a controller that does nothing, in the daemon's place.

``python -m omni_hil.tools.standin --config C --duration S`` answers every state at once
with a zero command (ENABLE off), through the daemon's own transport (``DaemonPort``),
input gate and codec, and judges every cycle by the daemon's own rule (its
``DeadlineMonitor``), after the put, as the daemon's reply timing comes after its put.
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
from omni_hil.daemon.deadlines import DeadlineMonitor, Verdict
from omni_hil.daemon.input_gate import InputGate
from omni_hil.protocol import wire
from omni_hil.runtime import realtime, security
from omni_hil.runtime.transport import DaemonPort


class StandIn:
    """The per-state work of the stand-in: the daemon's input gate (decode, order, gaps),
    encode, put; then the daemon's deadline monitor on the state and on the reply. A fault
    the monitor would latch is counted and the run starts again at once, as the bench's
    operator re-arms the daemon (the stand-in has no stale timer: a stall is seen when the
    states resume)."""

    def __init__(self, cfg: OmniConfig, put):
        self.codec = wire.Codec.from_config(cfg)
        self.put = put
        self.gate = InputGate(self.codec, cfg.daemon.max_out_of_order_samples)
        self.timing = DeadlineMonitor(cfg)
        self.cycles = 0
        self.rejected: dict[str, int] = {}
        self.faults: list[dict] = []
        self.first_rx_ns: int | None = None
        self._answered = False            # a reply left in this run: the next state reports on it

    def _verdict(self, v: Verdict, t_ns: int) -> None:
        if v.fault is not None:
            self.faults.append({"t_mono_s": t_ns * 1e-9, "reason": str(v.fault)})
            self.timing.new_run()
            self.gate.new_run()
            self._answered = False

    def on_state(self, payload: bytes, rx_ns: int) -> None:
        a = self.gate.admit(payload, rx_ns, True)
        if a.msg is None:
            self.rejected[a.reject] = self.rejected.get(a.reject, 0) + 1    # type: ignore[index]
            return
        m = a.msg
        self.put(self.codec.encode_command(m.seq, time.monotonic_ns(), safety.ZERO))
        done_ns = time.monotonic_ns()
        if self.first_rx_ns is None:
            self.first_rx_ns = rx_ns
        answered, self._answered = self._answered, True
        self._verdict(self.timing.on_sample(m, rx_ns, a.gap, a.interval_ns, True, answered), rx_ns)
        self._verdict(self.timing.on_reply(m.seq, rx_ns, done_ns, True), done_ns)
        self.cycles += 1

    def summary(self) -> dict:
        t = self.timing
        return {"cycles": self.cycles, "deadline_misses": t.deadline_misses,
                "deadline_misses_by_kind": t.misses_by_kind, "seq_gaps": t.seq_gaps,
                "rejected": dict(self.rejected), "latency_us": t.latency.summary(),
                "compute_us": t.compute.summary(), "period_us": t.period.summary(),
                "stalls": t.stalls.summary(), "faults": list(self.faults)}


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
