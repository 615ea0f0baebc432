import math

import pytest

from omni_hil.control import estimator


def test_constant_velocity_is_recovered_from_quantised_counts():
    rad_per_count = 2 * math.pi / 15000
    dt, v_true = 0.01, (0.2, -0.1, 0.05)
    st = estimator.initial((0.0, 0.0, 0.0))
    for k in range(1, 400):
        q = tuple(math.floor(v * k * dt / rad_per_count + 0.5) * rad_per_count for v in v_true)
        st = estimator.update(st, q, dt, 10.0)
    for est, v in zip(st.qd_rad_s, v_true):
        assert est == pytest.approx(v, abs=0.03)


def test_step_response_has_the_configured_cutoff():
    dt, fc = 0.001, 5.0
    st = estimator.initial((0.0, 0.0, 0.0))
    n = round(1 / (2 * math.pi * fc) / dt)  # one time constant
    for k in range(1, n + 1):
        st = estimator.update(st, (k * dt * 1.0, 0.0, 0.0), dt, fc)
    assert st.qd_rad_s[0] == pytest.approx(1 - math.exp(-1), abs=0.01)
