"""What the daemon writes down of its inputs and decisions, through the flight recorder:
on /omni/io every input (a state and its command, a rejected payload, an operator request,
the stale timer when it acted, the stop) with its decisions, which replay re-runs; on
/omni/log the transitions and the missed deadlines, for a person. Without a recorder it
writes nothing."""

from __future__ import annotations

import time
from pathlib import Path

from omni_hil.config import OmniConfig
from omni_hil.daemon.core import Decision, Outcome
from omni_hil.daemon.supervisor import Mode
from omni_hil.recording.recorder import RecordIntake
from omni_hil.recording.recorder_process import RecorderProcess
from omni_hil.recording.schemas import LOG_ERROR, LOG_INFO, LOG_WARNING


def _texts(decisions: list[Decision]) -> list[str]:
    return [d.text() for d in decisions]


class Journal:
    def __init__(self, rec: RecordIntake | None = None):
        self.rec = rec

    def open(self, cfg: OmniConfig, out_dir: Path | None, live: bool) -> None:
        """The daemon's recorder, run-<time>.mcap in out_dir, if recording is on: in a process
        of its own (recorder_process), so that encoding and compression do not hold the
        loop's GIL. An unwritable place raises here, before anything else opens."""
        if not cfg.recording.enabled or out_dir is None:     # the run's start line says which
            return
        stem = "run-" + time.strftime("%Y%m%d-%H%M%S")
        offset = time.time_ns() - time.monotonic_ns()   # MCAP log times are wall-clock ns
        self.rec = RecorderProcess(cfg, out_dir, stem, "daemon", log_time_offset_ns=offset, live=live)

    def log(self, decisions: list[Decision], t_ns: int) -> None:
        """Transitions, misses and stalls on /omni/log."""
        if self.rec is None:
            return
        for d in decisions:
            if d.event is not None:
                e = d.event
                self.rec.event(t_ns, LOG_ERROR if e.new is Mode.FAULT else LOG_INFO,
                               f"{e.old.value} -> {e.new.value}: {e.reason}")
            elif d.miss is not None:
                self.rec.event(t_ns, LOG_WARNING, f"deadline miss: {d.miss.what}")
            elif d.stall is not None:
                self.rec.event(t_ns, LOG_WARNING, f"stall {d.stall.note.value}: {d.stall.detail}")

    def rejected(self, rx_ns: int, payload: bytes, decisions: list[Decision]) -> None:
        self.log(decisions, rx_ns)
        if self.rec is not None:
            self.rec.rejected(rx_ns, payload, decisions[0].reject, _texts(decisions))

    def cycle(self, o: Outcome, rx_ns: int, payload: bytes, command: bytes, done_ns: int,
              decisions: list[Decision]) -> None:
        self.log(decisions, done_ns)
        if self.rec is not None and o.msg is not None:
            lat = o.msg.applied_cmd_latency_ns
            self.rec.cycle(o.msg.seq, rx_ns, o.run, payload, command, o.diag, o.ctrl, done_ns - rx_ns,
                           lat if lat >= 0 else None, _texts(decisions))

    def input(self, kind: str, t_ns: int, request: bytes, decisions: list[Decision]) -> None:
        """An input other than a state: ctl requests always, the timer and the stop when they decided."""
        self.log(decisions, t_ns)
        if self.rec is not None and (decisions or kind == "ctl"):
            self.rec.input(kind, t_ns, request, _texts(decisions))
