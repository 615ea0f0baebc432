"""The device's half of the wire protocol, one copy for every device side (the emulator
and the OpenHaptics bridge): what it accepts as a command, which torque it applies, what
its state says. It decides; it does no IO and reads no clock: the runner passes the time
(the device side's monotonic clock, ns) and puts the bytes it returns.

The rules (docs/wire-protocol.md, "What a device side does, each tick"):
- intake: a command payload that does not decode, or that answers a state this side
  never sent (or sent longer ago than it remembers), is rejected and counted; a command
  answering an older state than the newest one held is late, counted, and dropped;
  otherwise it becomes the newest command ("newest" = the highest answered seq);
- late: a command that arrives after a newer state than the one it answers was
  published (it missed its tick) is counted in ``late_commands``, once, on arrival;
- the torque for a tick: the newest command's torque when it is fresh (it answers a state
  sent within the watchdog) and has ENABLE; zero otherwise. WATCHDOG says "no fresh
  command", TORQUE_ON "an enabled command is applied"; a fresh command with ENABLE off
  gives neither. CLAMPED says the hardware clamped the torque applied;
- faults: a fault bit the hardware reports is latched, and forces zero torque, until the
  first command with ENABLE off after it (the controller has seen it and stopped); a
  condition that persists (calibration needed) is reported again at each reading;
- the state: seq, device time, counts, buttons from the hardware's reading, the latched
  fault bits; applied_cmd_seq and applied_cmd_latency_ns of the newest command (NO_SEQ and −1 before
  one); the flags of the last tick; the two counters.

``Hardware`` is the seam to the device: the emulator's plant and the HD library each
implement it.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

from omni_hil.protocol import wire
from omni_hil.types import Vec3, ZERO3


# How many published states a command may answer: a ring of their send times. A command
# answering a state older than this is rejected like one answering no state at all.
SENT_RING = 256


def fresh(now_ns: int, answered_tx_ns: int, watchdog_ns: int) -> bool:
    """The watchdog's rule: a command is fresh while the state it answers was sent within
    the watchdog time. Its arrival being recent does not make it fresh (a command queued
    while a process or the link stalled answers an old state)."""
    return now_ns - answered_tx_ns <= watchdog_ns


class Reading(NamedTuple):
    """One reading of the device, in the paper's frame."""

    device_time_ns: int
    counts: tuple[int, int, int]
    buttons: int
    faults: int          # wire.FAULT_* bits


class Hardware(Protocol):
    """The device behind the protocol: read the joints, apply a torque, report faults."""

    def read(self) -> Reading: ...

    def apply_torque(self, torque_nm: Vec3) -> Vec3:
        """Hold this torque (paper frame, N·m) until the next call; returns what the device
        applies after its own clamp."""
        ...


class Newest(NamedTuple):
    msg: wire.CommandMsg
    tx_ns: int           # when the state it answers was sent
    latency_ns: int      # that state sent → this command received


class DeviceSide:
    """Command intake, watchdog, flags and state encoding for one device id.

    Thread use: ``on_command`` runs on the transport's thread, ``tick`` and ``state`` on
    the device's loop; they share only single references and counters (each written by
    one of them), so no lock is taken on the device's loop."""

    def __init__(self, codec: wire.Codec, watchdog_ns: int, lockstep: bool = False):
        self.codec = codec
        self.watchdog_ns = watchdog_ns
        self.newest: Newest | None = None
        self.flags = wire.FLAG_LOCKSTEP if lockstep else 0
        self._base_flags = self.flags
        self._sent: list[tuple[int, int]] = [(-1, 0)] * SENT_RING   # (seq, tx_ns) by seq % SENT_RING
        self.last_sent_seq = -1
        self.late_commands = 0
        self.rejected_commands = 0
        self.watchdog_ticks = 0
        self.clamped_ticks = 0
        self.faults = 0                 # latched wire.FAULT_* bits

    # ---------------------------------------------------------------- intake
    def on_command(self, payload: bytes, rx_ns: int) -> wire.CommandMsg | None:
        """Take one command payload; returns the message when it became the newest."""
        try:
            msg = self.codec.decode_command(payload)
        except wire.WireError:
            self.rejected_commands += 1
            return None
        seq = msg.answers_seq
        sent_seq, tx_ns = self._sent[seq % SENT_RING]
        if sent_seq != seq:     # answers no state of ours (an old run, a forgery, or too old)
            self.rejected_commands += 1
            return None
        if seq < self.last_sent_seq:
            self.late_commands += 1     # a newer state is out: this one missed its tick
        newest = self.newest
        if newest is not None and seq < newest.msg.answers_seq:
            return None                 # older than the command held: never replaces it
        if not msg.enable:
            # The controller has stopped: the latch clears. (A bit noted on the device's loop
            # at this instant may be lost; a condition is noted again at the next reading.)
            self.faults = 0
        self.newest = Newest(msg, tx_ns, rx_ns - tx_ns)
        return msg

    # ---------------------------------------------------------------- one tick
    def note_faults(self, bits: int) -> None:
        """Fault bits the hardware reported (wire.FAULT_*): latched, and zero torque until cleared."""
        if bits:
            self.faults |= bits

    def choose(self, now_ns: int) -> Vec3:
        """The torque to apply from now on, and the flags that say why."""
        newest = self.newest
        base = self._base_flags
        if newest is None or not fresh(now_ns, newest.tx_ns, self.watchdog_ns):
            self.flags = base | wire.FLAG_WATCHDOG
            self.watchdog_ticks += 1
            return ZERO3
        if not newest.msg.enable or self.faults:
            self.flags = base
            return ZERO3
        self.flags = base | wire.FLAG_TORQUE_ON
        return newest.msg.torque_nm

    def tick(self, hw: Hardware, now_ns: int) -> Vec3:
        """Choose the torque for this tick and apply it through the hardware; returns what
        the hardware applied."""
        wanted = self.choose(now_ns)
        return self.applied(wanted, hw.apply_torque(wanted))

    def applied(self, wanted: Vec3, applied: Vec3) -> Vec3:
        """Note what the hardware made of the torque (CLAMPED when it differs)."""
        if applied != tuple(wanted):
            self.flags |= wire.FLAG_CLAMPED
            self.clamped_ticks += 1
        return applied

    def apply_now(self, msg: wire.CommandMsg) -> Vec3:
        """Lock-step: the command answering the current state is applied as it arrives (the
        device waited for it, so it is fresh by construction)."""
        self.flags = self._base_flags | (wire.FLAG_TORQUE_ON if msg.enable else 0)
        return msg.torque_nm if msg.enable else ZERO3

    # ---------------------------------------------------------------- state out
    def state(self, seq: int, reading: Reading, tx_ns: int) -> bytes:
        """The state payload for `seq`, to be sent now (tx_ns); remembers the send time."""
        self.note_faults(reading.faults)
        newest = self.newest
        data = self.codec.encode_state(wire.StateMsg(
            seq, reading.device_time_ns, reading.counts, reading.buttons, self.flags, self.faults,
            newest.msg.answers_seq if newest else wire.NO_SEQ, newest.latency_ns if newest else -1,
            self.late_commands & 0xFFFF_FFFF, self.rejected_commands & 0xFFFF_FFFF))
        self._sent[seq % SENT_RING] = (seq, tx_ns)
        self.last_sent_seq = seq
        return data

    def report(self) -> dict:
        return {"late_commands": self.late_commands, "rejected_commands": self.rejected_commands,
                "watchdog_ticks": self.watchdog_ticks, "clamped_ticks": self.clamped_ticks}
