import struct

import pytest

from omni_hil.control.laws import pd_gravity, robust_adaptive
from omni_hil.tools import sim
from omni_hil.control.cycle import ControlStep, Sample
from omni_hil.testing import check_law


def test_torque_is_zero_at_the_first_cycle_from_any_pose(cfg_with):
    """Even with no blend, i.e. a large error at the first cycle (the paper's start)."""
    step = ControlStep(cfg_with(reference__blend_s=0.0))
    for counts in ((0, -620, -1194), (300, 1000, 200), (-1000, 2000, 2500)):
        _, cmd, d = step.step(None, Sample(0, 123_000, counts))
        assert cmd.torque_nm == (0.0, 0.0, 0.0)
        assert max(abs(v) for v in d.e_m) > 0.02 and max(abs(v) for v in d.r) > 0.1


def test_discrete_law_as_written(cfg):
    """τ_k = unit·[(K+I)(r_k − r_0 + γ Σ_{i<k} r_i dt) + β Σ_{i<k} Sgn(r_i) dt]."""
    ra = cfg.controller.robust_adaptive
    q, qd, dt = (0.1, 0.4, 0.05), (0.01, -0.02, 0.03), 0.01
    s = robust_adaptive.init(ra)
    s1, o1 = robust_adaptive.step(ra, cfg.kinematics, s, q, qd, (1e-3, -2e-3, 5e-4), (0, 0, 0), dt)
    s2, o2 = robust_adaptive.step(ra, cfg.kinematics, s1, q, qd, (2e-3, 1e-3, -1e-3), (1e-3, 0, 0), dt)
    assert o1.torque_nm == (0.0, 0.0, 0.0)
    for i in range(3):
        sgn = (o1.r[i] > 0) - (o1.r[i] < 0)
        expect = ra.torque_unit_nm * ((ra.k[i] + 1) * (o2.r[i] - o1.r[i] + ra.gamma_per_s[i] * o1.r[i] * dt)
                                      + ra.beta[i] * sgn * dt)
        assert o2.torque_nm[i] == pytest.approx(expect, rel=1e-12)
    assert s2.r0 == o1.r


def test_projection_rule_eq22():
    assert robust_adaptive._proj(1.0, 0.15, 0.1, 0.2) == 1.0
    assert robust_adaptive._proj(-1.0, 0.1, 0.1, 0.2) == 0.0
    assert robust_adaptive._proj(1.0, 0.1, 0.1, 0.2) == 1.0
    assert robust_adaptive._proj(1.0, 0.2, 0.1, 0.2) == 0.0
    assert robust_adaptive._proj(-1.0, 0.2, 0.1, 0.2) == -1.0


def test_estimates_stay_within_bounds_under_a_persistent_push(cfg):
    ra = cfg.controller.robust_adaptive.model_copy(update={"adaptation_gain": (500.0, 500.0)})
    s = robust_adaptive.init(ra)
    hit_upper = hit_lower = False
    for k in range(3000):
        sign = 1.0 if k < 1500 else -1.0
        s, _ = robust_adaptive.step(ra, cfg.kinematics, s, (0.1, 0.4, 0.05), (0.0, sign, sign),
                                        (0.0, 0.01, 0.0), (0.0, 0.0, 0.0), 0.01)
        for i in range(2):
            assert ra.phi_min_m[i] <= s.phi_hat_m[i] <= ra.phi_max_m[i]
        hit_upper |= s.phi_hat_m[0] == ra.phi_max_m[0]
        hit_lower |= s.phi_hat_m[0] == ra.phi_min_m[0]
    assert hit_upper and hit_lower  # the push really reached both bounds


def test_anti_windup_freezes_only_what_pushes_into_the_limit(cfg):
    ra = cfg.controller.robust_adaptive
    old = robust_adaptive.init(ra)._replace(int_r=(1.0, 1.0, 1.0), int_sgn_r=(2.0, 2.0, 2.0))
    new = old._replace(int_r=(1.1, 0.9, 1.1), int_sgn_r=(2.1, 1.9, 2.1))
    r = (0.5, -0.5, 0.5)
    raw, cmd = (0.5, -0.5, 0.1), (0.2, -0.35, 0.1)
    out = robust_adaptive.freeze_integrals(old, new, r, raw, cmd, (True, True, False))
    assert out.int_r == (1.0, 1.0, 1.1) and out.int_sgn_r == (2.0, 2.0, 2.1)
    # r pulling back out of the limit: the integral may unwind
    out = robust_adaptive.freeze_integrals(old, new, (-0.5, 0.5, 0.5), raw, cmd, (True, True, False))
    assert out.int_r == new.int_r
    assert robust_adaptive.freeze_integrals(old, new, r, raw, cmd, (False, False, False)) is new


