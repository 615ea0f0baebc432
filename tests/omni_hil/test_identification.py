"""The digital twin: excitation (law and design), identify on logs, and twin."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from omni_hil import cli
from omni_hil.config import load_config, with_overrides
from omni_hil.control import regressor
from omni_hil.control.laws.excitation import START_POSE_FAULT, trajectory
from omni_hil.tools import excite, identify, sim, twin
from tests.support.config import make_config
from tests.support.unit_logs import log_on_plant

# seconds each: a designed excitation, logs of 20 and 40 s, identify on them (make test, not test-fast)
pytestmark = pytest.mark.long

# A plant the daemon's config does not know: masses, inertias and friction all different,
# Coulomb friction zero on one joint.
SECRET = {"emulator.plant.m2_kg": 0.028, "emulator.plant.m3_kg": 0.056, "emulator.plant.lc3_m": 0.095,
          "emulator.plant.i1_kgm2": 3.0e-4, "emulator.plant.rotor_inertia_kgm2": [1.4e-4, 0.7e-4, 1.2e-4],
          "emulator.plant.i2t_kgm2": 6.0e-5, "emulator.plant.i3t_kgm2": 4.0e-5,
          "emulator.friction.viscous_nm_s_per_rad": [9.0e-4, 3.0e-4, 6.0e-4],
          "emulator.friction.coulomb_nm": [0.0, 0.006, 0.013]}


def _truth(cfg):
    e = cfg.emulator
    return regressor.base_from_plant(e.plant.model_dump(), e.friction.model_dump(), e.mismatch.payload_kg)


@pytest.fixture(scope="module")
def exc_config(tmp_path_factory) -> Path:
    """A designed excitation of 20 s for the default config, written as `omni-hil excite`
    writes it (the search takes about as long as the motion lasts: 20 s keeps it short)."""
    out = tmp_path_factory.mktemp("exc") / "exc.yaml"
    assert cli.main(["excite", "--duration", "20", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def logs(exc_config, tmp_path_factory) -> dict[str, Path]:
    """Logs on the secret plant: the excitation, another excitation for validation (its sine
    coefficients negated: another motion), and the paper's law."""
    root = tmp_path_factory.mktemp("logs")
    data = yaml.safe_load(exc_config.read_text())
    ex = data["controller"]["excitation"]
    ex["sine_rad"] = [[-a for a in row] for row in ex["sine_rad"]]
    val = exc_config.with_name("val.yaml")
    val.write_text(yaml.safe_dump(data))
    return {"exc": log_on_plant(load_config(exc_config), SECRET, 20.0, root / "exc"),
            "val": log_on_plant(load_config(val), SECRET, 20.0, root / "val"),
            "paper_law": log_on_plant(make_config(), SECRET, 40.0, root / "paper")}


def test_the_excitation_stays_inside_its_limits_and_ends_at_rest(exc_config):
    cfg = load_config(exc_config)
    c = cfg.controller.section()
    ev = excite.evaluate(cfg, excite.Design(duration_s=c.duration_s), c, excite.nominal_parameters(cfg))
    assert ev["within_limits"], ev
    d = cfg.device
    t = np.linspace(0, c.duration_s, 4001)
    q, qd, _ = trajectory(c, t)
    assert np.all(q >= np.array(d.joint_min_rad)) and np.all(q <= np.array(d.joint_max_rad))
    assert np.allclose(q[0], c.center_rad) and np.allclose(q[-1], c.center_rad) and np.allclose(qd[[0, -1]], 0)
    assert ev["cond"] < 200
    # and run as a law, with every safety in place: no fault, no saturation, back at rest
    s = sim.run(cfg, c.duration_s + 2.0)
    assert not s["faults"] and s["saturated_fraction"] == 0.0
    assert max(s["max_abs_torque_nm"][i] / d.torque_limit_nm[i] for i in range(3)) < 0.8


def test_the_laws_reference_is_the_designed_trajectory(exc_config):
    from omni_hil.control.laws.excitation import reference_at

    c = load_config(exc_config).controller.section()
    start = (0.01, -0.25, -0.49)
    for t in np.linspace(-1.0, c.duration_s + 1.0, 301):
        q, qd, _ = trajectory(c, np.array([t]), np.array(start))
        q1, qd1 = reference_at(c, float(t), start)
        assert np.allclose(q[0], q1, atol=1e-12) and np.allclose(qd[0], qd1, atol=1e-12)


def test_the_excitation_faults_rather_than_jump_from_a_far_start(exc_config):
    cfg = with_overrides(load_config(exc_config), {"emulator.initial_q_rad": [0.2, -0.26, -0.5]})
    s = sim.run(cfg, 1.0)
    assert s["faults"] and s["faults"][0]["reason"] == START_POSE_FAULT and s["max_abs_torque_nm"] == [0, 0, 0]


