"""``omni-hil run --profile``: where a cycle's time goes, stage by stage.

``instrument(daemon)`` wraps the daemon's parts (on the instances, nothing in the
classes), so a daemon without ``--profile`` runs the same code with no timing in it. Per
cycle, on the transport's receive thread:

- ``receive``: from the transport's callback (the receive time) to the cycle holding the
  daemon's lock (it waits while the main thread serves ctl, the timer or status);
- ``decode``: the input gate (decode, validation, order);
- ``deadlines``: the deadline monitor, on the state and on the reply;
- ``step``: the control step (estimator, law, safety);
- ``core``: all of ``DaemonCore.on_state`` (decode, deadlines before the step, the step,
  the mode controller, the summary's accumulator);
- ``encode``, ``put``: the command's bytes, and the transport's put;
- ``journal``: the cycle's record to the recorder (after the put);
- ``cycle``: from the receive time to the end of the journal.
Off the receive thread, with the GIL:

- ``main_pass``: each pass of the main thread between its sleeps (ctl, the stale timer,
  status, the watchdog ping), wall time: it includes waiting for the lock;
- ``main_cpu``: the main thread's CPU time in each pass (``time.thread_time_ns``): Python
  code running, so the GIL held off the receive thread, during which a state's callback
  cannot run; ``main_busy_per_s_us`` is its sum per second;
- ``status``: the status snapshot and its publication (inside ``main_pass``).

The time Zenoh's thread waits for the GIL before the callback runs cannot be seen from
Python; ``main_pass`` bounds what this process adds to it. The figures go to the summary
(``profile``), in µs, as p50, p99, max and count.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from omni_hil.runtime.stats import LatencyStats

CYCLE_STAGES = ("receive", "decode", "deadlines", "step", "core", "encode", "put", "journal", "cycle")
MAIN_STAGES = ("main_pass", "main_cpu", "status")


class Profile:
    def __init__(self, clock: Callable[[], int] = time.perf_counter_ns):
        self.clock = clock
        self.stages = {name: LatencyStats() for name in CYCLE_STAGES + MAIN_STAGES}
        self.main_busy_ns = 0
        self.t0_ns = clock()

    def timed(self, name: str, fn: Callable) -> Callable:
        """fn, with each call's duration added to stage `name`."""
        stats, clock = self.stages[name], self.clock

        def wrapper(*args, **kwargs):
            t = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                stats.add_ns(clock() - t)

        return wrapper

    def summary(self) -> dict[str, Any]:
        elapsed_s = (self.clock() - self.t0_ns) * 1e-9
        out: dict[str, Any] = {name: s.summary() for name, s in self.stages.items()}
        out["main_busy_per_s_us"] = self.main_busy_ns / 1e3 / elapsed_s if elapsed_s > 0 else None
        return out


def instrument(daemon: Any, clock: Callable[[], int] = time.perf_counter_ns) -> Profile:
    """Wrap a runner.Daemon's parts so that each stage is timed; returns the Profile. Call
    before ``attach`` (the port's put is wrapped when the port opens)."""
    p = Profile(clock)
    core = daemon.core
    core.gate.admit = p.timed("decode", core.gate.admit)
    core.timing.on_sample = p.timed("deadlines", core.timing.on_sample)
    core.timing.on_reply = p.timed("deadlines", core.timing.on_reply)
    core.control.step = p.timed("step", core.control.step)
    core.on_state = p.timed("core", core.on_state)
    daemon.codec.encode_command = p.timed("encode", daemon.codec.encode_command)
    daemon.journal.cycle = p.timed("journal", daemon.journal.cycle)
    daemon.status = p.timed("status", daemon.status)

    cycle, receive = p.stages["cycle"], p.stages["receive"]
    inner = daemon._cycle
    mono = time.monotonic_ns       # the clock of the receive time

    def timed_cycle(payload: bytes, rx_ns: int) -> None:
        receive.add_ns(mono() - rx_ns)
        inner(payload, rx_ns)
        cycle.add_ns(mono() - rx_ns)

    daemon._cycle = timed_cycle

    attach = daemon.attach

    def timed_attach(port: Any, *args, **kwargs) -> None:
        opened = port.open

        def open_then_wrap(*a, **k):
            out = opened(*a, **k)
            out.put_command = p.timed("put", out.put_command)
            return out

        port.open = open_then_wrap
        attach(port, *args, **kwargs)

    daemon.attach = timed_attach

    main_pass, main_cpu = p.stages["main_pass"], p.stages["main_cpu"]
    serve = daemon.serve
    cpu = time.thread_time_ns

    def timed_serve(duration_s: float | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        woke = [clock(), cpu()]

        def timed_sleep(s: float) -> None:
            main_pass.add_ns(clock() - woke[0])
            busy = cpu() - woke[1]
            main_cpu.add_ns(busy)
            p.main_busy_ns += busy
            sleep(s)
            woke[0], woke[1] = clock(), cpu()

        serve(duration_s, timed_sleep)

    daemon.serve = timed_serve
    return p
