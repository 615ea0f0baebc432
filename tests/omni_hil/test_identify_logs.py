"""What `omni-hil identify` makes of a short log, in process and fast: a log of the paper's
law does not determine the arm (it says what is missing and writes no twin), an
excitation does, and the twin keeps the config's geometry (its lengths are kinematics, not
identified)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from omni_hil import cli
from omni_hil.config import load_config, with_overrides
from omni_hil.control import regressor
from omni_hil.control.kinematics import forward
from omni_hil.tools import excite, identify
from tests.support.config import make_config
from tests.support.unit_logs import log_on_plant

# seconds each: sims of 10 s logged, identify and twin on them (make test, not test-fast)
pytestmark = pytest.mark.long

# a plant the daemon's config does not know (heavier forearm, more turret inertia, other friction)
UNIT = {"emulator.plant.m3_kg": 0.056, "emulator.plant.lc3_m": 0.095, "emulator.plant.i1_kgm2": 3.0e-4,
        "emulator.friction.viscous_nm_s_per_rad": [9.0e-4, 3.0e-4, 6.0e-4],
        "emulator.friction.coulomb_nm": [0.0, 0.006, 0.013]}

# 10 s of the design `excite.design(default, Design(duration_s=20, starts=1))` finds (rounded):
# cond(Y) 3.8, within every limit
EXCITATION = {"kp_nm_per_rad": [0.6, 0.8, 0.6], "kd_nm_s_per_rad": [0.012, 0.015, 0.012],
              "center_rad": [0.0, -0.26, -0.5], "start_tolerance_rad": 0.05, "base_frequency_hz": 0.1,
              "ramp_s": 3.0, "duration_s": 10.0,
              "sine_rad": [[-0.792, 0.049, -0.267, 0.036, -0.151], [0.2, -0.067, 0.033, 0.087, 0.071],
                           [0.58, -0.151, -0.022, -0.106, 0.006]],
              "cosine_rad": [[0.07, -0.132, 0.049, -0.076, 0.019], [-0.615, 0.244, -0.001, 0.042, -0.073],
                             [-0.527, -0.037, 0.005, 0.007, 0.051]]}


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory) -> Path:
    """10 s of the paper's law: its 4 s blend from the inkwell, then its slow reference."""
    return log_on_plant(make_config(), UNIT, 10.0, tmp_path_factory.mktemp("paper") / "run")


@pytest.fixture(scope="module")
def excitation_log(tmp_path_factory) -> Path:
    cfg = make_config(**{"controller.law": "excitation", "controller.excitation": EXCITATION})
    c = cfg.controller.section()
    ev = excite.evaluate(cfg, excite.Design(duration_s=c.duration_s), c, excite.nominal_parameters(cfg))
    assert ev["within_limits"], ev
    return log_on_plant(cfg, UNIT, c.duration_s, tmp_path_factory.mktemp("exc") / "run")


def test_a_paper_law_log_is_refused_with_what_it_lacks(paper_log, tmp_path, capsys):
    assert cli.main(["identify", str(paper_log), "--out", str(tmp_path / "id")]) == 2
    err = capsys.readouterr().err
    # the turret never reaches --min-speed: its parameters are named, and what to do
    assert re.search(r"joint 1 at most 0\.0\d+ rad/s", err) and "--min-speed" in err, err
    assert "cannot identify m11_const, c2sq, s3sq, b1, f1" in err and "omni-hil excite" in err, err
    assert not (tmp_path / "id" / "twin.yaml").exists()


