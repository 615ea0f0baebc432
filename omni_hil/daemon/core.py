"""Decides what the daemon does with each input: a state, an operator request, a timer.

``DaemonCore`` holds every decision of ``omni-hil run`` and no IO: it is given the
payload and the time it arrived, and returns the command to send and the decisions it
made (``Decision``: a rejection, a missed deadline, a stall, a mode transition), in
order. The runner (``runner.py``) wires it to the transport, the clock, the recorder and
systemd; replay (``replay.py``) feeds it a log's recorded inputs and compares its
decisions with the recorded ones. The parts it composes decide one thing each:
``InputGate`` (order), ``DeadlineMonitor`` (timing, misses, stalls), ``ModeController``
(modes and the run), ``ControlStep`` (the torque, through safety: ``self.control``).
"""

from __future__ import annotations

import json
from typing import Any, NamedTuple

from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.control.faults import DeviceFault, Fault, Reason
from omni_hil.daemon.deadlines import NONE, DeadlineMonitor, Verdict
from omni_hil.daemon.misses import Miss
from omni_hil.daemon.stalls import StallReport
from omni_hil.daemon.input_gate import InputGate
from omni_hil.daemon.mode_controller import ModeController
from omni_hil.control.cycle import CycleState, Diagnostics, Sample
from omni_hil.control.steps import make_step
from omni_hil.control.metrics import SummaryAccumulator
from omni_hil.daemon.supervisor import Event, Mode
from omni_hil.types import Named


class DecisionKind(Named):
    REJECT = "reject"
    MISS = "miss"
    STALL = "stall"
    MODE = "mode"


class Decision(NamedTuple):
    """One decision, as recorded on /omni/io (``text``): a rejection, a missed deadline, a
    stall's note or a mode transition, by ``kind``; the field of that kind says what."""

    kind: DecisionKind
    reject: str | None = None            # reject: the reason
    miss: Miss | None = None             # miss: the cycle's seq, the kind, what happened
    stall: StallReport | None = None     # stall: begin, ridden, recovered, not_recovered, and how long
    event: Event | None = None           # mode: the transition and its reason

    @classmethod
    def rejected(cls, reason: str) -> "Decision":
        return cls(DecisionKind.REJECT, reject=reason)

    @classmethod
    def missed(cls, m: Miss) -> "Decision":
        return cls(DecisionKind.MISS, miss=m)

    @classmethod
    def stalled(cls, s: StallReport) -> "Decision":
        return cls(DecisionKind.STALL, stall=s)

    @classmethod
    def moved(cls, e: Event) -> "Decision":
        return cls(DecisionKind.MODE, event=e)

    @property
    def new_mode(self) -> Mode | None:
        """A mode decision's new mode (None for the other kinds)."""
        return self.event.new if self.event is not None else None

    def text(self) -> str:
        """KIND:WHAT[:DETAIL], as /omni/io records it (replay compares these)."""
        if self.miss is not None:
            what, detail = self.miss.kind.value, f"seq {self.miss.seq}: {self.miss.what}"
        elif self.stall is not None:
            what, detail = self.stall.note.value, self.stall.detail
        elif self.event is not None:
            what, detail = f"{self.event.old.value}->{self.event.new.value}", str(self.event.reason)
        else:
            what, detail = str(self.reject), ""
        return f"{self.kind.value}:{what}:{detail}" if detail else f"{self.kind.value}:{what}"


class Outcome(NamedTuple):
    """What became of one state payload."""

    msg: wire.StateMsg | None          # None: rejected, not answered
    command: safety.Command            # the command answering it (ZERO unless RUNNING)
    diag: Diagnostics | None           # the control step's, when one ran
    ctrl: CycleState | None            # the controller's state after it
    run: int | None                    # the index of the RUNNING period it belongs to
    decisions: list[Decision]


