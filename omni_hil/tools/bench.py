"""``omni-hil bench``: how close the loop comes to the transport's floor, on this machine.

Sections, all measured in one run:
  a. transport floor: a bare Zenoh echo between two processes, the loop's payload sizes;
  b. the full loop: emulator + daemon processes, recording on, at 100 Hz and 1 kHz, in
     interleaved A/B pairs with a stand-in in the daemon's place (omni_hil.tools.standin:
     decode, encode, put, and the daemon's miss rule): every loop figure is also given as
     a ratio to that floor;
  c. scheduling: a naive ``sleep(period − elapsed)`` loop against the emulator's Pacer;
  d. compute: the control step, and lock-step simulation in process and over Zenoh;
  e. recording cost: the 1 kHz loop with recording off, and bytes per cycle;
  f. replay: cycles per second on the 1 kHz log;
  g. tracking: the same law at 100 Hz and at 1 kHz, in simulation;
  h. omni-bridge on the tests' fake HD library (never a real device) with the daemon, at
     100 Hz and 1 kHz: the servo callback's duration and the loop's misses.
``--profile`` runs only a 1 kHz loop with ``omni-hil run --profile`` and prints where a
cycle's time goes, stage by stage (omni_hil.daemon.profile).
``--soak MINUTES`` runs the 100 Hz loop that long and adds the daemon's memory growth.
The figures are printed as a table (and written with ``--json``); the issue's targets
are listed with each figure (omni_hil.tools.bench_report: the pairs' ratios and the rows;
omni_hil.commands.bench: the command). This is a benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from omni_hil.tools import ctl, demo, sim
from omni_hil.runtime import security
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig, load_config, with_overrides
from omni_hil.runtime.stats import LatencyStats
from omni_hil.control.steps import make_step
from omni_hil.runtime.transport import Link, operator_link


class Durations:
    def __init__(self, quick: bool):
        self.echo_s = 2.0 if quick else 10.0
        self.loop100_s = 3.0 if quick else 20.0
        self.pairs = 2 if quick else 4           # 1 kHz A/B pairs, stand-in then daemon
        self.pair_s = 3.0 if quick else 8.0
        self.loop1k_s = 3.0 if quick else 60.0
        self.loop1k_norec_s = 3.0 if quick else 30.0
        self.sched_s = 1.0 if quick else 5.0
        self.steps = 1000 if quick else 5000
        self.lockstep_sim_s = 20.0 if quick else 100.0
        self.lockstep_zenoh_s = 2.0 if quick else 10.0
        self.tracking_s = 30.0 if quick else 100.0
        self.bridge_s = 2.0 if quick else 20.0


# ----------------------------------------------------------------------- a. echo
def _echo_child(cfg_path: str) -> None:
    """The far side of the echo: answer every 96-byte state with a 72-byte command."""
    from omni_hil.runtime.transport import Link

    cfg = load_config(cfg_path)
    keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
    reply = b"\0" * wire.COMMAND_SIZE
    link = Link(cfg.transport, "daemon").open()
    put = link.publisher(keys.command)
    link.subscribe(keys.state, lambda payload: put(reply))
    link.token(keys.alive_controller)
    from omni_hil.runtime import realtime

    realtime.prepare_loop(cfg.realtime)
    try:
        sys.stdin.read()      # until the parent closes our stdin
    finally:
        link.close()


def echo_floor(cfg: OmniConfig, rate_hz: float, duration_s: float, tmp: Path) -> dict[str, Any]:
    from omni_hil.runtime.pacing import Pacer

    from omni_hil.runtime import realtime
    from omni_hil.runtime.transport import Link

    cfg = demo.loopback_config(with_overrides(cfg, {"loop.rate_hz": rate_hz}))
    path = demo.write_config(cfg, tmp / f"echo-{rate_hz:g}.yaml")
    child = subprocess.Popen([sys.executable, "-m", "omni_hil.tools.bench", "echo", str(path)], stdin=subprocess.PIPE)
    keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
    stats = LatencyStats()
    sent = {"t": 0}
    over = [0]                 # round trips longer than one period: a deadline the floor itself misses
    period_ns = round(1e9 / rate_hz)
    alive = threading.Event()

    def on_echo(_payload: bytes) -> None:
        rtt = time.monotonic_ns() - sent["t"]
        stats.add_ns(rtt)
        over[0] += rtt > period_ns

    link = Link(cfg.transport, "device").open()
    try:
        put = link.publisher(keys.state)
        link.subscribe(keys.command, on_echo)
        link.watch_liveliness(keys.alive_controller, lambda up: alive.set() if up else None)
        if not alive.wait(20.0):
            raise RuntimeError("the echo process did not come up")
        realtime.prepare_loop(cfg.realtime)
        payload = b"\0" * wire.STATE_SIZE
        pacer = Pacer(period_ns, round(cfg.emulator.spin_s * 1e9))
        n = 0
        for _ in range(round(duration_s * rate_hz)):
            pacer.wait_next()
            sent["t"] = time.monotonic_ns()
            put(payload)
            n += 1
        time.sleep(0.05)
    finally:
        link.close()
        child.stdin.close()  # type: ignore[union-attr]
        child.wait(timeout=10)
    s = stats.summary()
    s["sent"] = n
    s["over_period"] = over[0]
    return s


# ------------------------------------------------------------------ b, e. loops
def _rss_kb(pid: int) -> int | None:
    """The resident memory of pid and its children (the daemon and its recorder process)."""
    def one(p: int) -> int:
        for line in Path(f"/proc/{p}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        return 0

    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        total = one(pid)
    except OSError:
        return None
    for c in children:
        try:
            total += one(int(c))
        except OSError:
            pass          # a child that just exited
    return total


REARM_AFTER_S = 2.0   # the bench's operator waits this long after a fault before reset and enable


def full_loop(cfg: OmniConfig, duration_s: float, out: Path, log=lambda *_: None,
              device: tuple[str, dict[str, str]] | None = None, daemon_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """The demo's two processes for duration_s. A fault (a stall of a shared machine) is
    reset and re-armed, as an operator would, so the figures cover the whole duration:
    the summary's misses and latencies are over every RUNNING cycle, its faults list each."""
    rss: list[tuple[float, int]] = []
    t0 = time.monotonic()
    latest: dict[str, Any] = {}
    watch: list[Link] = []

    def on_status(payload: bytes) -> None:
        latest["status"] = json.loads(payload)

    def monitor(daemon, _emulator, run_cfg: OmniConfig) -> None:
        kb = _rss_kb(daemon.pid)
        if kb is not None:
            rss.append((time.monotonic() - t0, kb))
        if not watch:   # one session for the whole run: a new one each second would load the loop
            t = run_cfg.transport
            link = operator_link(t, security.login(run_cfg, "operator")).open()
            link.subscribe(wire.keys(t.key_prefix, t.device_id).status, on_status)
            watch.append(link)
        st = latest.get("status")
        # re-arm once the arm has settled: after a fault it falls (zero torque), and a
        # controller started on a falling arm trips joint_velocity, as it should
        if st is not None and st["mode"] == "FAULT" and time.monotonic() - st["faults"][-1]["t_mono_s"] >= REARM_AFTER_S:
            latest.pop("status")
            ctl.request(run_cfg, "reset")
            ctl.request(run_cfg, "enable")

    try:
        s = demo.run(cfg, duration_s, out, log=log, monitor=monitor, device=device, daemon_args=daemon_args)
    finally:
        for link in watch:
            link.close()
    logs = sorted(out.glob("*.mcap"))
    s["mcap_bytes"] = sum(p.stat().st_size for p in logs)
    s["mcap"] = str(logs[0]) if logs else None
    s["rss_kb"] = rss
    return s


