"""Lock-step simulation in simulated time: the emulator's plant and the control step in
one process, no network, no clock. Each cycle: the plant reports counts, the control step
(the same code the daemon runs) answers with a command, the plant integrates one control
period with it held. Deterministic: the same config gives byte-identical results.

With a recorder, each cycle is logged exactly as the daemon logs it: the state and the
command as wire bytes (so ``omni-hil replay`` treats sim and daemon logs alike), and the
cycle's diagnostics and controller state.

Stalls (``Stall``, ``--stall AT:DURATION``) stop the controller for a while as an OS
hiccup stops the daemon: no sample reaches it and no command leaves it; the device keeps
the last command while it is fresh by its watchdog's rule (device_side.fresh,
``device.watchdog_periods``) and applies zero after, as every device side does. On resume
the controller's first sample says WATCHDOG if the device zeroed, as the daemon's would.
This shows in-process, deterministically, what a stall of a given length does to the
arm and whether the control recovers.

``sim.command_delay_periods`` delays each command within its period: the plant holds the
previous one that long first (1: the device applies it at its next tick)."""

from __future__ import annotations

from typing import Callable, NamedTuple, Protocol, Sequence

from pydantic import ValidationError

from omni_hil import plugins
from omni_hil.provenance import provenance
from omni_hil.protocol import wire
from omni_hil.config import ConfigError, OmniConfig, format_validation_error
from omni_hil.daemon.stalls import Stalls
from omni_hil.protocol.device_side import fresh
from omni_hil.recording.recorder import Recorder
from omni_hil.control import kinematics
from omni_hil.control.cycle import Diagnostics, Sample
from omni_hil.control.steps import make_step
from omni_hil.control.metrics import ErrorWindow, SummaryAccumulator
from omni_hil.types import Vec3, ZERO3


class SimPlant(Protocol):
    """What the simulation needs of a plant (device_emulator.plant.Plant is one)."""

    t_ns: int

    def read_counts(self) -> tuple[int, int, int]: ...

    def apply_torque(self, tau_nm: Vec3) -> Vec3: ...

    def advance(self, n_steps: int) -> None: ...


def make_plant(cfg: OmniConfig) -> SimPlant:
    """The plant ``sim.plant`` names in the ``omni_hil.plants`` entry points (the emulator's
    package registers ``emulator``): omni_hil never imports that package itself. A plant
    class with a ``Config`` (a pydantic model) gets ``sim.plant_config`` validated by it,
    as ``cls(cfg, config)``; one without (the emulator) reads its section of the tree."""
    name = cfg.sim.plant
    try:
        cls = plugins.load(plugins.PLANTS, name)
    except plugins.PluginError as exc:
        raise ConfigError(f"sim.plant: {exc}") from None
    config_class = getattr(cls, "Config", None)
    if config_class is None:
        cfg.require("emulator")
        return cls(cfg)
    try:
        own = config_class.model_validate(cfg.sim.plant_config or {})
    except ValidationError as err:
        raise ConfigError(f"sim.plant_config ({name}'s Config): {format_validation_error(err)}") from None
    return cls(cfg, own)


class _TrueError:
    """The tracking error of the plant's true angles (no quantisation, no encoder noise), by
    the controller's kinematics, over the summary's window: what the arm did, where the
    summary's error is what the controller saw. With one count of encoder noise the seen
    error alone is about 0.1 mm at the tip. Plants that do not expose ``q`` give none."""

    def __init__(self, cfg: OmniConfig, plant: SimPlant):
        self.plant = plant if hasattr(plant, "q") else None
        k = cfg.kinematics
        self.fk_args = (k.l1_m, k.l2_m, k.ly_m, k.lz_m)
        self.window = ErrorWindow(cfg)

    def add(self, d: Diagnostics) -> None:
        if self.plant is not None:
            x, r = kinematics.forward(self.plant.q, *self.fk_args), d.x_ref_m   # type: ignore[attr-defined]
            self.window.add((r[0] - x[0], r[1] - x[1], r[2] - x[2]))

    def result(self) -> dict:
        w = self.window
        if not len(w):
            return {"rms_error_true_m": None, "max_abs_error_true_m": None}
        return {"rms_error_true_m": w.rms(), "max_abs_error_true_m": w.max()}


