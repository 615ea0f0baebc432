import math

import numpy as np
import pytest

from omni_hil.control import kinematics as kin
from omni_hil.control.laws.robust_adaptive import init as robust_adaptive_init, step as robust_adaptive_step

L1 = L2 = 0.133
LY, LZ = 0.023, 0.168


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = tuple(rng.uniform([-0.9, -0.5, -0.9], [0.9, 1.5, 1.2]))
        qd = tuple(rng.normal(0, 1.0, 3))
        yield q, qd


def test_fk_at_the_papers_start_pose():
    x = kin.forward((0.0, -0.26, -0.5), L1, L2, LY, LZ)
    assert x == pytest.approx((0.0, -0.128, -0.103), abs=5e-4)


def test_jacobian_matches_finite_differences():
    h = 1e-6
    for q, _ in random_states(50):
        j = np.array(kin.jacobian(q, L1, L2))
        fd = np.zeros((3, 3))
        for k in range(3):
            qp, qm = list(q), list(q)
            qp[k] += h
            qm[k] -= h
            fd[:, k] = (np.array(kin.forward(qp, L1, L2, LY, LZ)) - np.array(kin.forward(qm, L1, L2, LY, LZ))) / (2 * h)
        np.testing.assert_allclose(j, fd, atol=1e-8)


def test_velocity_kinematics_are_linear_in_the_lengths():
    """J θ̇ = W_j φ_j for any lengths, Eq. 5 and 41."""
    for (q, qd), (a, b) in zip(random_states(50, 1), np.random.default_rng(2).uniform(0.05, 0.2, (50, 2))):
        lhs = np.array(kin.mat_vec(kin.jacobian(q, a, b), qd))
        rhs = np.array(kin.regressor(q, qd)) @ np.array([a, b])
        np.testing.assert_allclose(lhs, rhs, atol=1e-14)


def test_inverse_and_condition():
    for q, _ in random_states(20, 3):
        j = kin.jacobian(q, L1, L2)
        ji, det = kin.inverse(j)
        np.testing.assert_allclose(np.array(j) @ np.array(ji), np.eye(3), atol=1e-9)
        assert det == pytest.approx(np.linalg.det(np.array(j)))
        c2 = np.linalg.cond(np.array(j))
        cf = kin.condition_frobenius(j, ji)
        assert c2 <= cf * (1 + 1e-12) <= 3 * c2 * (1 + 1e-12)
    ji, det = kin.inverse(((1.0, 2.0, 3.0), (2.0, 4.0, 6.0), (0.0, 0.0, 1.0)))
    assert det == 0.0 and math.isinf(ji[0][0])


def test_singularity_guard_faults_cleanly(cfg):
    """Tip on the turret axis (l1 c2 + l2 s3 = 0): Ĵ is singular; the law returns a fault
    and zero torque, never a huge one."""
    ra = cfg.controller.robust_adaptive.model_copy(update={"phi_hat0_m": (L1, L2)})
    q = (0.3, 0.0, -math.pi / 2)
    state = robust_adaptive_init(ra)
    new_state, out = robust_adaptive_step(ra, cfg.kinematics, state, q, (0.0, 0.0, 0.0),
                                          (0.01, 0.0, 0.0), (0.0, 0.0, 0.0), 0.01)
    assert out.fault == "singular_jacobian"
    assert out.torque_nm == (0.0, 0.0, 0.0)
    assert new_state == state
    # near but not at the singularity the guard still trips, on the condition number
    q_near = (0.3, 0.0, -math.pi / 2 + 0.02)
    _, out = robust_adaptive_step(ra, cfg.kinematics, state, q_near, (0.0,) * 3, (0.01, 0.0, 0.0), (0.0,) * 3, 0.01)
    assert out.fault == "singular_jacobian" and out.condition > cfg.kinematics.max_condition_number