class DaemonCore:
    def __init__(self, cfg: OmniConfig):
        self.cfg = cfg
        self.codec = wire.Codec.from_config(cfg)
        self.control = make_step(cfg)
        self.gate = InputGate(self.codec, cfg.daemon.max_out_of_order_samples)
        self.timing = DeadlineMonitor(cfg)
        self.modes = ModeController(cfg, self.control.rad_per_count)
        self.acc = SummaryAccumulator(cfg)
        self.stale_ns = self.timing.stale_ns
        self.samples_handled = 0             # every admitted state, answered
        self.rejected: dict[str, int] = {}
        self.faults: list[tuple[int, Reason]] = []   # (t_ns, reason) of every latched fault

    # ------------------------------------------------------------------ helpers
    def link_up(self, now_ns: int) -> bool:
        return self.gate.link_up(now_ns, self.stale_ns)

    def _fault(self, t_ns: int, reason: Reason, out: list[Decision]) -> None:
        e = self.modes.fault(t_ns, reason)
        if e is not None:
            self.faults.append((t_ns, reason))
            out.append(Decision.moved(e))

    def _reject(self, reason: str, out: list[Decision]) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        out.append(Decision.rejected(reason))

    def _timing(self, verdict: Verdict, t_ns: int, out: list[Decision]) -> None:
        if verdict is NONE:          # most cycles: nothing to decide (and no generator to build)
            return
        out.extend(Decision.missed(m) for m in verdict.misses)
        if verdict.stall is not None:
            out.append(Decision.stalled(verdict.stall))
        if verdict.fault is not None:
            self._fault(t_ns, verdict.fault, out)

    def _start_run(self, t_ns: int, out: list[Decision]) -> None:
        """ARMED → RUNNING: every part's per-run state starts here, and only here."""
        e = self.modes.start(t_ns)
        if e is not None:
            self.gate.new_run()
            self.timing.new_run()
            out.append(Decision.moved(e))

    # ------------------------------------------------------------------ one state
    def on_state(self, payload: bytes, rx_ns: int) -> Outcome:
        # Every line here runs before the put, 1000 times a second at 1 kHz: the mode is read
        # off the supervisor (sup.mode, not the property), and nothing is built that is not used.
        out: list[Decision] = []
        modes = self.modes
        sup = modes.sup
        running = sup.mode is Mode.RUNNING
        a = self.gate.admit(payload, rx_ns, running)
        m = a.msg
        if m is None:
            self._reject(a.reject, out)                      # type: ignore[arg-type]
            if a.out_of_order_fault:
                self._fault(rx_ns, Fault.OUT_OF_ORDER_SAMPLES, out)   # two publishers, or a link replaying
            return Outcome(None, safety.ZERO, None, None, None, out)
        self.samples_handled += 1
        self._timing(self.timing.on_sample(m, rx_ns, a.gap, a.interval_ns, running, modes.running_cycles > 0),
                     rx_ns, out)
        if m.faults and sup.mode in (Mode.ARMED, Mode.RUNNING):
            self._fault(rx_ns, DeviceFault(m.faults), out)

        if sup.mode is Mode.ARMED:
            if a.gap:
                modes.still.clear()    # samples lost: the arm was not watched, stillness counts anew
            started, e = modes.armed_sample(m.counts, rx_ns)
            if started:
                self._start_run(rx_ns, out)
            elif e is not None:
                out.append(Decision.moved(e))

        if sup.mode is not Mode.RUNNING:
            return Outcome(m, safety.ZERO, None, None, None, out)
        ctrl, command, diag = self.control.step(modes.ctrl, Sample(m.seq, m.device_time_ns, m.counts,
                                                                   bool(m.flags & wire.FLAG_WATCHDOG)))
        modes.ran(ctrl)
        run = modes.run_index
        if diag.new_fault is not None:
            self._fault(rx_ns, diag.new_fault, out)
            command = safety.ZERO
        return Outcome(m, command, diag, ctrl, run, out)

    def replied(self, o: Outcome, rx_ns: int, done_ns: int) -> list[Decision]:
        """The reply to o's state (received at rx_ns) left at done_ns: its deadline, and the
        run's metrics. Nothing here changes the command, so the runner calls it after the put."""
        if o.diag is not None:
            self.acc.add(o.diag)
        out: list[Decision] = []
        self._timing(self.timing.on_reply(o.msg.seq, rx_ns, done_ns, self.modes.mode is Mode.RUNNING), done_ns, out)
        return out

    # ------------------------------------------------------------------ other inputs
    def on_ctl(self, payload: bytes, now_ns: int) -> tuple[dict[str, Any], list[Decision]]:
        """An operator request; returns the reply (without status) and the decisions."""
        try:
            req = json.loads(payload.decode("utf-8") or "{}")
            cmd = req.get("cmd", "status") if isinstance(req, dict) else None
        except (UnicodeDecodeError, json.JSONDecodeError):
            cmd = None
        if cmd == "enable":
            r = self.modes.enable(now_ns, self.link_up(now_ns))
        elif cmd == "disable":
            r = self.modes.disable(now_ns)
        elif cmd == "reset":
            r = self.modes.reset(now_ns)
        elif cmd == "status":
            return {"ok": True, "message": self.modes.mode.value}, []
        else:
            return {"ok": False, "message": "unknown request: expected {\"cmd\": status|enable|disable|reset}"}, []
        return {"ok": r.ok, "message": r.message}, [Decision.moved(r.event)] if r.event is not None else []

    def on_timer(self, now_ns: int) -> list[Decision]:
        """Between samples: no sample for stale_after_periods while RUNNING (a stall, FAULT past
        the ride-through), or for the ride-through while ARMED (link lost)."""
        out: list[Decision] = []
        mode = self.modes.mode
        if self.gate.last_seq is None or mode not in (Mode.ARMED, Mode.RUNNING):
            return out
        if mode is Mode.ARMED and self.link_up(now_ns):
            return out
        self._timing(self.timing.stale(now_ns, self.gate.last_rx_ns, mode is Mode.RUNNING), now_ns, out)
        return out

    def wake_ns(self) -> int | None:
        """When the timer must look next (None: no sample yet, or not ARMED/RUNNING)."""
        if self.gate.last_seq is None or self.modes.mode not in (Mode.ARMED, Mode.RUNNING):
            return None
        return self.gate.last_rx_ns + self.timing.wake_after_ns(self.modes.mode is Mode.RUNNING)

    def stop(self, now_ns: int) -> list[Decision]:
        r = self.modes.disable(now_ns, reason="stop")
        return [Decision.moved(r.event)] if r.event is not None else []

    def recording_failed(self, t_ns: int) -> list[Decision]:
        """The recorder's writer failed: recording.on_write_error decides."""
        out: list[Decision] = []
        if self.cfg.recording.on_write_error == "stop":
            self._fault(t_ns, Fault.RECORDING_FAILED, out)
        return out
