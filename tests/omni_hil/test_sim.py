"""omni-hil sim as a user runs it: the real console entry, real files."""

import json

import pytest

from omni_hil import sim
from tests.conftest import CONFIGS, run_cli

FIELDS = {"duration_s", "rate_hz", "cycles", "rms_error_m", "max_abs_error_m", "max_abs_torque_nm",
          "saturated_fraction", "phi_hat_final", "faults"}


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


def test_default_out_dir_is_named(tmp_path):
    res = run_cli("omni_hil.cli", "sim", "--duration", "0.5", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    written = [line.split()[-1] for line in res.stdout.splitlines() if line.startswith("wrote ")]
    assert written and (tmp_path / written[0]).is_file()