def test_identify_recovers_the_secret_plant(logs):
    r = identify.identify([logs["exc"]], [logs["val"]])
    cfg_true = with_overrides(make_config(), SECRET)
    p_true, p = _truth(cfg_true), r["fit"]["p"]
    poses = identify.workspace_grid(cfg_true, 7)
    g_true, g = regressor.gravity(p_true, poses), regressor.gravity(p, poses)
    assert np.max(np.abs(g - g_true)) <= 0.03 * np.max(np.abs(g_true))            # gravity within 3 %
    m_true, m = regressor.mass_matrix(p_true, poses), regressor.mass_matrix(p, poses)
    assert np.max(np.abs(m - m_true) / np.abs(m_true).max(axis=(1, 2))[:, None, None]) <= 0.10
    for j in range(3):
        assert abs(p[8 + j] - p_true[8 + j]) <= max(0.2 * p_true[8 + j], 5e-5)      # viscous
        assert abs(p[11 + j] - p_true[11 + j]) <= max(0.2 * p_true[11 + j], 0.5e-3)  # Coulomb
    assert max(r["validation"]["relative_error"]) <= 0.05
    assert r["mass_matrix_positive_definite"] and r["twin"] is not None


def test_identify_writes_the_twin_and_the_report(logs, tmp_path, capsys):
    out = tmp_path / "id"
    assert cli.main(["identify", str(logs["exc"]), "--validate", str(logs["val"]), "--out", str(out)]) == 0
    body = json.loads((out / "identification.json").read_text())
    assert set(body["parameters"]) == set(regressor.names()) and body["validation"]["samples"] > 1000
    assert all(v["standard_error"] >= 0 for v in body["parameters"].values())
    twin_cfg = load_config(out / "twin.yaml")          # a config that loads, extending the default
    plant = make_config().emulator.plant                 # the twin moves no length
    assert (twin_cfg.emulator.plant.l1_m, twin_cfg.emulator.plant.l2_m) == (plant.l1_m, plant.l2_m)
    p = _truth(twin_cfg)
    assert np.allclose(p, [body["parameters"][n]["value"] for n in regressor.names()], rtol=1e-6, atol=1e-12)
    assert (out / "identify_fitting.png").stat().st_size > 0 and (out / "identify_validation.png").stat().st_size > 0


def test_a_log_of_the_paper_law_does_not_determine_the_arm(logs):
    exc = identify.fit(identify.load([logs["exc"]], identify.Options())[0], 0.01)
    paper, _ = identify.load([logs["paper_law"]], identify.Options(min_speed_rad_s=0.0))
    f = identify.fit(paper, 0.01)
    assert f["cond"] > 3 * exc["cond"]
    # with every sample it can take, the turret's parameters stay undetermined: no twin
    for speed in (0.001, 0.02):
        r = identify.identify([logs["paper_law"]], [], identify.Options(min_speed_rad_s=speed))
        assert r["twin"] is None and {"m11_const", "s3sq", "b1"} <= set(r["undetermined"]), r["undetermined"]


def test_identify_refuses_a_log_where_nothing_moves(tmp_path, capsys):
    assert cli.main(["sim", "--duration", "3", "--config", "default", "--set", "reference.x_amplitude_m=0",
                     "--set", "reference.circle_radius_m=0", "--set", "reference.blend_s=0",
                     "--out", str(tmp_path / "still")]) == 0
    assert cli.main(["identify", str(tmp_path / "still" / "sim.mcap"), "--out", str(tmp_path / "o")]) == 2
    assert "moves" in capsys.readouterr().err or "stretch" in capsys.readouterr().err


def test_the_twin_of_a_sim_log_on_its_own_plant_has_no_gap(logs, tmp_path):
    cfg, _, zeroed = twin.logged_run(logs["paper_law"])
    assert zeroed == []
    own = tmp_path / "own.yaml"
    e = with_overrides(make_config(), SECRET).emulator
    own.write_text(yaml.safe_dump({"extends": "default.yaml", "emulator": {
        "plant": e.plant.model_dump(), "friction": e.friction.model_dump(), "mismatch": e.mismatch.model_dump()}}))
    r = twin.compare(logs["paper_law"], own)
    assert r["twin"]["rms_theta_difference_rad"] == 0.0 and r["twin"]["rms_x_difference_m"] == 0.0
    assert r["twin"]["sim_rms_error_m"] == pytest.approx(r["logged_rms_error_m"], rel=1e-12)
    assert r["nominal"]["rms_x_difference_m"] > 1e-5      # the recorded (nominal) emulator is not the plant


def test_the_identified_twin_tracks_like_the_log(logs, tmp_path):
    out = tmp_path / "id"
    assert cli.main(["identify", str(logs["exc"]), "--out", str(out)]) == 0
    r = twin.compare(logs["paper_law"], out / "twin.yaml")
    assert abs(r["twin"]["tracking_rms_relative_difference"]) <= 0.10
    assert r["twin"]["rms_x_difference_m"] < r["nominal"]["rms_x_difference_m"]
    assert not math.isnan(r["nominal"]["sim_rms_error_m"])


def test_demo_plant_set_takes_only_the_emulators_fields(tmp_path):
    from omni_hil.config import ConfigError
    from omni_hil.tools import demo

    with pytest.raises(ConfigError, match="controller.law"):
        demo.run(make_config(), 1.0, tmp_path, plant_overrides={"controller.law": "pd_gravity"})
