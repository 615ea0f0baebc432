"""The emulator's model: structural properties, and a cross-check against MuJoCo."""

import math

import numpy as np
import pytest

from device_emulator import dynamics as dyn


@pytest.fixture(scope="module")
def body(cfg):
    return dyn.body(cfg.emulator.plant, cfg.emulator.mismatch)


def states(n, seed=0, vel=2.0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield tuple(rng.uniform([-0.98, -0.6, -1.0], [0.98, 1.75, 1.3])), tuple(rng.normal(0, vel, 3))


def M(b, q):
    return np.array(dyn.mass_matrix(b, q))


def test_model_figures_of_the_model_page(body):
    q0 = (0.0, -0.26, -0.5)
    assert dyn.gravity(body, q0) == pytest.approx((0.0, 0.0786, -0.0233), abs=1e-4)
    assert np.diag(M(body, q0)) == pytest.approx([7.6e-4, 1.09e-3, 7.0e-4], rel=0.01)


def test_mass_matrix_symmetric_positive_definite(body):
    for q, _ in states(200):
        m = M(body, q)
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 1e-5


def test_mdot_minus_2c_is_skew_symmetric(body):
    h = 1e-6
    for q, qd in states(50, 1):
        qp = tuple(a + h * b for a, b in zip(q, qd))
        qm = tuple(a - h * b for a, b in zip(q, qd))
        mdot = (M(body, qp) - M(body, qm)) / (2 * h)
        n = mdot - 2 * np.array(dyn.coriolis_matrix(body, q, qd))
        assert np.abs(n + n.T).max() < 1e-8


def test_c_equals_christoffel_symbols_of_m(body):
    h = 1e-6
    for q, qd in states(30, 2):
        dm = []
        for k in range(3):
            e = np.eye(3)[k] * h
            dm.append((M(body, np.add(q, e)) - M(body, np.subtract(q, e))) / (2 * h))
        c = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                c[i, j] = sum(0.5 * (dm[k][i, j] + dm[j][i, k] - dm[i][k, j]) * qd[k] for k in range(3))
        np.testing.assert_allclose(np.array(dyn.coriolis_matrix(body, q, qd)), c, atol=1e-9)


def test_gravity_is_the_gradient_of_the_potential(body):
    h = 1e-6
    for q, _ in states(50, 3):
        fd = [(dyn.potential_energy(body, np.add(q, np.eye(3)[k] * h))
               - dyn.potential_energy(body, np.subtract(q, np.eye(3)[k] * h))) / (2 * h) for k in range(3)]
        np.testing.assert_allclose(dyn.gravity(body, q), fd, atol=1e-9)


def test_hot_path_acceleration_matches_the_matrices(cfg, body):
    dev = cfg.device
    f = dyn.from_config(cfg.emulator, dev)[1]
    acc = dyn.make_acceleration(body, f)
    rng = np.random.default_rng(4)
    for q, qd in states(100, 4, vel=0.05):  # slow: friction's tanh is in its steep part
        q = tuple(np.array(q) * 1.2)         # some outside the limits: hard stops engage
        tau = tuple(rng.normal(0, 0.1, 3))
        fr = cfg.emulator.friction
        stop = dyn.stop_torques(f, q, qd)
        rhs = (np.array(tau) - np.array(dyn.coriolis_matrix(body, q, qd)) @ qd - dyn.gravity(body, q)
               - np.array(fr.viscous_nm_s_per_rad) * qd
               - np.array(fr.coulomb_nm) * np.tanh(np.array(qd) / fr.tanh_velocity_rad_s) + stop)
        np.testing.assert_allclose(acc(q, qd, tau), np.linalg.solve(M(body, q), rhs), rtol=1e-9, atol=1e-9)


def test_hard_stops_push_out_and_never_pull_in(cfg):
    dev = cfg.device
    f = dyn.forces(cfg.emulator.friction, cfg.emulator.hard_stop, dev.joint_min_rad, dev.joint_max_rad)
    lo = dev.joint_min_rad[1]
    assert dyn.stop_torque(f, 1, lo - 0.01, 0.0) == pytest.approx(0.5)
    assert dyn.stop_torque(f, 1, lo - 0.001, 10.0) == 0.0  # leaving fast: the damper does not pull
    assert dyn.stop_torque(f, 1, lo + 0.001, -10.0) == 0.0
    assert dyn.stop_torque(f, 1, dev.joint_max_rad[1] + 0.01, 0.0) == pytest.approx(-0.5)


def test_the_linkage_stop_bounds_the_elbow(cfg):
    f = dyn.from_config(cfg.emulator, cfg.device)[1]
    hi = cfg.device.elbow_max_rad
    q = (0.0, 0.2, 0.2 + hi + 0.01)          # θ3 − θ2 one centiradian past its limit
    t = dyn.elbow_stop_torques(f, q, (0.0, 0.0, 0.0))
    assert t[2] == pytest.approx(-0.5) and t[1] == pytest.approx(0.5)   # closes the elbow
    assert dyn.elbow_stop_torques(f, (0.0, 0.2, 0.3), (0.0, 0.0, 0.0)) == (0.0, -0.0, 0.0)


def test_payload_is_merged_as_a_point_mass_at_the_tip(cfg):
    p = cfg.emulator.plant
    mp = 0.02
    b0 = dyn.body(p, cfg.emulator.mismatch)
    b1 = dyn.body(p, cfg.emulator.mismatch.model_copy(update={"payload_kg": mp}))
    q = (0.2, 0.3, 0.4)
    g0, g1 = dyn.gravity(b0, q), dyn.gravity(b1, q)
    assert g1[1] - g0[1] == pytest.approx(p.gravity_mps2 * mp * p.l1_m * math.cos(q[1]))
    assert g1[2] - g0[2] == pytest.approx(p.gravity_mps2 * mp * p.l2_m * math.sin(q[2]))
    assert M(b1, q)[2, 2] - M(b0, q)[2, 2] == pytest.approx(mp * p.l2_m ** 2)


# ------------------------------------------------------------- independent engine
def mujoco_model(p):
    """The same arm as a serial chain in MuJoCo: θ1 about −y, θ2 about −x, and a relative
    elbow q3 = θ3 − θ2 − π/2 (MuJoCo's joints are relative; the Omni's θ3 is absolute)."""
    mujoco = pytest.importorskip("mujoco")
    xml = f"""
<mujoco>
  <option gravity="0 {-p.gravity_mps2} 0"/>
  <worldbody>
    <body name="turret">
      <joint name="j1" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" mass="1e-6" diaginertia="{p.i1_kgm2} {p.i1_kgm2} {p.i1_kgm2}"/>
      <body name="upper">
        <joint name="j2" type="hinge" axis="-1 0 0"/>
        <inertial pos="0 0 {p.lc2_m}" mass="{p.m2_kg}" diaginertia="{p.i2p_kgm2} {p.i2t_kgm2} {p.i2l_kgm2}"/>
        <body name="fore" pos="0 0 {p.l1_m}">
          <joint name="j3" type="hinge" axis="-1 0 0"/>
          <inertial pos="0 0 {p.lc3_m}" mass="{p.m3_kg}" diaginertia="{p.i3p_kgm2} {p.i3t_kgm2} {p.i3l_kgm2}"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""
    return mujoco, mujoco.MjModel.from_xml_string(xml)


def test_forward_dynamics_agree_with_mujoco(cfg, monkeypatch):
    # physics only: no GL backend (loading glfw, mujoco's default, runs a process to read its version)
    monkeypatch.setenv("MUJOCO_GL", "disable")
    p = cfg.emulator.plant.model_copy(update={"rotor_inertia_kgm2": (0.0, 0.0, 0.0)})
    b = dyn.body(p, cfg.emulator.mismatch)
    free = dyn.forces(cfg.emulator.friction.model_copy(update={
        "viscous_nm_s_per_rad": (0.0, 0.0, 0.0), "coulomb_nm": (0.0, 0.0, 0.0)}),
        cfg.emulator.hard_stop, (-10.0,) * 3, (10.0,) * 3)
    acc = dyn.make_acceleration(b, free)
    mujoco, model = mujoco_model(p)
    data = mujoco.MjData(model)
    T = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 1]], dtype=float)  # θ̇ = T q̇
    Ti = np.linalg.inv(T)
    rng = np.random.default_rng(5)
    for q, qd in states(200, 5):
        tau = rng.normal(0, 0.1, 3)
        data.qpos[:] = [q[0], q[1], q[2] - q[1] - math.pi / 2]
        data.qvel[:] = Ti @ qd
        data.qfrc_applied[:] = T.T @ tau
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(T @ data.qacc, acc(q, qd, tuple(tau)), rtol=1e-7, atol=1e-7)
        m_q = np.zeros((3, 3))
        if hasattr(data, "qM"):   # MuJoCo 3: (model, dst, qM); MuJoCo 4: (model, data, dst)
            mujoco.mj_fullM(model, m_q, data.qM)
        else:
            mujoco.mj_fullM(model, data, m_q)
        np.testing.assert_allclose(Ti.T @ m_q @ Ti, M(b, q), rtol=1e-9, atol=1e-6 * 1e-6)
