"""omni_hil.testing.check_law catches each way a law can break the rules every law keeps."""

import datetime
import math
import random
import time

import pytest
from pydantic import BaseModel, ConfigDict

from omni_hil.control.laws import EstimateSpec, Law, LawConfig, LawInput, LawOutput, NominalModel
from omni_hil.testing import LawCheckError, check_law, random_inputs


class GoodConfig(LawConfig):
    gain: float


class Integrator(Law):
    """A law that keeps the rules: τ = gain ∫e, the integral its state and its estimates."""

    Config = GoodConfig
    name = "integrator"

    def init(self):
        return (0.0, 0.0, 0.0)

    def step(self, state, inp: LawInput):
        new = tuple(s + e * inp.dt_s for s, e in zip(state, inp.e_m))
        return new, LawOutput(tuple(self.config.gain * s for s in state), (0.0, 0.0, 0.0), math.nan, None)

    def estimates(self, state):
        return state

    def estimate_spec(self):
        return EstimateSpec(("i1", "i2", "i3"), "m·s")

    def state_to_dict(self, state):
        return {"i": list(state)}

    def state_from_dict(self, d):
        return tuple(d["i"]) if d else self.init()


def test_a_law_that_keeps_the_rules_passes(cfg):
    report = check_law(Integrator, {"gain": 2.0}, cycles=50)
    assert report == ("integrator", 50, 0, 3)
    assert check_law(Integrator, GoodConfig(gain=1.0), NominalModel.from_config(cfg), cycles=20).cycles == 20


def test_random_inputs_are_plausible(cfg):
    model = NominalModel.from_config(cfg)
    inputs = random_inputs(cfg, model, 200, seed=3)
    d = cfg.device
    for k, inp in enumerate(inputs):
        assert all(lo <= q <= hi for lo, q, hi in zip(d.joint_min_rad, inp.q_rad, d.joint_max_rad))
        assert d.elbow_min_rad <= inp.q_rad[2] - inp.q_rad[1] <= d.elbow_max_rad
        assert inp.x_m == model.forward(inp.q_rad) and inp.t_s == pytest.approx(k / cfg.loop.rate_hz)
        assert all(abs(r - x - e) < 1e-15 for r, x, e in zip(inp.x_ref_m, inp.x_m, inp.e_m))
    assert inputs == random_inputs(cfg, model, 200, seed=3)


class ReadsTheClock(Integrator):
    def step(self, state, inp):
        time.monotonic()
        return super().step(state, inp)


class HidesThatItReadsTheClock(Integrator):
    def step(self, state, inp):
        try:
            time.perf_counter_ns()
        except Exception:
            pass
        return super().step(state, inp)


class AsksTheDate(Integrator):
    def step(self, state, inp):
        datetime.datetime.now()
        return super().step(state, inp)


class Noisy(Integrator):
    def step(self, state, inp):
        new, out = super().step(state, inp)
        return new, out._replace(torque_nm=tuple(t + random.random() for t in out.torque_nm))


class CountsItsCalls(Integrator):
    calls = 0

    def step(self, state, inp):
        self.calls += 1
        new, out = super().step(state, inp)
        return new, out._replace(torque_nm=(float(self.calls), 0.0, 0.0))


class MutatesItsState(Integrator):
    def init(self):
        return [0.0, 0.0, 0.0]

    def step(self, state, inp):
        out = LawOutput(tuple(self.config.gain * s for s in state), (0.0, 0.0, 0.0), math.nan, None)
        for i in range(3):
            state[i] += inp.e_m[i] * inp.dt_s
        return state, out

    def state_from_dict(self, d):
        return list(d["i"]) if d else self.init()


class RoundsItsState(Integrator):
    def state_to_dict(self, state):
        return {"i": [round(s, 6) for s in state]}


class ForgetsItsState(Integrator):
    def state_from_dict(self, d):
        return self.init()


class WritesNoJson(Integrator):
    def state_to_dict(self, state):
        return {"i": set(state)}


class NotFiniteSomewhere(Integrator):
    def step(self, state, inp):
        new, out = super().step(state, inp)
        if inp.q_rad[0] > 0.8:
            return new, out._replace(torque_nm=(math.inf, 0.0, 0.0))
        return new, out


class WrongEstimateCount(Integrator):
    def estimates(self, state):
        return state[:2]


class OutOfBounds(Integrator):
    def estimate_spec(self):
        return EstimateSpec(("i1", "i2", "i3"), "m·s", (-1e-6,) * 3, (1e-6,) * 3)


class LooseConfig(BaseModel):
    model_config = ConfigDict(frozen=True)
    gain: float


class LooseConfigLaw(Integrator):
    Config = LooseConfig