# ---------------------------------------------- b. the floor: a stand-in in the daemon's place
def standin_loop(cfg: OmniConfig, duration_s: float, out: Path,
                 device: tuple[str, dict[str, str]] | None = None) -> dict[str, Any]:
    """The device side (the emulator in realtime, or ``device`` = (module, extra environment)
    as in demo.run) with ``omni_hil.tools.standin`` in the daemon's place: the same config,
    transport and miss rule, and nothing between a state and its reply but a decode, an
    encode and a put. Its summary has the daemon's fields."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = demo.loopback_config(cfg)
    path = demo.write_config(cfg, out / "config.yaml")
    py = sys.executable
    argv, env = demo.device_command(device, path)
    with open(out / "emulator.log", "w") as emu_log:
        emulator = subprocess.Popen([py, *argv], stdout=emu_log, stderr=subprocess.STDOUT, env=env)
        try:
            res = subprocess.run([py, "-m", "omni_hil.tools.standin", "--config", str(path), "--duration",
                                  str(duration_s)], capture_output=True, text=True, timeout=duration_s + 60)
        finally:
            demo._stop(emulator)
    if res.returncode != 0:
        raise RuntimeError(f"the stand-in exited {res.returncode}: {res.stderr.strip()[-400:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def pairs(cfg: OmniConfig, n: int, pair_s: float, tmp: Path, log=lambda *_: None,
          device: tuple[str, dict[str, str]] | None = None) -> list[dict[str, Any]]:
    """n interleaved A/B pairs on cfg: the stand-in (the floor), then the daemon, each for
    pair_s, so that the machine's drift hits both alike. Each pair's daemon run leaves its
    directory (``daemon_dir``: the device side's output is its emulator.log)."""
    out = []
    for i in range(n):
        log(f"   pair {i + 1} of {n}: stand-in, then daemon, {pair_s:g} s each")
        floor = standin_loop(cfg, pair_s, tmp / f"pair{i}-standin", device)
        daemon = full_loop(cfg, pair_s, tmp / f"pair{i}-daemon", device=device)
        daemon.pop("mcap", None)
        out.append({"standin": floor, "daemon": daemon, "daemon_dir": str(tmp / f"pair{i}-daemon")})
    return out


# ------------------------------------------------------------ h. the real device side
FAKE_SERVO_FIFO_PRIORITY = 80      # refused quietly where the process may not (no RLIMIT_RTPRIO)


def bridge_on_fake(cfg: OmniConfig, n: int, pair_s: float, tmp: Path, log=lambda *_: None) -> dict[str, Any]:
    """omni-bridge on the tests' fake HD library (1 kHz servo loop) in n pairs, the stand-in
    then the daemon: the servo callback's duration from the bridge's exit report (the last
    daemon run's), the loop's misses, and the daemon against the floor."""
    # built by the bridge's package in a process of its own: omni_hil never imports it
    res = subprocess.run([sys.executable, "-m", "omni_bridge.fakelib", str(tmp)], capture_output=True, text=True)
    if res.returncode != 0:
        return {"skipped": (res.stdout + res.stderr).strip() or f"omni_bridge.fakelib exited {res.returncode}"}
    lib = res.stdout.strip()
    hz = f"{cfg.loop.rate_hz:g}"
    device = ("omni_bridge.cli", {"FAKEHD_CONTROL": str(tmp / f"fakehd-{hz}.ctl"),
                                  # the fake's servo thread real-time, as the library runs its own
                                  "FAKEHD_SCHED_FIFO": str(FAKE_SERVO_FIFO_PRIORITY)})
    ps = pairs(with_overrides(cfg, {"bridge.library": str(lib)}), n, pair_s, tmp / f"bridge-{hz}", log, device)
    s = dict(ps[-1]["daemon"])
    lines = [ln for ln in (Path(ps[-1]["daemon_dir"]) / "emulator.log").read_text().splitlines() if ln.startswith("{")]
    s["bridge"] = json.loads(lines[-1]) if lines else {}
    s["pairs"] = ps
    return s


# --------------------------------------------------------------- c. scheduling
def scheduling(period_ns: int, duration_s: float, spin_ns: int) -> dict[str, Any]:
    from omni_hil.runtime.pacing import Pacer

    n = round(duration_s * 1e9 / period_ns)
    # naive: sleep for what is left of the period, measured from the top of each iteration
    late = []
    start = time.monotonic_ns()
    top = start
    for k in range(1, n + 1):
        elapsed = time.monotonic_ns() - top
        time.sleep(max(0.0, (period_ns - elapsed) * 1e-9))
        top = time.monotonic_ns()
        late.append(top - (start + k * period_ns))
    naive = {"drift_ms": late[-1] / 1e6, "late_us": _pct([v / 1e3 for v in late])}
    pacer = Pacer(period_ns, spin_ns)
    late = []
    for _ in range(n):
        pacer.wait_next()
        late.append(time.monotonic_ns() - (pacer.start_ns + pacer.tick * period_ns))
    paced = {"drift_ms": late[-1] / 1e6, "late_us": _pct([v / 1e3 for v in late]), "skipped": pacer.skipped}
    return {"ticks": n, "naive": naive, "pacer": paced}


def _pct(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    if not v:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": v[len(v) // 2], "p99": v[min(len(v) - 1, int(len(v) * 0.99))], "max": v[-1]}


# ------------------------------------------------------------------ d. compute
def step_time(cfg: OmniConfig, steps: int) -> dict[str, float]:
    samples = []
    sim.run(cfg, steps / cfg.loop.rate_hz, on_cycle=lambda s, d: samples.append(s))
    step, state, times = make_step(cfg), None, []
    for s in samples:
        t = time.perf_counter_ns()
        state, _, _ = step.step(state, s)
        times.append((time.perf_counter_ns() - t) / 1e3)
    return _pct(times)


def lockstep_in_process(cfg: OmniConfig, sim_s: float) -> float:
    c = with_overrides(cfg, {"recording.enabled": False})
    t = time.perf_counter()
    sim.run(c, sim_s)
    return sim_s / (time.perf_counter() - t)


def lockstep_over_zenoh(cfg: OmniConfig, sim_s: float, tmp: Path) -> dict[str, float]:
    """Speed of the lock-step loop over Zenoh: 'loop' from the emulator's first to its last
    advance (what the loop sustains), 'end_to_end' from enable to the emulator's exit
    (adds the ctl session, about 0.3 s, and the emulator's shutdown)."""
    c = demo.loopback_config(with_overrides(cfg, {"recording.enabled": False, "daemon.stale_after_periods": 1000.0}))
    path = demo.write_config(c, tmp / "lockstep.yaml")
    py = sys.executable
    daemon = subprocess.Popen([py, "-m", "omni_hil.cli", "run", "--config", str(path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    emu = subprocess.Popen([py, "-m", "device_emulator.cli", "--config", str(path), "--mode", "lockstep",
                            "--duration", str(sim_s)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        demo.wait_link(c, daemon, 30.0)
        t = time.perf_counter()
        if not ctl.request(c, "enable")["ok"]:
            raise RuntimeError("lockstep: enable refused")
        out, _ = emu.communicate(timeout=600)
        end_to_end = sim_s / (time.perf_counter() - t)
        report = json.loads(out.strip().splitlines()[-1])
        periods = report["ticks"] - 1          # advances between the first and the last
        loop = periods / cfg.loop.rate_hz / report["lockstep_wall_s"]
        return {"loop": loop, "end_to_end": end_to_end}
    finally:
        demo._stop(daemon)
        demo._stop(emu)


# ------------------------------------------------------------------- the bench
def run(base: OmniConfig, one_khz: OmniConfig, quick: bool, soak_min: float | None, log=print) -> dict[str, Any]:
    d = Durations(quick)
    r: dict[str, Any] = {"quick": quick}
    with tempfile.TemporaryDirectory(prefix="omni-bench-") as tmpdir:
        tmp = Path(tmpdir)
        log("a. transport floor (bare Zenoh echo between two processes)")
        r["echo"] = {f"{hz:g}": echo_floor(base, hz, d.echo_s, tmp) for hz in (100.0, 1000.0)}
        log("b. full loop, recording on, against the stand-in: 100 Hz, one pair")
        r["pairs_100"] = pairs(base, 1, d.loop100_s, tmp / "pairs100", log)
        r["loop_100"] = r["pairs_100"][0]["daemon"]
        log(f"b. full loop, recording on, against the stand-in: 1 kHz, {d.pairs} pairs")
        r["pairs_1k"] = pairs(one_khz, d.pairs, d.pair_s, tmp / "pairs1k", log)
        log("b. full loop, recording on: 1 kHz")
        r["loop_1k"] = full_loop(one_khz, d.loop1k_s, tmp / "loop1k")
        log("e. full loop, recording off: 1 kHz")
        r["loop_1k_norec"] = full_loop(with_overrides(one_khz, {"recording.enabled": False}), d.loop1k_norec_s,
                                       tmp / "loop1k-norec")
        log("h. omni-bridge on the fake HD library, with the daemon: 100 Hz and 1 kHz")
        r["bridge"] = {"100": bridge_on_fake(base, 1, d.bridge_s, tmp, log),
                       "1000": bridge_on_fake(one_khz, d.pairs, d.pair_s, tmp, log)}
        log("f. replay of the 1 kHz log")
        if r["loop_1k"]["mcap"]:
            from omni_hil.tools.replay import replay

            t = time.perf_counter()
            rep = replay(Path(r["loop_1k"]["mcap"]))
            r["replay"] = {"cycles": rep.cycles, "cycles_per_s": rep.cycles / (time.perf_counter() - t),
                           "identical": rep.divergence is None}
        log("c. scheduling: naive sleep against the Pacer, 1 kHz")
        r["scheduling"] = scheduling(1_000_000, d.sched_s, round(base.emulator.spin_s * 1e9))
        log("d. compute")
        r["compute"] = {"step_us": step_time(base, d.steps),
                        "lockstep_in_process_x": lockstep_in_process(base, d.lockstep_sim_s),
                        "lockstep_over_zenoh_x": lockstep_over_zenoh(base, d.lockstep_zenoh_s, tmp)}
        log("g. tracking at 100 Hz and 1 kHz (simulation)")
        off = {"recording.enabled": False}
        r["tracking"] = {"100": sim.run(with_overrides(base, off), d.tracking_s)["rms_error_m"],
                         "1000": sim.run(with_overrides(one_khz, off), d.tracking_s)["rms_error_m"]}
        if soak_min:
            log(f"soak: 100 Hz loop for {soak_min:g} min")
            r["soak"] = full_loop(base, soak_min * 60.0, tmp / "soak")
        for p in r["pairs_100"] + r["pairs_1k"]:
            p.pop("daemon_dir", None)
        for k in ("loop_1k", "loop_1k_norec", "soak"):
            if k in r:
                r[k].pop("mcap", None)
        for b in r["bridge"].values():
            b.pop("mcap", None)
            for p in b.get("pairs", []):
                p.pop("daemon_dir", None)
    return r


def profile(cfg: OmniConfig, duration_s: float, log=print) -> dict[str, Any]:
    """The 1 kHz loop with ``omni-hil run --profile``: the daemon's summary, with its stages."""
    with tempfile.TemporaryDirectory(prefix="omni-bench-") as tmpdir:
        log(f"profile: the 1 kHz loop for {duration_s:g} s, the daemon timing each stage")
        s = full_loop(cfg, duration_s, Path(tmpdir) / "profile", daemon_args=("--profile",))
    s.pop("mcap", None)
    return s


if __name__ == "__main__":  # the echo child process
    if len(sys.argv) == 3 and sys.argv[1] == "echo":
        _echo_child(sys.argv[2])