def test_pd_gravity_holds_the_nominal_gravity_at_rest(cfg):
    pd = cfg.controller.pd_gravity
    out = pd_gravity.step(pd, cfg.kinematics, (0.0, -0.26, -0.5), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert out.torque_nm == pytest.approx((0.0, 0.0814 * 0.96639, -0.0486 * 0.47943), rel=1e-4)


@pytest.mark.parametrize("law_class", [robust_adaptive.RobustAdaptive, pd_gravity.PdGravity])
def test_the_built_in_laws_keep_what_every_law_must(cfg, law_class):
    report = check_law(law_class, cfg)
    assert report.name == law_class.name and report.cycles == 300
    assert report.estimates == (2 if law_class is robust_adaptive.RobustAdaptive else 0)
    assert report.faults < 30           # random poses: a few near-singular Ĵ, refused as such


@pytest.mark.parametrize("law_name", ["robust_adaptive", "pd_gravity"])
def test_same_inputs_give_bit_identical_outputs(cfg_with, law_name):
    c = cfg_with(controller__law=law_name, emulator__noise__encoder_sigma_counts=0.7)
    runs = []
    for _ in range(2):
        out = []
        sim.run(c, 5.0, on_cycle=lambda s, d: out.append(struct.pack("<3d", *d.torque_nm)))
        runs.append(b"".join(out))
    assert runs[0] == runs[1] and len(runs[0]) == 500 * 24


def test_replaying_recorded_samples_reproduces_every_torque(cfg):
    """The control step depends only on the samples: feed the sim's samples to a fresh
    ControlStep and every torque comes out bit-identical. This is what replay builds on."""
    samples, torques = [], []
    sim.run(cfg, 10.0, on_cycle=lambda s, d: (samples.append(s), torques.append(d.torque_nm)))
    step, state = ControlStep(cfg), None
    for s, t in zip(samples, torques):
        state, cmd, _ = step.step(state, s)
        assert cmd.torque_nm == t


SPY_LAW = """
    from omni_hil.control.laws import Law, LawConfig, LawOutput

    SEEN = []

    class SpyConfig(LawConfig):
        pass

    class Spy(Law):
        Config = SpyConfig
        name = "spy"

        def step(self, state, inp):
            SEEN.append((inp, self.model))
            return None, LawOutput((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float("nan"), None)
"""


def test_a_law_is_given_time_the_reference_to_its_acceleration_and_the_model(cfg, tmp_path, monkeypatch):
    import sys

    from omni_hil.control.reference import reference_with_acceleration
    from tests.support.laws import install_law
    from tests.support.config import make_config

    install_law(tmp_path, monkeypatch, "spy", "omni_hil_spy_law", SPY_LAW, "Spy")
    c = make_config(cfg, **{"controller": {"law": "spy", "spy": {}, "pd_gravity": cfg.controller.pd_gravity.model_dump()}})
    diags = []
    sim.run(c, 0.5, on_cycle=lambda s, d: diags.append(d))
    seen = sys.modules["omni_hil_spy_law"].SEEN
    assert len(seen) == len(diags) == 50
    x_start = diags[0].x_m
    for (inp, model), d in zip(seen, diags):
        assert (inp.t_s, inp.q_rad, inp.qd_rad_s, inp.x_m, inp.x_ref_m, inp.xd_ref_m_s, inp.e_m) == \
            (d.t_s, d.q_rad, d.qd_rad_s, d.x_m, d.x_ref_m, d.xd_ref_m_s, d.e_m)
        assert inp.xdd_ref_m_s2 == reference_with_acceleration(c.reference, d.t_s, x_start)[2]
        assert inp.dt_s == pytest.approx(0.01) and d.phi_hat_m == ()
        assert model.kinematics == c.kinematics and model.gravity_nm == cfg.controller.pd_gravity.gravity_nm
    assert seen[-1][1].forward(seen[-1][0].q_rad) == seen[-1][0].x_m
