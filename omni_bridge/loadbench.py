"""The servo tick under load, on the fake HD library (never a real device: the bench runs
the tick with torques): ``python -m omni_bridge.loadbench [--seconds S] [--config C]``.

The bridge runs in this process, as ``omni-bridge`` does, at the configured servo rate,
while one load at a time runs beside it: none; a Python thread busy-looping with the GIL;
garbage-collector pressure (a thread making cyclic garbage and collecting it); a Zenoh
flood of malformed commands from a second session, which the bridge's intake rejects one
by one on Zenoh's threads. For each it prints the tick's duration (p50, p99, max, µs), the
ticks over a servo period, and the servo slots the tick missed (ticks elapsed on the
monotonic clock less the callbacks that ran). A Python servo callback waits for the GIL
behind any of these loads; the C tick does not take it."""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from omni_hil.config import load_config, with_overrides
from omni_hil.runtime.transport import Link

from . import fakelib, hd
from .bridge import Bridge

LOADS = ("none", "gil", "gc", "flood")


def _gil(stop: threading.Event) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def _gc(stop: threading.Event) -> None:
    while not stop.is_set():
        junk = []
        for _ in range(2000):
            a: list = []
            a.append(a)           # a cycle: only the collector frees it
            junk.append(a)
        del junk
        gc.collect()


def _flood(stop: threading.Event, cfg, key: str) -> None:
    with Link(cfg.transport, "daemon") as link:
        put = link.publisher(key)
        junk = b"\x00" * 64
        while not stop.is_set():
            put(junk)


def measure(cfg, lib, load: str, seconds: float) -> dict:
    bridge = Bridge(cfg, lib)
    link = Link(cfg.transport, "device").open()
    stop = threading.Event()
    threads: list[threading.Thread] = []
    try:
        for s in bridge.served:
            s.put = link.publisher(s.keys.state)
            link.subscribe(s.keys.command, lambda payload, s=s: bridge.on_command(s, payload))
        bridge.start()
        target = {"gil": lambda: _gil(stop), "gc": lambda: _gc(stop),
                  "flood": lambda: _flood(stop, cfg, bridge.served[0].keys.command)}.get(load)
        if target is not None:
            threads.append(threading.Thread(target=target, daemon=True))
            threads[-1].start()
        time.sleep(seconds)
        sh = bridge.servo.shared
        last = bridge.servo.reading(0)
        elapsed_ticks = last.tick + 1 if last is not None else sh.callbacks
        out = {"load": load, "callbacks": sh.callbacks, "callback_us": bridge.servo.callback_us(),
               "overruns": sh.overruns, "missed_slots": max(0, elapsed_ticks - sh.callbacks),
               "rejected_commands": bridge.served[0].side.rejected_commands}
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=2.0)
        bridge.zero()
        bridge.stop_publisher()
        link.close()
        bridge.teardown()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m omni_bridge.loadbench", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    p.add_argument("--seconds", type=float, default=5.0, help="seconds per load (default 5)")
    p.add_argument("--loads", nargs="+", choices=LOADS, default=list(LOADS))
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--fifo", type=int, default=80, metavar="PRIO",
                   help="the fake's servo thread at SCHED_FIFO PRIO, as the real library runs it (0: normal; default 80)")
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="omni-loadbench-"))
    built = fakelib.build(tmp)
    if isinstance(built, str):
        print(f"loadbench: cannot build the fake HD library: {built}", file=sys.stderr)
        return 1
    os.environ["FAKEHD_CONTROL"] = str(tmp / "fakehd.ctl")
    os.environ["FAKEHD_SCHED_FIFO"] = str(args.fifo)
    base = load_config(args.config)
    cfg = with_overrides(base, {"transport.device.listen": ["tcp/127.0.0.1:7591"], "transport.device.connect": [],
                                "transport.daemon.connect": ["tcp/127.0.0.1:7591"], "transport.daemon.listen": [],
                                "transport.multicast_scouting": False})
    lib = hd.load(str(built))
    rows = []
    print(f"servo tick on the fake HD library at {cfg.bridge.servo_rate_hz:g} Hz, {args.seconds:g} s per load, "
          f"its thread {'SCHED_FIFO ' + str(args.fifo) if args.fifo else 'SCHED_OTHER'}")
    print(f"{'load':<8}{'callbacks':>10}{'p50 µs':>9}{'p99 µs':>9}{'max µs':>9}{'overruns':>10}{'missed':>8}{'rejected':>10}")
    for load in args.loads:
        r = measure(cfg, lib, load, args.seconds)
        rows.append(r)
        cb = r["callback_us"]
        print(f"{load:<8}{r['callbacks']:>10}{cb['p50']:>9.0f}{cb['p99']:>9.0f}{cb['max']:>9.0f}{r['overruns']:>10}"
              f"{r['missed_slots']:>8}{r['rejected_commands']:>10}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
