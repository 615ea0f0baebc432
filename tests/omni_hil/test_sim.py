"""omni-hil sim as a user runs it: the real console entry, real files."""

import json

import pytest

from omni_hil.tools import sim
from tests.support import CONFIGS
from tests.support.cli import run_cli

FIELDS = {"duration_s", "rate_hz", "cycles", "rms_error_m", "max_abs_error_m", "max_abs_torque_nm",
          "saturated_fraction", "phi_hat_final", "faults"}


@pytest.mark.process
def test_default_run_meets_the_acceptance_figures_and_is_byte_identical(tmp_path, cfg):
    outs = []
    for name in ("a", "b"):
        res = run_cli("omni_hil.cli", "sim", "--duration", "100", "--out", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
        assert "rms error" in res.stdout and "real time" in res.stdout
        outs.append((tmp_path / name / "summary.json").read_bytes())
    assert outs[0] == outs[1]
    s = json.loads(outs[0])
    assert FIELDS <= s.keys()
    assert s["cycles"] == 10_000 and s["duration_s"] == 100.0 and s["rate_hz"] == 100.0
    assert s["rms_error_m"] <= 1e-4
    assert s["saturated_fraction"] <= 0.01
    assert s["faults"] == []
    assert s["phi_hat_within_bounds"] is True
    ra = cfg.controller.robust_adaptive
    for i in range(2):
        assert ra.phi_min_m[i] <= s["phi_hat_min"][i] <= s["phi_hat_max"][i] <= ra.phi_max_m[i]
    assert all(t <= lim for t, lim in zip(s["max_abs_torque_nm"], cfg.safety.torque_limit_nm))


@pytest.mark.process
def test_paper_preset_runs_to_the_end_and_says_what_happened(tmp_path):
    res = run_cli("omni_hil.cli", "sim", "--config", str(CONFIGS / "paper.yaml"), "--duration", "30",
                  "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["cycles"] == 3000
    # As printed, at 100 Hz on this model, the law saturates and is stopped by a guard.
    assert s["faults"] or s["saturated_fraction"] > 0.01
    assert "faults" in res.stdout


def test_baseline_pd_converges(cfg_with):
    s = sim.run(cfg_with(controller__law="pd_gravity"), 40.0)
    assert s["faults"] == [] and s["rms_error_m"] < 2e-3 and s["phi_hat_final"] is None


@pytest.mark.parametrize("overrides", [
    {"emulator__noise__encoder_sigma_counts": 0.5},
    {"emulator__mismatch__payload_kg": 0.01},
])
def test_paper_law_tolerates_noise_and_unmodelled_payload(cfg_with, overrides):
    s = sim.run(cfg_with(**overrides), 60.0)
    assert s["faults"] == [] and s["rms_error_m"] < 2e-4 and s["saturated_fraction"] <= 0.01


@pytest.mark.process
def test_default_out_dir_is_named(tmp_path):
    res = run_cli("omni_hil.cli", "sim", "--duration", "0.5", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    written = [line.split()[-1] for line in res.stdout.splitlines() if line.startswith("wrote ")]
    assert written and (tmp_path / written[0]).is_file()


# ---------------------------------------------------------------- stalls (sim --stall)

def _errors_and_torques(c, stalls, duration_s):
    rows = []
    s = sim.run(c, duration_s, on_cycle=lambda smp, d: rows.append((d.t_s, d.e_m, d.torque_nm, smp.device_zeroed)),
                stalls=stalls)
    return s, rows


@pytest.mark.parametrize("preset, stall_s, zeroed", [
    ("default.yaml", 0.03, False),      # three periods: within the device's watchdog, torque held
    ("default.yaml", 0.1, True),        # the device zeroes after 30 ms: the arm falls for 70 ms
    ("1khz.yaml", 0.03, True),          # 10 ms watchdog at 1 kHz (100 ms: docs/timing.md "Timing on shared machines: stalls", not caught back to tracking)
    ("baseline_pd.yaml", 0.1, True),
])
def test_a_stall_is_caught_and_tracking_comes_back(preset, stall_s, zeroed):
    """The controller stopped for 30 or 100 ms (the issue's cases): no fault, the torque
    resumes from the device's zero within the slew limit, and 2 s later the arm tracks
    within 0.1 mm of how it did before. Fails with the former 5 N·m/s slew limit, whose
    catch oscillates into joint_velocity after a stall the device zeroed."""
    from omni_hil.config import load_config

    c = load_config(CONFIGS / preset)
    at = 7.3
    s, rows = _errors_and_torques(c, [sim.Stall(at, stall_s)], at + 3.0)
    assert s["faults"] == []
    assert s["stalls"]["events"] == [{"at_s": pytest.approx(at), "duration_s": pytest.approx(stall_s),
                                      "watchdog_zeroed": zeroed}]
    assert s["stalls"]["count"] == 1 and s["stalls"]["watchdog_zeroed"] == zeroed
    norm = [(t, sum(e * e for e in em) ** 0.5) for t, em, _, _ in rows]
    before = max(e for t, e in norm if at - 0.5 <= t < at)
    after = [e for t, e in norm if t >= at + stall_s + 2.0]
    assert after and max(after) <= before + 1e-4, (before, max(after))
    resumed = next(i for i, (t, *_rest) in enumerate(rows) if t >= at)
    first = rows[resumed]
    assert first[3] is zeroed                 # the control step is told the device zeroed
    if zeroed:                                # ... and ramps from zero: no step
        dt = 1.0 / c.loop.rate_hz
        assert all(abs(tq) <= lim * dt + 1e-12 for tq, lim in zip(first[2], c.safety.slew_limit_nm_per_s))


def test_a_stall_the_arm_cannot_survive_faults_safe():
    """400 ms (the issue's third case): the arm falls for 370 ms; the control cannot catch
    it within the joint-speed limit and safety latches (the daemon would have faulted
    stale_input at 250 ms)."""
    from omni_hil.config import load_config

    s = sim.run(load_config(CONFIGS / "default.yaml"), 9.0, stalls=[sim.Stall(7.3, 0.4)])
    assert [f["reason"] for f in s["faults"]] in (["joint_velocity"], ["workspace"])
    assert s["stalls"]["watchdog_zeroed"] == 1


@pytest.mark.process
def test_a_stalled_sim_log_replays_exactly(tmp_path):
    """The sim's log of a stalled run says WATCHDOG where the device zeroed, so replay
    resumes from zero as the run did, bit for bit."""
    res = run_cli("omni_hil.cli", "sim", "--duration", "10", "--stall", "7.3:0.1", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "100 ms at 7.30 s, the device zeroed the torque" in res.stdout
    assert json.loads((tmp_path / "summary.json").read_text())["faults"] == []
    (path,) = sorted(tmp_path.glob("*.mcap"))
    rep = run_cli("omni_hil.cli", "replay", str(path), "--check")
    assert rep.returncode == 0 and "identical" in rep.stdout, rep.stdout + rep.stderr


@pytest.mark.process
@pytest.mark.parametrize("bad", ["7.3", "x:0.1", "7.3:0", "-1:0.1", "7.3:-0.1", "7.3:nan"])
def test_a_bad_stall_is_refused_with_the_form_expected(tmp_path, bad):
    with pytest.raises(ValueError, match="AT_S:DURATION_S"):
        sim.parse_stall(bad)
    res = run_cli("omni_hil.cli", "sim", "--duration", "1", f"--stall={bad}", "--out", str(tmp_path))
    assert res.returncode == 2 and "AT_S:DURATION_S" in res.stderr
