"""What every control law provides (``Law``), and what one cycle of it returns.

A law is a pure function over explicit immutable state: ``step(state, ...) -> (state,
LawOutput)``, no IO, no clock, no globals, so the same inputs give bit-identical outputs
(replay relies on it). Saturation and fault handling are not a law's: omni_hil.control.safety."""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol
from omni_hil.types import Vec3

Vec2 = tuple[float, float]
NO_ESTIMATES: Vec2 = (math.nan, math.nan)


class LawOutput(NamedTuple):
    torque_nm: Vec3          # before saturation
    r: Vec3                  # the auxiliary error of Eq. 9 (zero for a law without one) [rad/s]
    condition: float         # Frobenius condition number of the Jacobian the law inverted (NaN: none)
    fault: str | None        # a reason when the law cannot produce a safe torque


class Law(Protocol):
    """One control law, bound to its config section and the kinematics."""

    name: str

    def init(self) -> Any:
        """The state before the first cycle (None for a law without state)."""

    def step(self, state: Any, q: Vec3, qd: Vec3, e: Vec3, xd_ref: Vec3, dt_s: float) -> tuple[Any, LawOutput]:
        """One cycle: joint angles and velocities, the operational-space error and the
        reference velocity in, the next state and the torque out."""

    def hold_integrals(self, old: Any, new: Any, out: LawOutput, command_nm: Vec3,
                       limited: tuple[bool, bool, bool]) -> Any:
        """Anti-windup (safety.anti_windup): the state to keep when safety limited the command."""

    def estimates(self, state: Any) -> Vec2:
        """The kinematic estimates φ̂ the diagnostics carry; NO_ESTIMATES if the law has none."""

    def estimate_bounds(self) -> tuple[Vec2, Vec2] | None:
        """The projection bounds of φ̂, for the summary; None if the law has none."""

    def state_to_dict(self, state: Any) -> dict | None:
        """The state as JSON, recorded with every cycle so a rotated log replays."""

    def state_from_dict(self, d: dict | None) -> Any:
        """The inverse of state_to_dict (a recorded state of another law gives the initial one)."""
