"""The emulated device: dynamics integrated with RK4 on a step finer than the control
period, a device-side torque clamp (as OpenHaptics clamps), and encoders that report
quantised (optionally noisy) counts. Time is an integer count of nanoseconds.

The plant knows nothing of transport: the lock-step simulator and the emulator process
both drive it through ``apply_torque`` / ``advance`` / ``read_counts``.
"""

from __future__ import annotations

import math
import random

from omni_hil.config import OmniConfig
from omni_hil.protocol.device_side import Reading

from . import dynamics
from omni_hil.types import Vec3, ZERO3


class Plant:
    def __init__(self, cfg: OmniConfig):
        emu, dev = cfg.emulator, cfg.device
        self.body, self.forces = dynamics.from_config(emu, dev)
        self._acc = dynamics.make_acceleration(self.body, self.forces)
        self.clamp_nm = dev.torque_limit_nm
        self.counts_per_rad = dev.counts_per_rev / (2.0 * math.pi)
        self.h_s = emu.physics_dt_s
        self.h_ns = round(emu.physics_dt_s * 1e9)
        self.noise_sigma = emu.noise.encoder_sigma_counts
        self._rng = random.Random(emu.noise.seed)
        self.t_ns = 0
        self.q: Vec3 = tuple(emu.initial_q_rad)  # type: ignore[assignment]
        self.qd: Vec3 = ZERO3
        self.tau_nm: Vec3 = ZERO3

    def apply_torque(self, tau_nm: Vec3) -> Vec3:
        """Hold this torque (clamped to the device limits) until the next call; returns what is applied.
        A non-finite torque is applied as zero, as a device must treat garbage."""
        lim = self.clamp_nm
        if not all(math.isfinite(t) for t in tau_nm):
            tau_nm = ZERO3
        self.tau_nm = tuple(min(max(t, -l), l) for t, l in zip(tau_nm, lim))  # type: ignore[assignment]
        return self.tau_nm

    def advance(self, n_steps: int) -> None:
        """Integrate n physics steps with the held torque (classical RK4)."""
        acc, tau, h = self._acc, self.tau_nm, self.h_s
        q, v = self.q, self.qd
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(n_steps):
            a1 = acc(q, v, tau)
            q2 = (q[0] + h2 * v[0], q[1] + h2 * v[1], q[2] + h2 * v[2])
            v2 = (v[0] + h2 * a1[0], v[1] + h2 * a1[1], v[2] + h2 * a1[2])
            a2 = acc(q2, v2, tau)
            q3 = (q[0] + h2 * v2[0], q[1] + h2 * v2[1], q[2] + h2 * v2[2])
            v3 = (v[0] + h2 * a2[0], v[1] + h2 * a2[1], v[2] + h2 * a2[2])
            a3 = acc(q3, v3, tau)
            q4 = (q[0] + h * v3[0], q[1] + h * v3[1], q[2] + h * v3[2])
            v4 = (v[0] + h * a3[0], v[1] + h * a3[1], v[2] + h * a3[2])
            a4 = acc(q4, v4, tau)
            q = (q[0] + h6 * (v[0] + 2.0 * (v2[0] + v3[0]) + v4[0]),
                 q[1] + h6 * (v[1] + 2.0 * (v2[1] + v3[1]) + v4[1]),
                 q[2] + h6 * (v[2] + 2.0 * (v2[2] + v3[2]) + v4[2]))
            v = (v[0] + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
                 v[1] + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
                 v[2] + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]))
        self.q, self.qd = q, v
        self.t_ns += n_steps * self.h_ns

    def hold(self, n_steps: int) -> None:
        """Let time pass with the arm held where it is, at rest (docked in its inkwell)."""
        self.qd = ZERO3
        self.t_ns += n_steps * self.h_ns

    def read_counts(self) -> tuple[int, int, int]:
        """Encoder counts of the current angles: round-half-up of θ·counts/rad, with noise if set."""
        k, sigma = self.counts_per_rad, self.noise_sigma
        if sigma > 0.0:
            g = self._rng.gauss
            return tuple(math.floor(qi * k + g(0.0, sigma) + 0.5) for qi in self.q)  # type: ignore[return-value]
        return tuple(math.floor(qi * k + 0.5) for qi in self.q)  # type: ignore[return-value]

    def read(self) -> Reading:
        """The device side's reading (omni_hil.protocol.device_side.Hardware): an emulated arm has no
        buttons and raises no faults."""
        return Reading(self.t_ns, self.read_counts(), 0, 0)

    def energy(self) -> float:
        return dynamics.energy(self.body, self.q, self.qd)
