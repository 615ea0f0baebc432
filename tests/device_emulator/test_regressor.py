"""omni_hil.control.regressor against the emulator's own dynamics: Y·p is its inverse
dynamics, and the plant mapped back from p has the same dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from device_emulator import dynamics
from omni_hil.config import with_overrides
from omni_hil.control import regressor
from tests.support.config import make_config


def _random_plant(rng: np.random.Generator):
    base = make_config()
    p = base.emulator.plant
    s = lambda lo, hi: float(rng.uniform(lo, hi))      # noqa: E731
    over = {f"emulator.plant.{k}": getattr(p, k) * s(0.5, 1.5)
            for k in ("m2_kg", "lc2_m", "i2p_kgm2", "i2t_kgm2", "i2l_kgm2", "m3_kg", "lc3_m", "i3p_kgm2",
                      "i3t_kgm2", "i3l_kgm2", "i1_kgm2")}
    over["emulator.plant.rotor_inertia_kgm2"] = [r * s(0.5, 1.5) for r in p.rotor_inertia_kgm2]
    over["emulator.friction.viscous_nm_s_per_rad"] = [s(0.0, 2e-3) for _ in range(3)]
    over["emulator.friction.coulomb_nm"] = [s(0.0, 0.02) for _ in range(3)]
    over["emulator.mismatch.payload_kg"] = s(0.0, 0.05)
    return with_overrides(base, over)


def _inverse_dynamics(cfg, q, qd, qdd):
    body, forces = dynamics.from_config(cfg.emulator, cfg.device)
    m = np.array(dynamics.mass_matrix(body, q))
    c = np.array(dynamics.coriolis_matrix(body, q, qd))
    g = np.array(dynamics.gravity(body, q))
    fr = cfg.emulator.friction
    f = np.array(fr.viscous_nm_s_per_rad) * qd + np.array(fr.coulomb_nm) * np.tanh(np.array(qd) / fr.tanh_velocity_rad_s)
    return m @ qdd + c @ qd + g + f


def _states(rng, n):
    q = np.column_stack([rng.uniform(-0.9, 0.9, n), rng.uniform(-0.5, 1.6, n), rng.uniform(-0.9, 1.2, n)])
    return q, rng.normal(0, 2.0, (n, 3)), rng.normal(0, 20.0, (n, 3))


@pytest.mark.parametrize("seed", range(5))
def test_y_times_p_is_the_emulators_inverse_dynamics(seed):
    rng = np.random.default_rng(seed)
    cfg = _random_plant(rng)
    emu = cfg.emulator
    p = regressor.base_from_plant(emu.plant.model_dump(), emu.friction.model_dump(), emu.mismatch.payload_kg)
    q, qd, qdd = _states(rng, 50)
    y = regressor.regressor(q, qd, qdd, emu.friction.tanh_velocity_rad_s)
    for n in range(len(q)):
        want = _inverse_dynamics(cfg, tuple(q[n]), tuple(qd[n]), qdd[n])
        assert np.allclose(y[n] @ p, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_the_plant_mapped_back_has_the_same_dynamics(seed):
    rng = np.random.default_rng(100 + seed)
    cfg = _random_plant(rng)
    emu = cfg.emulator
    p = regressor.base_from_plant(emu.plant.model_dump(), emu.friction.model_dump(), emu.mismatch.payload_kg)
    mapped = regressor.plant_from_base(p, emu.plant.model_dump(), emu.friction.tanh_velocity_rad_s)
    twin = with_overrides(cfg, {"emulator.plant": mapped["plant"], "emulator.friction": mapped["friction"],
                                "emulator.mismatch.payload_kg": 0.0})
    p2 = regressor.base_from_plant(twin.emulator.plant.model_dump(), twin.emulator.friction.model_dump(), 0.0)
    assert np.allclose(p2, p, rtol=1e-9, atol=1e-15)
    q, qd, qdd = _states(rng, 20)
    for n in range(len(q)):
        a = _inverse_dynamics(cfg, tuple(q[n]), tuple(qd[n]), qdd[n])
        b = _inverse_dynamics(twin, tuple(q[n]), tuple(qd[n]), qdd[n])
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)


def test_an_unphysical_parameter_set_is_refused():
    cfg = make_config()
    emu = cfg.emulator
    p = regressor.base_from_plant(emu.plant.model_dump(), emu.friction.model_dump())
    p[7] = -0.01                                   # a forearm whose centre of mass is above the elbow's axis
    with pytest.raises(regressor.MappingError, match="g3"):
        regressor.plant_from_base(p, emu.plant.model_dump(), 0.01)
