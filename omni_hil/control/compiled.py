"""``controller.step: compiled``: the control cycle of ``robust_adaptive`` in C.

``CompiledStep`` is a ``ControlStep`` whose ``step`` is ``_step.Kernel.step`` (``_step.c``):
the same cycle as ``ControlStep.step`` with the law ``robust_adaptive``, operation for
operation, up to the law's torque; then it calls ``safety.apply`` (Python: safety keeps its
one home, and runs last) and builds the results. So its states, commands and diagnostics are bit-identical to the Python
reference (tests/omni_hil/test_compiled_step.py checks a million random states and a whole
run). It exists for speed: at 1 kHz the Python cycle is the largest stage of the daemon's
receive path (``omni-hil bench --profile``). The Python code stays the reference; the
recorded config says which ran, and replay runs the same one.

``params`` below is the Kernel's contract: the order of the numbers it reads (the enum at
the top of _step.c). The extension is built at install (pyproject.toml) and is optional
there: without a C compiler the rest installs, and a config asking for ``compiled`` fails
at start, saying so.
"""

from __future__ import annotations

from omni_hil.config import ConfigError, OmniConfig
from omni_hil.control import estimator, safety
from omni_hil.control.cycle import ControlStep, CycleState, Diagnostics
from omni_hil.control.faults import Fault
from omni_hil.control.laws.robust_adaptive import RobustAdaptiveState


def params(step: ControlStep) -> tuple[float, ...]:
    """The numbers the Kernel reads, in its order (_step.c, the enum P_*)."""
    cfg = step.cfg
    k, e, ref = cfg.kinematics, cfg.estimator, cfg.reference
    law = step.law.config
    km = step.law.model.kinematics
    return (step.rad_per_count, step.period_s, step.time_tolerance_s, step.max_law_dt_s,
            k.l1_m, k.l2_m, k.ly_m, k.lz_m,
            e.cutoff_hz, float(e.stages),
            ref.x_amplitude_m, ref.x_rate_per_s, *ref.circle_center_yz_m, ref.circle_radius_m,
            ref.circle_rate_rad_s, ref.blend_s,
            km.max_condition_number,
            *law.alpha_per_s, *law.k, *law.gamma_per_s, *law.beta, law.torque_unit_nm,
            *law.adaptation_gain, *law.phi_min_m, *law.phi_max_m, *law.phi_hat0_m,
            1.0 if cfg.safety.anti_windup else 0.0)


TYPES = (CycleState, estimator.EstimatorState, RobustAdaptiveState, safety.SafetyState, safety.Command, Diagnostics)
FAULTS = (Fault.NON_MONOTONIC_DEVICE_TIME, Fault.DEVICE_TIME_JUMP, Fault.SINGULAR_JACOBIAN)


class CompiledStep(ControlStep):
    def __init__(self, cfg: OmniConfig):
        super().__init__(cfg)
        if self.law.name != "robust_adaptive":
            raise ConfigError(f"controller.step compiled exists for robust_adaptive only, not {self.law.name}")
        try:
            from omni_hil.control import _step
        except ImportError as exc:
            raise ConfigError("controller.step is compiled, but omni_hil.control._step was not built "
                              f"({exc}): reinstall with a C compiler, or set controller.step: python") from None
        # the Python reference, for a cycle whose ints do not fit in int64 (a seq is a uint64
        # on the wire): it runs that one cycle, with the same result by definition
        reference = ControlStep.step.__get__(self)
        self.kernel = _step.Kernel(tuple(float(v) for v in params(self)), TYPES, FAULTS, safety.apply, cfg.safety,
                                   safety.SafetyState(), reference)
        self.step = self.kernel.step      # type: ignore[method-assign]