class Stall(NamedTuple):
    """The controller stopped from at_s (simulated time) for duration_s."""

    at_s: float
    duration_s: float


def parse_stall(text: str) -> Stall:
    """'7.3:0.1' -> Stall(7.3, 0.1): at 7.3 s, for 100 ms."""
    at, sep, dur = text.partition(":")
    try:
        stall = Stall(float(at), float(dur))
    except ValueError:
        stall = None
    if not sep or stall is None or not (stall.at_s >= 0.0 and stall.duration_s > 0.0):
        raise ValueError(f"stall {text!r}: expected AT_S:DURATION_S, e.g. 7.3:0.1 (at 7.3 s, for 100 ms)")
    return stall


def run(cfg: OmniConfig, duration_s: float,
        on_cycle: Callable[[Sample, Diagnostics], None] | None = None,
        recorder: Recorder | None = None, plant: SimPlant | None = None,
        stalls: Sequence[Stall] = ()) -> dict:
    """Run round(duration_s × rate) cycles on `plant` (default: the emulator's), the
    controller stopped during each of `stalls`; returns the summary dict (with a
    ``stalls`` entry when there were any: the daemon's stall fields, and each stall's
    time, length and whether the device zeroed)."""
    step = make_step(cfg)
    plant = plant if plant is not None else make_plant(cfg)
    acc = SummaryAccumulator(cfg)
    codec = wire.Codec.from_config(cfg)
    substeps = cfg.physics_substeps
    delay = round(cfg.sim.command_delay_periods * substeps)   # physics steps the previous command still holds
    rate = cfg.loop.rate_hz
    stalled = {k for s in stalls for k in range(round(s.at_s * rate), round((s.at_s + s.duration_s) * rate))}
    watchdog_ns = cfg.watchdog_ns
    answered_ns = 0           # device time of the state the last command answered
    zeroed = False            # the device applied zero at this tick (its watchdog)
    stall_log: list[dict] = []
    true_error = _TrueError(cfg, plant)
    state = None
    for seq in range(round(duration_s * rate)):
        if seq in stalled:    # the controller is stopped: the device decides alone
            if not stall_log or stall_log[-1]["end_seq"] != seq:
                stall_log.append({"at_s": seq / rate, "seq": seq, "end_seq": seq, "watchdog_zeroed": False})
            stall_log[-1]["end_seq"] = seq + 1
            if not fresh(plant.t_ns, answered_ns, watchdog_ns):
                plant.apply_torque(ZERO3)
                zeroed = stall_log[-1]["watchdog_zeroed"] = True
            plant.advance(substeps)
            continue
        sample = Sample(seq, plant.t_ns, plant.read_counts(), zeroed)
        state, command, diag = step.step(state, sample)
        true_error.add(diag)
        answered_ns, zeroed = plant.t_ns, False
        if delay:
            plant.advance(delay)
        plant.apply_torque(command.torque_nm)
        if substeps > delay:
            plant.advance(substeps - delay)
        acc.add(diag)
        if on_cycle is not None:
            on_cycle(sample, diag)
        if recorder is not None:
            state_bytes = codec.encode_state(wire.StateMsg(
                seq, sample.t_ns, sample.counts, 0,
                wire.FLAG_LOCKSTEP | (wire.FLAG_WATCHDOG if sample.device_zeroed else 0), 0,
                seq - 1 if seq else wire.NO_SEQ, 0 if seq else -1, 0, 0))
            recorder.cycle(seq, sample.t_ns, 0, state_bytes, codec.encode_command(seq, sample.t_ns, command),
                           diag, state, None, None)
    result = acc.result()
    result.update(true_error.result())
    if stall_log:           # the daemon's summary fields (stalls.Stalls), and each stall
        st = Stalls()
        events = []
        for s in stall_log:
            n = s["end_seq"] - s["seq"]
            st.add(n * cfg.loop.period_ns)
            st.watchdog_zeroed += s["watchdog_zeroed"]
            events.append({"at_s": s["at_s"], "duration_s": n / rate, "watchdog_zeroed": s["watchdog_zeroed"]})
        result["stalls"] = {**st.summary(), "events": events}
    result["provenance"] = provenance(cfg)     # version, git_commit (a checkout's), config_sha256
    return result
