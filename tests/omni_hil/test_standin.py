"""The stand-in (omni_hil/tools/standin.py), the floor the bench measures the daemon
against, judged by the daemon's own rule: in process with scripted states, and as a real
process against the emulator."""

from __future__ import annotations

import math
import time

import pytest

from omni_hil.protocol import wire
from omni_hil.tools.standin import StandIn

MS = 1_000_000


def _state(codec, seq, applied, latency_ns=300_000):
    return codec.encode_state(wire.StateMsg(seq, seq * MS, (0, 0, 0), 0, 0, 0, applied,
                                            latency_ns if applied != wire.NO_SEQ else -1, 0, 0))


def test_it_answers_every_state_at_once_with_zero_and_counts_misses_as_the_daemon_does(cfg_with):
    # a 10 ms deadline: the stand-in's own compute (real clock) never reaches it, unless the
    # machine stalls for that long between two lines
    cfg = cfg_with(loop__rate_hz=100.0, daemon__reply_deadline_periods=1.0, daemon__max_consecutive_misses=100)
    sent = []
    s = StandIn(cfg, sent.append)
    codec = wire.Codec.from_config(cfg)
    s.on_state(_state(codec, 0, wire.NO_SEQ), time.monotonic_ns())
    s.on_state(_state(codec, 1, 0), time.monotonic_ns())               # our reply to 0 applied: on time
    s.on_state(_state(codec, 2, 0), time.monotonic_ns())               # still 0: the reply to 1 came after the tick
    s.on_state(_state(codec, 3, 2, 20_000_000), time.monotonic_ns())   # applied, but 20 ms after its state
    s.on_state(_state(codec, 6, 3), time.monotonic_ns())               # 4 and 5 never came
    s.on_state(b"junk", time.monotonic_ns())
    assert [codec.decode_command(c).answers_seq for c in sent] == [0, 1, 2, 3, 6]
    assert all(codec.decode_command(c) == wire.CommandMsg(c_seq, codec.decode_command(c).daemon_time_ns,
                                                          (0.0, 0.0, 0.0), False)
               for c, c_seq in zip(sent, [0, 1, 2, 3, 6]))
    r = s.summary()
    assert r["cycles"] == 5 and r["rejected"] == {"length": 1} and r["seq_gaps"] == 2 and r["faults"] == []
    assert r["deadline_misses_by_kind"] == {"gap": 1, "after_next_tick": 1, "reply_latency": 1, "compute": 0}
    assert r["deadline_misses"] == 3


def test_a_fault_the_daemon_would_latch_is_counted_and_the_run_goes_on(cfg_with):
    """The ride-through off and one miss a run: the daemon would be in FAULT (the bench
    re-arms it); the stand-in counts the fault and starts its run again."""
    cfg = cfg_with(loop__rate_hz=100.0, daemon__max_consecutive_misses=1, daemon__ride_through_s=0.001)
    s = StandIn(cfg, lambda _: None)
    codec = wire.Codec.from_config(cfg)
    s.on_state(_state(codec, 0, wire.NO_SEQ), time.monotonic_ns())
    s.on_state(_state(codec, 1, wire.NO_SEQ), time.monotonic_ns())    # our reply to 0 never applied
    s.on_state(_state(codec, 2, 1), time.monotonic_ns())
    r = s.summary()
    assert [f["reason"] for f in r["faults"]] == ["deadline_misses"]
    assert r["cycles"] == 3 and r["deadline_misses"] == 1


@pytest.mark.process
def test_the_stand_in_process_runs_against_the_emulator(tmp_path):
    from omni_hil.config import default_config_dir, load_config
    from omni_hil.tools import bench

    s = bench.standin_loop(load_config(default_config_dir() / "1khz.yaml"), 1.5, tmp_path / "standin")
    # a reply latency for most cycles: each one the device applied (a loaded host misses some)
    assert s["cycles"] > 1000 and s["latency_us"]["count"] > 0.75 * s["cycles"]
    assert sum(s["deadline_misses_by_kind"].values()) == s["deadline_misses"] < s["cycles"]
    assert 0 < s["latency_us"]["p50"] < 1000


def test_the_pairs_ratios_pool_the_misses_and_name_the_faults():
    """bench_report.pair_ratios: misses pooled over all cycles, latencies the median of the runs',
    inf when only the daemon missed, and the daemon's fault reasons kept by name."""
    from omni_hil.tools import bench_report

    def run(cycles, misses, p50, p99, faults=()):
        return {"cycles": cycles, "deadline_misses": misses, "latency_us": {"p50": p50, "p99": p99},
                "faults": [{"reason": r} for r in faults]}

    ps = [{"standin": run(1000, 10, 300, 600), "daemon": run(1000, 20, 360, 700, ["deadline_misses"])},
          {"standin": run(3000, 10, 320, 640), "daemon": run(1000, 0, 380, 720, ["stale_input", "deadline_misses"])}]
    r = bench_report.pair_ratios(ps)
    assert r["standin"]["misses_per_10k"] == 50.0 and r["daemon"]["misses_per_10k"] == 100.0
    assert r["ratio"]["misses"] == 2.0 and r["ratio"]["p50"] == 370 / 310 and r["ratio"]["p99"] == 710 / 620
    assert r["daemon"]["faults"] == 3 and r["daemon"]["fault_reasons"] == ["deadline_misses", "stale_input"]
    assert r["standin"]["fault_reasons"] == [] and [round(e["p50"], 3) for e in r["each"]] == [1.2, 1.188]
    only_daemon = bench_report.pair_ratios([{"standin": run(1000, 0, 300, 600), "daemon": run(1000, 1, 330, 620)}])
    assert only_daemon["ratio"]["misses"] == math.inf
    # a run whose device applied no command has no latency (null in JSON): left out, and counted
    ps[1]["daemon"]["latency_us"] = {"p50": None, "p99": math.nan}
    r = bench_report.pair_ratios(ps)
    assert r["daemon"]["p50_us"] == 360 and r["daemon"]["p99_us"] == 700 and r["daemon"]["runs_without_latency"] == 1
    assert math.isnan(r["each"][1]["p50"]) and math.isnan(r["each"][1]["p99"])
