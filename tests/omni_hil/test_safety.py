import math
import random
import struct

import pytest

from omni_hil.control import safety
from omni_hil.tools import sim
from omni_hil.control.cycle import ControlStep, Sample

OK_QD = (0.0, 0.0, 0.0)
OK_X = (0.0, -0.1, -0.1)


def apply(cfg, state, torque, qd=OK_QD, x=OK_X, upstream=None, dt=1.0, cycle=0):
    return safety.apply(cfg.safety, state, cycle, dt, torque, qd, x, upstream)


def test_saturation_per_joint(cfg):
    s, out = apply(cfg, safety.SafetyState(), (1.0, -1.0, 0.01))
    assert out.command.torque_nm == (0.2, -0.35, 0.01) and out.saturated and s.fault is None
    assert out.limited == (True, True, False) and out.command.enable
    _, out = apply(cfg, safety.SafetyState(), (0.1, 0.1, 0.1))
    assert not out.saturated and out.command.torque_nm == (0.1, 0.1, 0.1)


def test_slew_limit(cfg):
    dt = 0.05 / cfg.safety.slew_limit_nm_per_s[0]      # an interval whose step is 50 mN·m, under saturation
    step = cfg.safety.slew_limit_nm_per_s[0] * dt
    s = safety.SafetyState()
    s, out = apply(cfg, s, (0.2, 0.0, 0.0), dt=dt)
    assert out.command.torque_nm[0] == pytest.approx(step) and out.limited[0]
    s, out = apply(cfg, s, (0.2, 0.0, 0.0), dt=dt)
    assert out.command.torque_nm[0] == pytest.approx(2 * step)
    s, out = apply(cfg, s, (-0.2, 0.0, 0.0), dt=dt)
    assert out.command.torque_nm[0] == pytest.approx(step)


def test_the_clamp_is_the_builtins_bit_for_bit():
    """safety._clamp replaces min(max(min(max(raw, lo), hi), -limit), limit): the same float,
    signed zeros and ties included (compared by their bytes)."""
    rng = random.Random(7)
    specials = [0.0, -0.0, 0.2, -0.2, 0.35, 1e-300, -1e-300, 5e-324]

    def v() -> float:
        return rng.choice(specials) if rng.random() < 0.4 else rng.uniform(-0.5, 0.5)

    for _ in range(200_000):
        raw, a, b, limit = v(), v(), v(), abs(v())
        lo, hi = min(a, b), max(a, b)
        want = min(max(min(max(raw, lo), hi), -limit), limit)
        assert struct.pack("<d", safety._clamp(raw, lo, hi, limit)) == struct.pack("<d", want), (raw, lo, hi, limit)


def test_the_results_are_the_named_types(cfg):
    """apply builds its tuples with tuple.__new__: they are still Command, SafetyState, SafetyOutput."""
    s, out = apply(cfg, safety.SafetyState(), (0.1, -0.1, 0.0))
    assert type(s) is safety.SafetyState and type(out) is safety.SafetyOutput
    assert type(out.command) is safety.Command and out.command.enable and s.last_nm == out.command.torque_nm


@pytest.mark.parametrize("kwargs, reason", [
    ({"torque": (math.nan, 0.1, 0.1)}, "non_finite_torque"),
    ({"torque": (0.1, math.inf, 0.1)}, "non_finite_torque"),
    ({"qd": (0.0, 9.0, 0.0)}, "joint_velocity"),
    ({"qd": (math.nan, 0.0, 0.0)}, "joint_velocity"),
    ({"x": (0.0, -0.1, 0.5)}, "workspace"),
    ({"upstream": "singular_jacobian"}, "singular_jacobian"),
])
def test_trips_latch_a_fault_with_zero_torque(cfg, kwargs, reason):
    torque = kwargs.pop("torque", (0.1, 0.1, 0.1))
    s, out = apply(cfg, safety.SafetyState(last_nm=(0.1, 0.1, 0.1)), torque, cycle=7, **kwargs)
    assert out.command == safety.ZERO and out.new_fault == reason and s.fault_cycle == 7
    s, out = apply(cfg, s, (0.1, 0.1, 0.1), cycle=8)
    assert out.command == safety.ZERO and out.new_fault is None and s.fault == reason
    s = safety.reset()
    _, out = apply(cfg, s, (0.1, 0.1, 0.1), cycle=9)
    assert out.command.torque_nm == (0.1, 0.1, 0.1)


def test_backwards_device_time_faults_the_step(cfg):
    step = ControlStep(cfg)
    st, _, _ = step.step(None, Sample(0, 1_000_000_000, (0, -620, -1194)))
    st, _, _ = step.step(st, Sample(1, 1_010_000_000, (0, -621, -1194)))
    st, cmd, d = step.step(st, Sample(2, 1_005_000_000, (0, -622, -1194)))
    assert d.new_fault == "non_monotonic_device_time" and cmd == safety.ZERO
    st, cmd, d = step.step(st, Sample(3, 1_030_000_000, (0, -622, -1194)))
    assert d.fault == "non_monotonic_device_time" and cmd == safety.ZERO


@pytest.mark.parametrize("jump_ns", [25_000_000, 10_000_000_000])
def test_a_jump_of_the_device_clock_faults_the_step(cfg, jump_ns):
    """The device's time must advance one period per sequence step, to within the tolerance."""
    step = ControlStep(cfg)
    period = cfg.loop.period_ns
    tol = cfg.safety.device_time_tolerance_periods * period
    st, _, _ = step.step(None, Sample(0, 10**9, (0, -620, -1194)))
    st, _, d = step.step(st, Sample(1, 10**9 + period, (0, -621, -1194)))
    assert d.fault is None
    # three samples lost: four periods, on time, is no jump
    st, _, d = step.step(st, Sample(5, 10**9 + 5 * period + round(0.9 * tol), (0, -622, -1194)))
    assert d.fault is None
    st, cmd, d = step.step(st, Sample(6, 10**9 + 6 * period + jump_ns, (0, -622, -1194)))
    assert d.new_fault == "device_time_jump" and cmd == safety.ZERO
    st, cmd, d = step.step(st, Sample(7, 10**9 + 7 * period + jump_ns, (0, -622, -1194)))
    assert d.fault == "device_time_jump" and cmd == safety.ZERO


def test_no_command_in_a_run_exceeds_limits_or_slew(cfg_with):
    c = cfg_with(reference__blend_s=0.5, safety__slew_limit_nm_per_s=[0.5, 0.5, 0.5])  # limits active
    cmds = []
    sim.run(c, 5.0, on_cycle=lambda s, d: cmds.append(d))
    lim, slew = c.safety.torque_limit_nm, c.safety.slew_limit_nm_per_s
    prev = (0.0, 0.0, 0.0)
    limited = False
    for d in cmds:
        for i in range(3):
            assert abs(d.torque_nm[i]) <= lim[i]
            if d.fault is None:  # a fault cuts to zero at once: that is not slew-limited
                assert abs(d.torque_nm[i] - prev[i]) <= slew[i] * d.dt_s + 1e-12
            limited |= d.torque_nm[i] != d.torque_raw_nm[i]
        prev = d.torque_nm
    assert limited
