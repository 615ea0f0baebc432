"""What every control law provides (``Law``), what it is given each cycle (``LawInput``),
what it is bound to (its config section and the ``NominalModel``), and what one cycle of
it returns (``LawOutput``).

A law is a pure function over explicit immutable state: ``step(state, inp) -> (state,
LawOutput)``, no IO, no clock, no globals, so the same inputs give bit-identical outputs
(replay relies on it; omni_hil.testing.check_law checks it). Saturation and fault handling
are not a law's: omni_hil.control.safety."""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

from pydantic import BaseModel

from omni_hil.config import KinematicsConfig, OmniConfig
from omni_hil.control import kinematics as kin
from omni_hil.types import Vec3

Vec2 = tuple[float, float]
Estimates = tuple[float, ...]
NO_ESTIMATES: Estimates = ()


class NominalModel(NamedTuple):
    """The controller's model of the arm: the kinematics (paper Eq. 40, the nominal lengths
    l1, l2 and the offsets ly, lz) and, where the config has them, the nominal gravity
    coefficients (g2, g3) of Ĝ(θ) = (0, g2 cos θ2, g3 sin θ3) [N·m] (today from
    controller.pd_gravity.gravity_nm; None when the config has no such section)."""

    kinematics: KinematicsConfig
    gravity_nm: tuple[float, float] | None

    @classmethod
    def from_config(cls, cfg: OmniConfig) -> "NominalModel":
        pd = cfg.controller.section("pd_gravity")
        return cls(cfg.kinematics, None if pd is None else tuple(pd.gravity_nm))  # type: ignore[arg-type]

    def forward(self, q: Vec3) -> Vec3:
        """x = f(θ) with the nominal lengths [m]."""
        k = self.kinematics
        return kin.forward(q, k.l1_m, k.l2_m, k.ly_m, k.lz_m)

    def jacobian(self, q: Vec3) -> kin.Mat3:
        """J(θ) with the nominal lengths."""
        return kin.jacobian(q, self.kinematics.l1_m, self.kinematics.l2_m)

    def gravity(self, q: Vec3) -> Vec3:
        """Ĝ(θ) [N·m]; a ValueError if the config gave no gravity coefficients."""
        if self.gravity_nm is None:
            raise ValueError("the nominal model has no gravity coefficients (controller.pd_gravity.gravity_nm)")
        g2, g3 = self.gravity_nm
        return (0.0, g2 * math.cos(q[1]), g3 * math.sin(q[2]))


class LawInput(NamedTuple):
    """What a law is given each cycle. Time is the device's, from the run's first cycle."""

    t_s: float            # time since the run's first cycle [s]
    dt_s: float           # the step to integrate over: one period across a gap [s]
    q_rad: Vec3           # joint angles θ
    qd_rad_s: Vec3        # estimated joint velocities θ̇
    x_m: Vec3             # tip position f(θ), nominal kinematics
    x_ref_m: Vec3         # the reference x_ref(t) (the blend into the paper's x_d)
    xd_ref_m_s: Vec3      # its velocity, analytic
    xdd_ref_m_s2: Vec3    # its acceleration, analytic
    e_m: Vec3             # x_ref − x


class LawOutput(NamedTuple):
    torque_nm: Vec3          # before saturation
    r: Vec3                  # the auxiliary error of Eq. 9 (zero for a law without one) [rad/s]
    condition: float         # Frobenius condition number of the Jacobian the law inverted (NaN: none)
    fault: str | None        # a reason when the law cannot produce a safe torque


class EstimateSpec(NamedTuple):
    """What a law's estimates are, for the summary and the figures (one entry per estimate)."""

    names: tuple[str, ...]                    # labels, e.g. ("l1", "l2")
    unit: str                                 # the estimates' unit, e.g. "m"
    lower: tuple[float, ...] | None = None    # projection bounds, if the law has them
    upper: tuple[float, ...] | None = None
    plant_fields: tuple[str | None, ...] | None = None   # emulator.plant fields they estimate (the figure's true values)
    display_unit: str | None = None           # shown in this unit (default: unit) ...
    display_scale: float = 1.0                # ... = display_scale × the value
    label: str = "estimates"                  # what the summary's table calls them, e.g. "phi_hat"


class Law:
    """One control law, bound to its config section and the nominal model.

    A subclass sets ``Config`` (a pydantic model, best a subclass of
    omni_hil.config.schema.LawConfig: frozen, unknown keys refused) and ``name``, and
    implements ``step``; a law with state overrides ``init``, ``state_to_dict`` and
    ``state_from_dict``; one with estimates ``estimates`` and ``estimate_spec``; one with
    integrators ``hold_integrals``. It is registered under its name in the entry-point
    group ``omni_hil.laws``; ``controller.law: NAME`` selects it and ``controller.NAME``
    is its ``Config``.

    What the summary shows of a run of it (metrics.format_table, compare) the law declares:
    ``tracks_reference`` says whether it tracks the operational-space reference x_ref, so
    that the error e = x_ref − x is its tracking error (not so for a law with a reference of
    its own, as excitation's joint trajectory: the error rows are left out); its
    ``estimate_spec`` what its estimates are called and in which unit they are shown."""

    Config: ClassVar[type[BaseModel]]
    name: ClassVar[str]
    tracks_reference: ClassVar[bool] = True

    def __init__(self, config: Any, model: NominalModel):
        self.config = config
        self.model = model

    def init(self) -> Any:
        """The state before the first cycle (None for a law without state)."""
        return None

    def step(self, state: Any, inp: LawInput) -> tuple[Any, LawOutput]:
        """One cycle: the next state and the torque."""
        raise NotImplementedError

    def hold_integrals(self, old: Any, new: Any, out: LawOutput, command_nm: Vec3,
                       limited: tuple[bool, bool, bool]) -> Any:
        """Anti-windup (safety.anti_windup): the state to keep when safety limited the command
        (``limited`` per joint; ``command_nm`` what was sent). Default: ``new``."""
        return new

    def estimates(self, state: Any) -> Estimates:
        """The estimates the diagnostics carry (as many as estimate_spec names); () if none."""
        return NO_ESTIMATES

    def estimate_spec(self) -> EstimateSpec | None:
        """What the estimates are, for the summary and figures; None if the law has none."""
        return None

    def state_to_dict(self, state: Any) -> Any:
        """The state as JSON (dicts, lists, finite floats, ...), recorded with every cycle so a
        rotated log replays; it must round-trip bit-exact through state_from_dict."""
        return None

    def state_from_dict(self, d: Any) -> Any:
        """The inverse of state_to_dict (None, or a recorded state of another law, gives init())."""
        return self.init()