@pytest.mark.parametrize("law, message", [
    (ReadsTheClock, "time.monotonic() called while a law ran"),
    (HidesThatItReadsTheClock, "read a clock: time.perf_counter_ns()"),
    (AsksTheDate, "datetime.now() called while a law ran"),
    (Noisy, "a second instance on the same inputs differs at cycle 0"),
    (CountsItsCalls, "a second run on the same inputs differs at cycle 0"),
    (RoundsItsState, "read back from JSON steps differently: it does not round-trip bit-exact"),
    (ForgetsItsState, "the state does not round-trip through JSON"),
    (WritesNoJson, "state_to_dict gives what JSON cannot hold"),
    (NotFiniteSomewhere, "torque_nm must be three finite floats"),
    (WrongEstimateCount, "estimates must be 3 finite floats"),
    (OutOfBounds, "outside their bounds"),
    (LooseConfigLaw, "must be frozen and forbid unknown keys"),
])
def test_each_broken_rule_is_caught_and_named(law, message):
    with pytest.raises(LawCheckError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_law(law, {"gain": 2.0}, cycles=60)
    assert time.monotonic() > 0 and datetime.datetime.now().year > 2000     # the clocks are back


def test_stepping_a_state_again_catches_a_law_that_changes_what_it_was_given(cfg):
    """MutatesItsState's runs agree with each other (each mutates its own states alike):
    what exposes it is that a state, stepped again, no longer gives what it gave."""
    with pytest.raises(LawCheckError, match="cycle 0: the step changed the state it was given"):
        check_law(MutatesItsState, {"gain": 2.0}, cycles=60)


# --------------------------------------------------------------------- without a config
class DefaultedConfig(LawConfig):
    gain: float = 2.0


class Defaulted(Integrator):
    """Not installed: check_law registers it for the tree it builds, and only then."""

    Config = DefaultedConfig
    name = "defaulted_integrator"


def test_without_a_config_it_runs_the_law_on_its_configs_defaults():
    from omni_hil.config import schema
    from omni_hil.testing import default_config

    assert check_law(Defaulted, cycles=40) == ("defaulted_integrator", 40, 0, 3)
    tree = default_config(Defaulted)
    assert tree.controller.law == "defaulted_integrator" and tree.controller.section() == DefaultedConfig()
    assert tree.controller.section("robust_adaptive") is not None      # the rest is the default's
    with pytest.raises(ValueError, match="no control law named 'defaulted_integrator' is installed"):
        schema.law_class("defaulted_integrator")                        # registered for the build only


def test_without_a_config_the_built_in_laws_run_on_the_defaults_own_sections(cfg):
    from omni_hil.control.laws.pd_gravity import PdGravity
    from omni_hil.testing import default_config

    tree = default_config(PdGravity)
    assert tree.controller.law == "pd_gravity" and tree.controller.pd_gravity == cfg.controller.pd_gravity
    assert check_law(PdGravity, cycles=20).cycles == 20


def test_without_a_config_a_config_without_defaults_says_what_it_needs():
    with pytest.raises(LawCheckError, match=r"check_law\(Integrator\) without a config: GoodConfig needs a value "
                                            r"for gain \(float\); pass config= a GoodConfig, a dict of it, or an "
                                            r"OmniConfig with the section controller\.integrator"):
        check_law(Integrator)


def test_without_a_config_the_example_plugin_says_what_its_config_needs(tmp_path, monkeypatch):
    """examples/law_plugin's JointPdConfig has no defaults: the error names its four gains.
    A subclass giving them defaults runs on them, in the installed law's place for the
    check only."""
    from omni_hil.config import schema
    from tests.support.laws import install_plugin, plugin_module

    install_plugin(tmp_path, monkeypatch)
    jp = plugin_module()
    with pytest.raises(LawCheckError, match=r"JointPdConfig needs a value for kp_nm_per_rad \(tuple\[float, float, "
                                            r"float\]\), kd_nm_s_per_rad .*, ki_nm_per_rad_s .*, max_disturbance_nm "
                                            r".*controller\.joint_pd"):
        check_law(jp.JointPd)

    class WithDefaults(jp.JointPdConfig):
        kp_nm_per_rad: tuple[float, float, float] = (1.0, 1.0, 1.0)
        kd_nm_s_per_rad: tuple[float, float, float] = (0.02, 0.02, 0.02)
        ki_nm_per_rad_s: tuple[float, float, float] = (1.0, 1.0, 1.0)
        max_disturbance_nm: tuple[float, float, float] = (0.05, 0.05, 0.05)

    class JointPdWithDefaults(jp.JointPd):
        Config = WithDefaults

    report = check_law(JointPdWithDefaults)
    assert report == ("joint_pd", 300, 0, 3)
    assert schema.law_class("joint_pd") is jp.JointPd           # the installed one again


LAW_UNDER_ANOTHER_NAME = """
    from omni_hil.control.laws import Law, LawConfig, LawOutput

    class Cfg(LawConfig):
        torque_nm: float = 0.01

    class Constant(Law):
        Config = Cfg
        name = "constant_by_its_class"

        def step(self, state, inp):
            return state, LawOutput((self.config.torque_nm,) * 3, (0.0, 0.0, 0.0), float("nan"), None)
"""


def test_without_a_config_an_installed_law_runs_under_its_entry_point_name(tmp_path, monkeypatch):
    import importlib

    from omni_hil.testing import default_config, law_name
    from tests.support.laws import install_law

    install_law(tmp_path, monkeypatch, "constant", "omni_hil_constant_law", LAW_UNDER_ANOTHER_NAME, "Constant")
    law = importlib.import_module("omni_hil_constant_law").Constant
    assert law_name(law) == "constant" and law_name(Integrator) == "integrator"
    tree = default_config(law)
    assert tree.controller.law == "constant" and tree.controller.constant.torque_nm == 0.01
    assert check_law(law, cycles=20).estimates == 0
