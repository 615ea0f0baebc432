import math

import pytest

from device_emulator.plant import Plant
from omni_hil.config import with_overrides
from tests.support.cli import run_cli


def frictionless(cfg):
    return with_overrides(cfg, {
        "emulator.friction.viscous_nm_s_per_rad": [0, 0, 0], "emulator.friction.coulomb_nm": [0, 0, 0],
        "device.joint_min_rad": [-9, -9, -9], "device.joint_max_rad": [9, 9, 9],
        "device.elbow_min_rad": -20, "device.elbow_max_rad": 20,
        "emulator.initial_q_rad": [0.2, 0.3, -0.5],
    })


def energy_drift(cfg, dt_s):
    p = Plant(with_overrides(frictionless(cfg), {"emulator.physics_dt_s": dt_s}))
    p.qd = (1.0, -0.5, 0.8)
    e0 = p.energy()
    p.advance(round(2.0 / dt_s))  # 2 s of free motion, falling and swinging
    assert max(abs(v) for v in p.qd) > 0.5  # it really moved
    return abs(p.energy() - e0) / abs(e0)


def test_energy_is_conserved_without_friction(cfg):
    coarse = energy_drift(cfg, cfg.emulator.physics_dt_s)
    fine = energy_drift(cfg, cfg.emulator.physics_dt_s / 2)
    assert coarse < 1e-6
    assert fine < coarse / 8  # fourth order: halving the step cuts the error ~16x


def test_friction_dissipates(cfg):
    p = Plant(cfg)
    p.qd = (1.0, 0.0, 0.0)
    e0 = p.energy()
    p.advance(500)
    assert p.energy() < e0


def test_device_clamp_and_garbage_torque(cfg):
    p = Plant(cfg)
    assert p.apply_torque((1.0, -1.0, 0.05)) == (0.2, -0.35, 0.05)
    assert p.apply_torque((math.nan, 0.1, 0.1)) == (0.0, 0.0, 0.0)
    assert p.apply_torque((math.inf, 0.1, 0.1)) == (0.0, 0.0, 0.0)


def test_encoder_quantisation(cfg):
    p = Plant(cfg)
    counts = p.read_counts()
    lsb = 2 * math.pi / cfg.device.counts_per_rev
    assert counts == (0, round(-0.26 / lsb), round(-0.5 / lsb))
    for c, q in zip(counts, p.q):
        assert abs(c * lsb - q) <= lsb / 2


def test_noise_is_seeded(cfg):
    c = with_overrides(cfg, {"emulator.noise.encoder_sigma_counts": 3.0})
    a, b = Plant(c), Plant(c)
    ra = [a.read_counts() for _ in range(50)]
    assert ra == [b.read_counts() for _ in range(50)]
    assert len(set(ra)) > 5
    other = Plant(with_overrides(c, {"emulator.noise.seed": 2}))
    assert [other.read_counts() for _ in range(50)] != ra


def test_unpowered_arm_falls_onto_its_hard_stops(cfg):
    p = Plant(cfg)
    p.advance(3000)
    lo = cfg.device.joint_min_rad
    assert p.q[1] == pytest.approx(lo[1], abs=0.005)  # resting on the stop, within a few mrad
    assert all(abs(v) < 0.05 for v in p.qd)
    assert p.t_ns == 3_000_000_000


@pytest.mark.process
def test_model_command_prints_the_model():
    res = run_cli("device_emulator.cli", "--print-model", "--q", "0", "-0.26", "-0.5")
    assert res.returncode == 0, res.stderr
    assert "78.6" in res.stdout and "-23.2" in res.stdout
    res = run_cli("device_emulator.cli", "--print-model", "--set", "emulator.plant.m2_kg=-1")
    assert res.returncode == 2 and "emulator.plant.m2_kg" in res.stderr
