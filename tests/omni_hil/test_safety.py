import math

from omni_hil import safety
from omni_hil.step import ControlStep, Sample


def test_saturation_per_joint(cfg):
    s = safety.SafetyState()
    s2, out = safety.apply(cfg.safety, s, 0, (1.0, -1.0, 0.01), None)
    assert out.torque_nm == (0.2, -0.35, 0.01) and out.saturated and s2.fault is None
    _, out = safety.apply(cfg.safety, s, 0, (0.1, 0.1, 0.1), None)
    assert not out.saturated and out.torque_nm == (0.1, 0.1, 0.1)


def test_non_finite_torque_latches_a_fault_with_zero_torque(cfg):
    s = safety.SafetyState()
    s, out = safety.apply(cfg.safety, s, 7, (math.nan, 0.1, 0.1), None)
    assert out.torque_nm == (0.0, 0.0, 0.0) and out.new_fault == "non_finite_torque" and s.fault_cycle == 7
    s, out = safety.apply(cfg.safety, s, 8, (0.1, 0.1, 0.1), None)
    assert out.torque_nm == (0.0, 0.0, 0.0) and out.new_fault is None and s.fault == "non_finite_torque"
    s = safety.reset(s)
    _, out = safety.apply(cfg.safety, s, 9, (0.1, 0.1, 0.1), None)
    assert out.torque_nm == (0.1, 0.1, 0.1)


def test_backwards_device_time_faults_the_step(cfg):
    step = ControlStep(cfg)
    st, _, _ = step.step(None, Sample(0, 1_000_000_000, (0, -620, -1194)))
    st, _, _ = step.step(st, Sample(1, 1_010_000_000, (0, -621, -1194)))
    st, tau, d = step.step(st, Sample(2, 1_005_000_000, (0, -622, -1194)))
    assert d.new_fault == "non_monotonic_device_time" and tau == (0.0, 0.0, 0.0)
    st, tau, d = step.step(st, Sample(3, 1_030_000_000, (0, -622, -1194)))
    assert d.fault == "non_monotonic_device_time" and tau == (0.0, 0.0, 0.0)
