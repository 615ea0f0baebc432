"""Lock-step simulation in simulated time: the emulator's plant and the control step in
one process, no network, no clock. Each cycle: the plant reports counts, the control step
(the same code the daemon runs) answers with a command, the plant integrates one control
period with it held. Deterministic: the same config gives byte-identical results.

With a recorder, each cycle is logged exactly as the daemon logs it: the state and the
command as wire bytes (so ``omni-hil replay`` treats sim and daemon logs alike), and the
cycle's diagnostics and controller state."""

from __future__ import annotations

import importlib
from typing import Callable, Protocol

from . import wire
from .config import OmniConfig
from .recorder import Recorder
from .step import ControlStep, Diagnostics, Sample
from .summary import SummaryAccumulator


class SimPlant(Protocol):
    """What the simulation needs of a plant (device_emulator.plant.Plant is one)."""

    t_ns: int

    def read_counts(self) -> tuple[int, int, int]: ...

    def apply_torque(self, tau_nm: tuple[float, float, float]) -> tuple[float, float, float]: ...

    def advance(self, n_steps: int) -> None: ...


# Plants by name, as module:class, imported only when asked for (as python-can picks a
# bus backend from a table): omni_hil never imports the emulator's package itself.
PLANTS = {"emulator": "device_emulator.plant:Plant"}


def make_plant(cfg: OmniConfig, name: str = "emulator") -> SimPlant:
    cfg.require("emulator")
    module, _, cls = PLANTS[name].partition(":")
    return getattr(importlib.import_module(module), cls)(cfg)


def run(cfg: OmniConfig, duration_s: float,
        on_cycle: Callable[[Sample, Diagnostics], None] | None = None,
        recorder: Recorder | None = None, plant: SimPlant | None = None) -> dict:
    """Run round(duration_s × rate) cycles on `plant` (default: the emulator's); returns
    the summary dict."""
    step = ControlStep(cfg)
    plant = plant if plant is not None else make_plant(cfg)
    acc = SummaryAccumulator(cfg)
    codec = wire.Codec(cfg.transport.device_id, cfg.device.counts_per_rev)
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
        if recorder is not None:
            state_bytes = codec.encode_state(wire.StateMsg(
                seq, sample.t_ns, sample.counts, 0, wire.FLAG_LOCKSTEP, 0,
                seq - 1 if seq else wire.NO_SEQ, 0 if seq else -1, 0, 0))
            recorder.cycle(seq, sample.t_ns, 0, state_bytes, codec.encode_command(seq, sample.t_ns, command),
                           diag, state, None, None)
    return acc.result()
