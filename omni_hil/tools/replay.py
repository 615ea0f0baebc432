"""``omni-hil replay``: feed a log's recorded inputs through the controller again.

Every recorded state (the wire bytes as received) of a RUNNING period goes through a fresh
ControlStep with the recorded config, and each torque is compared bit for bit with the
command that was sent. A RUNNING period that began before the file did (a rotated log)
is seeded from the controller state recorded with its first cycle.

With ``config``, the same inputs run through other gains (open loop: the recorded states
do not respond to the new torques) and a new MCAP is written for analysis.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import orjson

from omni_hil.recording import schemas
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.recording.logs import LogInfo, iter_messages, read_info
from omni_hil.control.cycle import CycleState, Sample
from omni_hil.control.steps import make_step

# The daemon time field of a command (bytes 32-40): when it was sent, not a decision.
_CMD_TIME = slice(32, 40)


@dataclass
class Divergence:
    seq: int
    cycle: int
    field: str
    recorded: float
    replayed: float

    def __str__(self) -> str:
        return (f"first divergence at seq {self.seq} (cycle {self.cycle}): {self.field} recorded "
                f"{self.recorded!r} ({self.recorded.hex()}) replayed {self.replayed!r} ({self.replayed.hex()})")


@dataclass
class ReplayResult:
    info: LogInfo
    cycles: int
    divergence: Divergence | None
    seeded_runs: int


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def replay(path: Path, config: OmniConfig | None = None, recorder=None,
           progress: Callable[[int], None] | None = None) -> ReplayResult:
    info = read_info(path)
    cfg = config or info.config
    codec = wire.Codec.from_config(info.config)
    step = make_step(cfg)
    compare = config is None
    state: CycleState | None = None
    run_of_state: int | None = None
    pending: tuple | None = None   # the first io record of a run, until its cycle record says how it began
    seeded = 0
    cycles = 0
    divergence: Divergence | None = None

    def run_cycle(seq: int, rx_ns: int, run: int, state_bytes: bytes, command_bytes: bytes) -> None:
        nonlocal state, cycles, divergence
        msg = codec.decode_state(state_bytes)
        state, cmd, diag = step.step(state, Sample(msg.seq, msg.device_time_ns, msg.counts,
                                                   bool(msg.flags & wire.FLAG_WATCHDOG)))
        cycles += 1
        if progress is not None and cycles % 1000 == 0:
            progress(cycles)
        if recorder is not None:
            recorder.cycle(seq, rx_ns, run, state_bytes, codec.encode_command(seq, rx_ns, cmd), diag, state, None, None)
        if compare and divergence is None:
            sent = codec.decode_command(command_bytes)
            for j in range(3):
                if _bits(sent.torque_nm[j]) != _bits(cmd.torque_nm[j]):
                    divergence = Divergence(seq, diag.cycle, f"torque_nm[{j}]", sent.torque_nm[j], cmd.torque_nm[j])
                    return
            if sent.enable != cmd.enable:
                divergence = Divergence(seq, diag.cycle, "enable", float(sent.enable), float(cmd.enable))

    for topic, _t, data in iter_messages(info, [schemas.TOPIC_IO, schemas.TOPIC_CYCLE]):
        if topic == schemas.TOPIC_CYCLE:
            if pending is None:
                continue
            m = orjson.loads(data)
            if (m["run"], m["seq"]) != (pending[2], pending[0]):
                continue
            if m["cycle"] == 0:            # the run starts here: run it from scratch
                state, run_of_state = None, pending[2]
                run_cycle(*pending)
            else:                          # it began before this file: take up its recorded state
                state, run_of_state = schemas.controller_state_from_dict(m["state"], step.law), pending[2]
                seeded += 1
            pending = None
            continue
        seq, rx_ns, run, state_bytes, command_bytes, rejected = schemas.decode_io(data)
        if run is None or command_bytes is None or rejected is not None:
            continue
        if run != run_of_state:
            pending = (seq, rx_ns, run, state_bytes, command_bytes)
            continue
        run_cycle(seq, rx_ns, run, state_bytes, command_bytes)
    return ReplayResult(info, cycles, divergence, seeded)


# ------------------------------------------------------------------ the daemon's decisions
@dataclass
class DecisionDivergence:
    record: int          # index of the /omni/io record
    seq: int
    input: str
    field: str           # "decisions" or "command"
    recorded: object
    replayed: object

    def __str__(self) -> str:
        return (f"first decision divergence at /omni/io record {self.record} ({self.input}, seq {self.seq}): "
                f"{self.field} recorded {self.recorded} replayed {self.replayed}")


@dataclass
class DecisionResult:
    inputs: int
    decisions: int
    divergence: DecisionDivergence | None
    skipped: str | None           # why the decisions were not replayed, if they were not


def replay_decisions(path: Path, info: LogInfo | None = None) -> DecisionResult:
    """Re-run the daemon's decisions (daemon_core.DaemonCore) on every input the log
    recorded on /omni/io, with its receive time and compute time, and compare the decisions
    and the commands (all but their send time) with what the daemon logged."""
    from omni_hil.daemon.core import DaemonCore

    info = info or read_info(path)
    if info.kind != "daemon":
        return DecisionResult(0, 0, None, f"a {info.kind} log: no daemon decisions in it")
    if info.file_index != 0:
        return DecisionResult(0, 0, None, f"file {info.file_index} of a rotation: the daemon's state at its start "
                                          "is in the files before it")
    core = DaemonCore(info.config)
    inputs = decided = 0
    for k, (_topic, _t, data) in enumerate(iter_messages(info, [schemas.TOPIC_IO])):
        rec = orjson.loads(data)
        if rec.get("decisions") is None:
            return DecisionResult(inputs, decided, None, "the log predates recorded decisions (omni-hil < 0.2)")
        kind, t = rec.get("input", "sample"), rec["rx_ns"]
        inputs += 1
        cmd = sent = b""
        if kind == "sample":
            o = core.on_state(schemas.base64.b64decode(rec["state"]), t)
            got = o.decisions
            if o.msg is not None:
                cmd = core.codec.encode_command(o.msg.seq, 0, o.command)
                sent = schemas.base64.b64decode(rec["command"]) if rec["command"] else b""
                got = got + core.replied(o, t, t + (rec["compute_ns"] or 0))
        elif kind == "ctl":
            got = core.on_ctl((rec["request"] or "").encode(), t)[1]
        elif kind == "timer":
            got = core.on_timer(t)
        else:
            got = core.stop(t)
        texts = [d.text() for d in got]
        decided += len(texts)
        if texts != rec["decisions"]:     # the decisions first: they say why a command differs
            return DecisionResult(inputs, decided, DecisionDivergence(k, rec["seq"], kind, "decisions",
                                                                      rec["decisions"], texts), None)
        if cmd[:_CMD_TIME.start] + cmd[_CMD_TIME.stop:] != sent[:_CMD_TIME.start] + sent[_CMD_TIME.stop:]:
            return DecisionResult(inputs, decided, DecisionDivergence(
                k, rec["seq"], kind, "command", _describe(sent, core), _describe(cmd, core)), None)
    return DecisionResult(inputs, decided, None, None)


def _describe(cmd: bytes, core) -> str:
    try:
        m = core.codec.decode_command(cmd)
    except wire.WireError as exc:
        return f"<{exc}>"
    return f"(answers {m.answers_seq}, torque {m.torque_nm}, enable {m.enable})"
