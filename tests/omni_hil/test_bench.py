"""omni-hil bench --quick as a user runs it: it must run every section and report every
figure. It asserts the figures exist and are sane, not that targets are met: speed
targets are read from the bench on a quiet machine, not asserted in tests."""

import json
import math

import pytest

from tests.support.cli import run_cli

pytestmark = pytest.mark.process


@pytest.mark.slow     # the whole bench --quick, a benchmark: about a minute of real-time runs
def test_bench_quick_reports_every_section(tmp_path):
    out = tmp_path / "bench.json"
    res = run_cli("omni_hil.cli", "bench", "--quick", "--json", str(out), timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(out.read_text())
    for rate in ("100", "1000"):
        e = r["echo"][rate]
        assert e["count"] > 0.9 * e["sent"] and 0 < e["p50"] <= e["p99"] <= e["max"]
        assert 0 <= e["over_period"] <= e["count"]
        assert (e["over_period"] > 0) == (e["max"] > 1e6 / float(rate))   # counted against its own period
    for k in ("loop_100", "loop_1k", "loop_1k_norec"):
        assert r[k]["cycles"] > 0 and r[k]["latency_us"]["count"] > 0
        assert sum(r[k]["deadline_misses_by_kind"].values()) == r[k]["deadline_misses"]
    assert r["loop_1k"]["rate_hz"] == 1000.0 and r["loop_1k"]["mcap_bytes"] > 0
    assert r["replay"]["identical"] is True and r["replay"]["cycles"] == r["loop_1k"]["cycles"]
    sc = r["scheduling"]
    assert abs(sc["pacer"]["drift_ms"]) < abs(sc["naive"]["drift_ms"])  # absolute deadlines do not drift
    c = r["compute"]
    assert 0 < c["step_us"]["p50"] < 10_000 and c["lockstep_in_process_x"] > 1 and c["lockstep_over_zenoh_x"]["loop"] >= c["lockstep_over_zenoh_x"]["end_to_end"] > 0.5
    assert all(math.isfinite(v) and v > 0 for v in r["tracking"].values())
    for rate in ("100", "1000"):
        b = r["bridge"][rate]                       # the fake HD library builds here (cc is in CI)
        assert b["samples_handled"] > 0 and b["bridge"]["callbacks"] > 0.9 * 2.0 * 1000   # (a fault may cut cycles)
        cb = b["bridge"]["callback_us"]
        assert cb["count"] == b["bridge"]["callbacks"] and 0 < cb["p50"] <= cb["p99"] <= cb["max"]
    for key, n in (("pairs_100", 1), ("pairs_1k", 2)):       # the floor: the stand-in, then the daemon
        assert len(r[key]) == n
        for p in r[key]:
            f, d = p["standin"], p["daemon"]
            assert f["cycles"] > 0.8 * d["cycles"] > 0 and f["latency_us"]["count"] > 0
            assert sum(f["deadline_misses_by_kind"].values()) == f["deadline_misses"]
    for name in ("100 Hz", "1 kHz"):
        x = r["derived"][f"floor_ratios_{name}"]
        # 0: the floor missed and the daemon did not; None (inf in JSON): the floor missed none, the daemon some
        assert x["misses"] is None or x["misses"] >= 0
        assert 0 < x["p50"] < math.inf and 0 < x["p99"] < math.inf
    assert len(r["bridge"]["1000"]["pairs"]) == 2
    assert "omni-hil bench" in res.stdout and "transport floor" in res.stderr


@pytest.mark.slow     # the 1 kHz loop timed stage by stage: a benchmark, bound to the host's load
def test_bench_profile_times_every_stage_of_every_cycle(tmp_path):
    from omni_hil.daemon.profile import CYCLE_STAGES, MAIN_STAGES

    out = tmp_path / "profile.json"
    res = run_cli("omni_hil.cli", "bench", "--profile", "--quick", "--json", str(out), timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    s = json.loads(out.read_text())["profile"]
    p = s["profile"]
    assert set(CYCLE_STAGES + MAIN_STAGES) <= set(p)
    handled = s["samples_handled"]
    states = handled + sum(s["rejected"].values())          # a rejected state is received and decoded too
    for stage in ("receive", "decode", "core", "cycle"):
        assert p[stage]["count"] == states, stage           # once per state, every state
    assert p["journal"]["count"] == handled                 # (a rejected one is journaled as such)
    assert p["step"]["count"] == s["cycles"] > 1000 and p["put"]["count"] >= handled
    assert p["deadlines"]["count"] == 2 * handled           # on the state, and on its reply
    assert p["main_pass"]["count"] > 0 and p["status"]["count"] > 0 and p["main_busy_per_s_us"] > 0
    assert p["cycle"]["p50"] >= p["core"]["p50"] >= p["step"]["p50"] > 0
    assert "the daemon's stages per cycle" in res.stdout


def test_the_bench_loop_rearms_after_a_fault_and_counts_every_one(cfg_with, tmp_path):
    """A deadline no reply can meet: every run faults at once; the bench resets and
    re-arms each time (REARM_AFTER_S after the fault), and the summary lists every fault."""
    from omni_hil.tools import bench, bench_report

    # (the ride-through off: a run of misses is FAULT at once, not a stall on the way back;
    # the stale rule at 50 periods, not 1.5: on a busy host a 15 ms gap between states is
    # common, and with no ride-through it faulted stale_input among the deadline faults)
    c = cfg_with(daemon__reply_deadline_periods=0.001, daemon__max_consecutive_misses=1, daemon__ride_through_s=0.001,
                 daemon__stale_after_periods=50.0)
    s = bench.full_loop(c, 2 * bench.REARM_AFTER_S + 2.0, tmp_path / "loop")
    assert len(s["faults"]) >= 2 and {f["reason"] for f in s["faults"]} == {"deadline_misses"}
    assert [t["to"] for t in s["transitions"]].count("RUNNING") >= 2
    assert bench_report._faults(s) == f"{len(s['faults'])} deadline_misses"
    # a 10 µs deadline: every cycle's reply left the daemon too late, and is counted as that
    assert s["deadline_misses_by_kind"]["compute"] == s["deadline_misses"] > 0
