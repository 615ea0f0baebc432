import numpy as np
import pytest

from omni_hil.control.reference import paper_trajectory, reference


def test_paper_trajectory_eq42(cfg):
    x, v = paper_trajectory(cfg.reference, 0.0)
    assert x == pytest.approx((0.0, -0.03, -0.05))
    x, _ = paper_trajectory(cfg.reference, 1e6)
    assert x[0] == pytest.approx(0.05)


def test_derivatives_match_finite_differences(cfg):
    h = 1e-5
    for t in (0.0, 0.5, 2.0, 3.9, 4.0, 17.3, 90.0):
        for fn in (lambda s: paper_trajectory(cfg.reference, s), lambda s: reference(cfg.reference, s, (0.01, -0.12, -0.1))):
            _, v = fn(t)
            fd = (np.array(fn(t + h)[0]) - np.array(fn(max(t - h, 0.0))[0])) / (h + min(h, t))
            np.testing.assert_allclose(v, fd, atol=2e-6)


def test_blend_starts_at_rest_at_the_start_pose_and_ends_on_xd(cfg):
    x0 = (0.0, -0.128, -0.103)
    x, v = reference(cfg.reference, 0.0, x0)
    assert x == pytest.approx(x0) and v == pytest.approx((0, 0, 0))
    T = cfg.reference.blend_s
    assert reference(cfg.reference, T, x0) == paper_trajectory(cfg.reference, T)
    a, _ = reference(cfg.reference, T - 1e-9, x0)
    assert a == pytest.approx(paper_trajectory(cfg.reference, T)[0], abs=1e-9)


def test_zero_blend_is_the_papers_step(cfg):
    r = cfg.reference.model_copy(update={"blend_s": 0.0})
    assert reference(r, 0.0, (1.0, 1.0, 1.0)) == paper_trajectory(r, 0.0)


def test_the_acceleration_is_the_derivative_of_the_velocity(cfg):
    from omni_hil.control.reference import paper_trajectory_with_acceleration, reference_with_acceleration

    h, x0 = 1e-6, (0.01, -0.12, -0.1)
    for t in (0.0, 0.5, 2.0, 3.9, 4.0, 17.3, 90.0):
        for fn in (lambda s: paper_trajectory_with_acceleration(cfg.reference, s),
                   lambda s: reference_with_acceleration(cfg.reference, s, x0)):
            _, _, a = fn(t)
            fd = (np.array(fn(t + h)[1]) - np.array(fn(max(t - h, 0.0))[1])) / (h + min(h, t))
            np.testing.assert_allclose(a, fd, atol=2e-5)
    # the position and velocity are those of reference(), bit for bit; at rest at the blend's ends
    for t in (0.0, 1.3, 3.99, 4.0, 12.0):
        assert reference_with_acceleration(cfg.reference, t, x0)[:2] == reference(cfg.reference, t, x0)
    assert reference_with_acceleration(cfg.reference, 0.0, x0)[2] == (0.0, 0.0, 0.0)
    assert reference_with_acceleration(cfg.reference, cfg.reference.blend_s, x0)[2] == \
        paper_trajectory_with_acceleration(cfg.reference, cfg.reference.blend_s)[2]
