"""The HD ↔ paper joint map: angles invert, and torques map by the dual, so the power is
the same in both frames for every mapping the config allows."""

import itertools
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from omni_bridge.joint_map import JointMap

finite = st.floats(-10.0, 10.0, allow_nan=False)
vec = st.tuples(finite, finite, finite)
maps = st.builds(JointMap, st.tuples(*[st.sampled_from([-1, 1])] * 3),
                 st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3), st.booleans())


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _apply(m, q):
    return tuple(_dot(row, q) for row in m)


@given(maps, vec, vec, vec)
@settings(max_examples=500, deadline=None)
def test_the_torque_map_is_power_consistent(jm, q, qdot, tau):
    """τ_hdᵀ q̇_hd = τᵀ θ̇, with θ̇ = L q̇_hd the derivative of to_paper."""
    L = jm.matrix()
    theta_dot = _apply(L, qdot)
    h = 1e-6
    numeric = tuple((a - b) / h for a, b in zip(jm.to_paper(tuple(qi + h * di for qi, di in zip(q, qdot))),
                                               jm.to_paper(q)))
    assert all(math.isclose(n, t, abs_tol=1e-3 * (1 + abs(t))) for n, t in zip(numeric, theta_dot))
    p_hd = _dot(jm.torque_to_hd(tau), qdot)
    p = _dot(tau, theta_dot)
    assert math.isclose(p_hd, p, rel_tol=1e-9, abs_tol=1e-9)


@given(maps, vec, vec)
@settings(max_examples=300, deadline=None)
def test_angles_and_torques_invert(jm, q, tau):
    back = jm.to_hd(jm.to_paper(q))
    assert all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(back, q))
    tb = jm.torque_to_paper(jm.torque_to_hd(tau))
    assert all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(tb, tau))


def test_the_published_convention():
    """The ROS drivers' turret is the negated HD j0; with a relative elbow θ3 = q2 + q3."""
    jm = JointMap((-1, 1, 1), (0.0, 0.0, 0.0), False)
    assert jm.to_paper((0.3, 0.2, 0.1)) == (-0.3, 0.2, 0.1)
    assert jm.torque_to_hd((0.01, 0.02, 0.03)) == (-0.01, 0.02, 0.03)
    rel = JointMap((1, 1, 1), (0.0, 0.0, 0.0), True)
    assert rel.to_paper((0.0, 0.2, 0.1)) == (0.0, 0.2, 0.30000000000000004)
    # a torque on the absolute elbow loads the shoulder's motor too when the elbow is relative
    assert rel.torque_to_hd((0.0, 0.0, 0.05)) == (0.0, 0.05, 0.05)


def test_the_matrix_carries_each_sign():
    for sign in itertools.product((-1, 1), repeat=3):
        jm = JointMap(sign, (0.1, -0.2, 0.3), False)
        L = jm.matrix()
        assert all(L[i][i] == sign[i] for i in range(3))
