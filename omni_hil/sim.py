"""Lock-step simulation in simulated time: the emulator's plant and the control step in
one process, no network, no clock. Each cycle: the plant reports counts, the control step
(the same code the daemon runs) answers with a torque, the plant integrates one control
period with it held. Deterministic: the same config gives byte-identical results."""

from __future__ import annotations

from typing import Callable

from device_emulator.plant import Plant

from .config import OmniConfig
from .step import ControlStep, Diagnostics, Sample
from .summary import SummaryAccumulator


def run(cfg: OmniConfig, duration_s: float,
        on_cycle: Callable[[Sample, Diagnostics], None] | None = None) -> dict:
    """Run round(duration_s × rate) cycles; returns the summary dict."""
    step = ControlStep(cfg)
    plant = Plant(cfg)
    acc = SummaryAccumulator(cfg)
    substeps = cfg.physics_substeps
    state = None
    for seq in range(round(duration_s * cfg.loop.rate_hz)):
        sample = Sample(seq, plant.t_ns, plant.read_counts())
        state, command, diag = step.step(state, sample)
        plant.apply_torque(command.torque_nm)
        plant.advance(substeps)
        acc.add(diag)
        if on_cycle is not None:
            on_cycle(sample, diag)
    return acc.result()