def test_below_the_default_min_speed_it_fits_but_writes_no_twin(paper_log, tmp_path, capsys):
    out = tmp_path / "id"
    assert cli.main(["identify", str(paper_log), "--min-speed", "0.02", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert not (out / "twin.yaml").exists()
    body = json.loads((out / "identification.json").read_text())
    opts = identify.Options()
    # the turret's equation rests on the 4 s blend alone: neither conditioned nor determined
    assert body["cond_Y"] > opts.max_cond
    assert {"m11_const", "c2sq", "s3sq", "b1"} <= set(body["undetermined"]), body["undetermined"]
    assert all(v > opts.max_relative_standard_error for v in body["undetermined"].values())
    assert not body["parameters"]["m11_const"]["determined"] and body["parameters"]["g3"]["determined"]
    assert body["twin"] is None and body["no_twin_reason"] in err and "m11_const" in err and "omni-hil excite" in err
    assert min(body["equations_per_joint"]) >= opts.min_samples_per_joint


def test_an_excitation_gives_a_twin_with_the_configs_geometry(excitation_log, tmp_path):
    out = tmp_path / "id"
    assert cli.main(["identify", str(excitation_log), "--out", str(out)]) == 0
    body = json.loads((out / "identification.json").read_text())
    assert body["undetermined"] == {} and body["cond_Y"] < 10
    cfg = make_config()
    twin_cfg = load_config(out / "twin.yaml")
    tp, cp = twin_cfg.emulator.plant, cfg.emulator.plant
    # the lengths are the config's, exactly, though the torques alone say another l1
    g = body["geometry"]
    assert (tp.l1_m, tp.l2_m) == (cp.l1_m, cp.l2_m) == (g["l1_m"], g["l2_m"])
    assert g["l1_from_torques_m"] != cp.l1_m and abs(g["l1_from_torques_m"] / cp.l1_m - 1) < 0.01
    q = (0.0, 0.3, 0.2)
    k = cfg.kinematics
    assert forward(q, tp.l1_m, tp.l2_m, k.ly_m, k.lz_m) == forward(q, cp.l1_m, cp.l2_m, k.ly_m, k.lz_m)
    # and the twin has the identified dynamics, k tied to g3 by that l1
    p = regressor.base_from_plant(twin_cfg.emulator.plant.model_dump(), twin_cfg.emulator.friction.model_dump())
    fitted = np.array([body["parameters"][n]["value"] for n in regressor.names()])
    assert np.allclose(p, fitted, rtol=1e-9, atol=1e-15)
    assert fitted[3] == pytest.approx(cp.l1_m / cp.gravity_mps2 * fitted[7], rel=1e-12)
    # close to the unit's own (10 s: gravity within 0.1 %, Coulomb within 1 mN·m)
    e = with_overrides(cfg, UNIT).emulator
    truth = regressor.base_from_plant(e.plant.model_dump(), e.friction.model_dump())
    assert np.allclose(fitted[6:8], truth[6:8], rtol=1e-3) and np.allclose(fitted[11:14], truth[11:14], atol=1e-3)
    assert "not identified" in (out / "twin.yaml").read_text()


def test_the_plant_mapped_back_keeps_the_given_lengths():
    e = with_overrides(make_config(), UNIT).emulator
    p = regressor.base_from_plant(e.plant.model_dump(), e.friction.model_dump())
    like = make_config(**{"emulator.plant.lc3_m": 0.05, "emulator.plant.lc2_m": 0.02}).emulator.plant.model_dump()
    mapped = regressor.plant_from_base(p, like, 0.01)["plant"]
    assert (mapped["l1_m"], mapped["l2_m"]) == (like["l1_m"], like["l2_m"])
    # a k that is not l1 g3 / g with that l1 has no plant of the emulator's form
    p[3] *= 1.002
    with pytest.raises(regressor.MappingError, match="l1"):
        regressor.plant_from_base(p, like, 0.01)


def test_joint_only_names_what_only_a_joints_own_motion_shows():
    assert regressor.joint_only(0) == ("m11_const", "c2sq", "s3sq", "b1", "f1")
    assert regressor.joint_only(1) == ("m22", "g2", "b2", "f2")
    assert regressor.joint_only(2, offsets=True) == ("m33", "g3", "b3", "f3")



def test_the_twins_lengths_are_the_emulated_arms_else_the_kinematics():
    # a sim's config: the emulated arm's lengths (which may differ from what the controller assumes)
    sim_cfg = make_config(**{"emulator.plant.l1_m": 0.131, "kinematics.l1_m": 0.135})
    assert identify.like_plant(sim_cfg)["l1_m"] == 0.131
    # a real unit's config has no emulator: its kinematics, not the shipped default's plant
    real = with_overrides(load_config("real-omni"), {"kinematics.l1_m": 0.135, "kinematics.l2_m": 0.134})
    assert real.emulator is None
    like = identify.like_plant(real)
    assert (like["l1_m"], like["l2_m"]) == (0.135, 0.134)
    assert like["m3_kg"] == load_config("default").emulator.plant.m3_kg


def test_a_slow_log_is_refused_to_fit_but_validates_a_fit(excitation_log, paper_log, tmp_path):
    """The motion rule is for the fitting logs: a validation log identifies nothing, so the
    paper's law's slow log validates an excitation's fit (its samples that move at all)."""
    out = tmp_path / "id"
    assert cli.main(["identify", str(excitation_log), "--validate", str(paper_log), "--out", str(out)]) == 0
    body = json.loads((out / "identification.json").read_text())
    assert body["validation"] is not None and len(body["validation"]["residual_rms_nm"]) == 3
    assert (out / "twin.yaml").is_file()


def test_the_twin_of_an_excitation_reports_no_tracking_error(excitation_log, tmp_path, capsys):
    """An excitation tracks a joint trajectory of its own: the twin's report shows the θ and
    x gap, and a dash for the error against x_ref (it printed 113.7 mm, meaningless)."""
    assert cli.main(["identify", str(excitation_log), "--out", str(tmp_path / "id")]) == 0
    capsys.readouterr()
    assert cli.main(["twin", str(excitation_log), "--plant", str(tmp_path / "id" / "twin.yaml"),
                     "--out", str(tmp_path / "tw"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"rms tracking error\s+—\s+—", out) and "relative to the log" not in out, out
    assert "rms θ difference" in out
    assert json.loads((tmp_path / "tw" / "twin.json").read_text())["tracks_reference"] is False
