"""The compiled control cycle (controller.step: compiled) against the Python reference:
the same states, commands and diagnostics, bit for bit (compared pickled: a float is its
8 bytes there, so -0.0 is not 0.0 and NaN equals only the same NaN)."""

from __future__ import annotations

import io
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from omni_hil.config import ConfigError, default_config_dir, load_config, with_overrides
from omni_hil.control import safety
from omni_hil.control.cycle import ControlStep, CycleState, Sample
from omni_hil.control.steps import make_step
from omni_hil.control.estimator import EstimatorState
from omni_hil.control.faults import Fault
from omni_hil.control.laws.robust_adaptive import RobustAdaptiveState
from omni_hil.recording.recorder import Recorder
from omni_hil.tools import sim
from omni_hil.tools.replay import replay

pytest.importorskip("omni_hil.control._step")
from omni_hil.control.compiled import CompiledStep  # noqa: E402


def _cfg(name: str):
    return with_overrides(load_config(default_config_dir() / name), {"controller.step": "python"})


def _random_cases(cfg, n: int, seed: int):
    """n (state, sample) pairs over the whole input space of a cycle: the first cycle, gaps,
    clocks that stand still, run back or jump, the blend and past it, φ̂ on its bounds, a
    latched fault, the device zeroed, integrals that wound up, NaN and inf in the state."""
    rng = np.random.default_rng(seed)
    law = cfg.controller.robust_adaptive
    period_ns = cfg.loop.period_ns
    cpr = cfg.device.counts_per_rev
    lo, hi = law.phi_min_m, law.phi_max_m
    lim = cfg.safety.torque_limit_nm
    faults = [Fault.WORKSPACE, Fault.JOINT_VELOCITY, Fault.SINGULAR_JACOBIAN, Fault.DEVICE_TIME_JUMP]
    # every draw up front, as Python numbers (numpy scalars would cost more than the cycles)
    u = rng.random((n, 12)).tolist()
    vec = rng.normal(size=(n, 8, 3)).tolist()
    counts = rng.integers(-cpr // 2, cpr // 2, size=(n, 3)).tolist()
    seq_prev = rng.integers(0, 10_000_000, size=n).tolist()
    steps_drawn = rng.integers(0, 6, size=n).tolist()
    t_prev = rng.integers(0, 1 << 50, size=n).tolist()
    jitter = rng.normal(0, 1, size=n).tolist()
    t_back = rng.uniform(0, 3.0 * max(cfg.reference.blend_s, 1.0), size=n).tolist()
    phi_u = rng.random((n, 2)).tolist()
    cycles = rng.integers(0, 1 << 40, size=n).tolist()
    rad = 2 * math.pi / cpr
    for i in range(n):
        k, v, c = u[i], vec[i], tuple(counts[i])
        if k[0] < 0.02:
            c = (0, 0, 0) if k[1] < 0.5 else (c[0], c[1], c[1])    # at rest, and a folded arm
        steps = 1 if k[2] < 0.8 else steps_drawn[i]
        t_ns = t_prev[i] + steps * period_ns + int(jitter[i] * period_ns * (0.05 if k[3] < 0.9 else 3.0))
        sample = Sample(seq_prev[i] + steps, t_ns, c, k[4] < 0.05)
        if k[5] < 0.01:
            yield None, sample
            continue
        t0 = t_ns - int(t_back[i] * 1e9)
        phi = tuple(lo[j] if k[6] < 0.05 else hi[j] if k[6] > 0.95 else lo[j] + phi_u[i][j] * (hi[j] - lo[j])
                    for j in range(2))
        int_r = tuple(x * (1.0 if k[7] < 0.9 else 1e3) for x in v[4])
        if k[7] > 0.998:
            int_r = (math.nan, 0.0, math.inf)
        law_state = RobustAdaptiveState(k[8] < 0.95, tuple(x * 0.01 for x in v[3]), int_r, tuple(v[5]), phi)
        q_prev = tuple(x * rad + d * 1e-3 for x, d in zip(c, v[0]))
        speed = 30.0 if k[10] < 0.1 else 1.0          # past the joint-velocity trip, sometimes
        est = EstimatorState(q_prev, tuple(x * speed for x in v[1]), tuple(x * speed for x in v[2]))
        last = tuple(min(max(x, -1.2), 1.2) * lim[j] for j, x in enumerate(v[6]))
        saf = (safety.SafetyState(faults[int(k[9] * 40) % len(faults)], 3, last) if k[9] < 0.03
               else safety.SafetyState(None, -1, last))
        x_start = tuple(x * 0.05 for x in v[7])
        yield CycleState(cycles[i], t0, t_prev[i], seq_prev[i], x_start, est, law_state, saf), sample


def _bits(x) -> bytes:
    """x pickled without the memo: values only, not which objects are shared."""
    f = io.BytesIO()
    p = pickle.Pickler(f, protocol=5)
    p.fast = True
    p.dump(x)
    return f.getvalue()


def _compare(cfg, cases) -> tuple[int, list[str]]:
    py, c = ControlStep(cfg), CompiledStep(cfg)
    n, bad = 0, []
    for state, sample in cases:
        a, b = py.step(state, sample), c.step(state, sample)
        n += 1
        if _bits(a) != _bits(b) and len(bad) < 3:
            bad.append(f"{state!r}\n{sample!r}\npython   {a!r}\ncompiled {b!r}")
    return n, bad


def test_the_cases_cover_what_a_cycle_decides():
    """The generator reaches every branch the comparison relies on: a fault of each kind,
    saturation, the blend and past it (else a million matching states prove little)."""
    cfg = _cfg("1khz.yaml")
    py = ControlStep(cfg)
    seen, sat, blend = set(), 0, [0, 0]
    for state, sample in _random_cases(cfg, 20_000, seed=7):
        _, _, d = py.step(state, sample)
        seen.add(d.new_fault)
        sat += d.saturated
        blend[d.t_s < cfg.reference.blend_s] += 1
    assert {Fault.NON_MONOTONIC_DEVICE_TIME, Fault.DEVICE_TIME_JUMP, Fault.NON_FINITE_TORQUE,
            Fault.JOINT_VELOCITY, Fault.WORKSPACE, None} <= seen
    assert sat > 100 and min(blend) > 1000


@pytest.mark.long
def test_compiled_equals_python_on_random_states_quick():
    for name in ("1khz.yaml", "default.yaml"):     # two estimator stages, and one
        cfg = _cfg(name)
        n, bad = _compare(cfg, _random_cases(cfg, 20_000, seed=1))
        assert n == 20_000 and not bad, "\n\n".join(bad)


@pytest.mark.slow
def test_compiled_equals_python_on_a_million_random_states():
    total = 0
    for name, seed in (("1khz.yaml", 11), ("default.yaml", 12)):
        cfg = _cfg(name)
        n, bad = _compare(cfg, _random_cases(cfg, 500_000, seed=seed))
        assert not bad, "\n\n".join(bad)
        total += n
    assert total == 1_000_000


def _sim_diags(cfg, duration_s: float) -> list[str]:
    out: list[str] = []
    sim.run(with_overrides(cfg, {"recording.enabled": False}), duration_s, on_cycle=lambda s, d: out.append(repr(d)))
    return out


@pytest.mark.slow
def test_a_whole_130_s_run_is_bit_identical():
    """The 1 kHz preset's paper run, 130 s (past the blend and φ̂'s adaptation): every
    cycle's diagnostics, so every torque the arm got, the same with either cycle."""
    cfg = _cfg("1khz.yaml")
    py = _sim_diags(cfg, 130.0)
    compiled = _sim_diags(with_overrides(cfg, {"controller.step": "compiled"}), 130.0)
    assert len(py) == 130_000
    first = next((i for i, (a, b) in enumerate(zip(py, compiled)) if a != b), None)
    assert first is None, f"cycle {first}:\n{py[first]}\n{compiled[first]}"


def test_a_short_run_is_bit_identical_and_its_log_replays_identical(tmp_path):
    cfg = _cfg("1khz.yaml")
    compiled_cfg = with_overrides(cfg, {"controller.step": "compiled"})
    assert _sim_diags(cfg, 3.0) == _sim_diags(compiled_cfg, 3.0)
    rec = Recorder(compiled_cfg, tmp_path, "compiled", "sim")
    sim.run(compiled_cfg, 3.0, recorder=rec)
    files = rec.close()["files"]
    r = replay(Path(files[0]))
    assert r.cycles == 3000 and r.divergence is None


def test_the_preset_runs_compiled_and_the_step_says_which():
    cfg = load_config(default_config_dir() / "1khz.yaml")
    assert cfg.controller.step == "compiled"
    assert isinstance(make_step(cfg), CompiledStep)
    assert type(make_step(_cfg("1khz.yaml"))) is ControlStep


def test_compiled_refuses_another_law_and_a_missing_build(monkeypatch):
    cfg = load_config(None)
    with pytest.raises(ConfigError, match="robust_adaptive only"):
        with_overrides(cfg, {"controller.step": "compiled", "controller.law": "pd_gravity"})
    import omni_hil.control

    monkeypatch.delattr(omni_hil.control, "_step", raising=False)
    monkeypatch.setitem(sys.modules, "omni_hil.control._step", None)     # as if never built
    with pytest.raises(ConfigError, match="was not built"):
        make_step(with_overrides(cfg, {"controller.step": "compiled"}))


def test_a_bad_state_is_a_type_error_not_a_crash():
    cfg = _cfg("1khz.yaml")
    c = CompiledStep(cfg)
    state, _, _ = c.step(None, Sample(0, 0, (0, 0, 0)))
    with pytest.raises(TypeError):
        c.step(state._replace(est=(1.0, 2.0)), Sample(1, 1_000_000, (0, 0, 0)))
    with pytest.raises(TypeError):
        c.step(state, Sample(1, 1_000_000, (0, 0)))


def test_ints_past_int64_take_the_python_reference_for_that_cycle():
    """A seq is a uint64 on the wire: past 2^63 the Kernel cannot hold it, and the cycle
    runs in Python, with the same result."""
    cfg = _cfg("1khz.yaml")
    py, c = ControlStep(cfg), CompiledStep(cfg)
    big = (1 << 63) + 5
    s0 = Sample(big, 1_000_000, (0, -620, -1194))
    a, b = py.step(None, s0), c.step(None, s0)
    assert _bits(a) == _bits(b) and a[0].seq_prev == big
    s1 = Sample(big + 1, 2_000_000, (1, -620, -1194))
    assert _bits(py.step(a[0], s1)) == _bits(c.step(b[0], s1))
