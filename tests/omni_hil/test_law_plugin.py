"""examples/law_plugin: a control law from a package of its own, found through its entry
point (omni_hil.laws), checked with omni_hil.testing.check_law, and run by the commands."""

import json
import math
import os
import random
import shutil
import subprocess
import sys

import pytest

from omni_hil.config import load_config
from omni_hil.control import kinematics as kin
from omni_hil.testing import check_law
from tests.support import REPO
from tests.support.cli import env
from tests.support.laws import PLUGIN, PLUGIN_CONFIG, install_plugin, plugin_module


def test_its_pyproject_registers_the_law_its_module_defines():
    tomllib = pytest.importorskip("tomllib")       # Python 3.11 on
    meta = tomllib.loads((PLUGIN / "pyproject.toml").read_text())
    assert meta["project"]["entry-points"]["omni_hil.laws"] == {"joint_pd": "omni_hil_joint_pd:JointPd"}
    assert plugin_module().JointPd.name == "joint_pd"


def test_inverse_kinematics_inverts_the_nominal_forward_kinematics(cfg):
    ik = plugin_module().inverse_kinematics
    k, d = cfg.kinematics, cfg.device
    rng, n = random.Random(0), 0
    while n < 500:
        q = tuple(rng.uniform(lo, hi) for lo, hi in zip(d.joint_min_rad, d.joint_max_rad))
        x = kin.forward(q, k.l1_m, k.l2_m, k.ly_m, k.lz_m)
        if not d.elbow_min_rad <= q[2] - q[1] <= d.elbow_max_rad or math.hypot(x[0], x[2] + k.lz_m) < 0.02:
            continue
        if k.l1_m * math.cos(q[1]) + k.l2_m * math.sin(q[2]) <= 0.0:     # the tip behind the turret axis
            continue
        n += 1
        assert ik(x, k.l1_m, k.l2_m, k.ly_m, k.lz_m) == pytest.approx(q, abs=1e-9)


def test_the_example_law_keeps_what_every_law_must(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch)
    cfg = load_config(PLUGIN_CONFIG)
    assert cfg.controller.law == "joint_pd"
    report = check_law(plugin_module().JointPd, cfg)
    assert report.estimates == 3 and report.faults == 0


def test_the_example_law_tracks_in_the_simulator(tmp_path, monkeypatch):
    from omni_hil.tools import sim

    install_plugin(tmp_path, monkeypatch)
    cfg = load_config(PLUGIN_CONFIG)
    ests = []
    s = sim.run(cfg, 10.0, on_cycle=lambda _s, d: ests.append(d.phi_hat_m))
    assert s["law"] == "joint_pd" and s["faults"] == [] and s["rms_error_m"] < 1e-3
    assert len(s["phi_hat_final"]) == 3 and s["phi_hat_within_bounds"] is True
    assert s["estimates"]["names"] == ["d1", "d2", "d3"] and len(ests[-1]) == 3


def test_a_config_that_names_it_needs_it_installed(cfg):
    from omni_hil.config import ConfigError
    from omni_hil.config.schema import installed_laws

    if "joint_pd" in installed_laws():
        pytest.skip("the example plugin is installed in this environment")
    with pytest.raises(ConfigError, match=r"controller\.law: no control law named 'joint_pd' is installed"):
        load_config(PLUGIN_CONFIG)


@pytest.mark.process
@pytest.mark.slow     # pip installs the example plugin, then sim, replay and a demo: 10-12 s
def test_installed_with_pip_it_runs_in_sim_replay_and_demo(tmp_path):
    """pip installs the example (offline: no build isolation, no index) into a directory of
    its own on PYTHONPATH, so the project's venv stays as it was; the commands find the law."""
    src, target = tmp_path / "src", tmp_path / "site"
    shutil.copytree(PLUGIN, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                          "--no-index", "--target", str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (target / "omni_hil_joint_pd.py").is_file() and list(target.glob("omni_hil_joint_pd-*.dist-info"))
    e = env({"PYTHONPATH": os.pathsep.join([str(REPO), str(target), os.environ.get("PYTHONPATH", "")])})

    def omni_hil(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "omni_hil.cli", *args], cwd=tmp_path, env=e,
                              capture_output=True, text=True, timeout=180)

    res = omni_hil("sim", "--config", str(PLUGIN_CONFIG), "--duration", "10", "--out", str(tmp_path / "sim"))
    assert res.returncode == 0, res.stderr
    assert "joint_pd" in res.stdout and "mN·m" in res.stdout
    s = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert s["law"] == "joint_pd" and s["faults"] == [] and len(s["phi_hat_final"]) == 3

    res = omni_hil("replay", "--check", str(tmp_path / "sim" / "sim.mcap"))
    assert res.returncode == 0, res.stderr + res.stdout
    assert "identical, 1000 cycles" in res.stdout

    res = omni_hil("demo", "--config", str(PLUGIN_CONFIG), "--duration", "5", "--out", str(tmp_path / "demo"),
                   "--set", "daemon.stale_after_periods=20", "--set", "device.watchdog_periods=20")
    assert res.returncode == 0, res.stderr + res.stdout
    s = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert s["law"] == "joint_pd" and len(s["phi_hat_final"]) == 3
    log = next((tmp_path / "demo").glob("run-*.mcap"))
    res = omni_hil("replay", "--check", str(log))
    assert res.returncode == 0 and "decisions identical" in res.stdout, res.stderr + res.stdout

    # the project's own environment never saw it
    from omni_hil.config.schema import installed_laws

    if "joint_pd" in installed_laws():
        return      # installed here by hand: nothing to say about the test's own install
    res = subprocess.run([sys.executable, "-m", "omni_hil.cli", "check-config", "--config", str(PLUGIN_CONFIG)],
                         cwd=tmp_path, env=env(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "no control law named 'joint_pd' is installed" in res.stderr
