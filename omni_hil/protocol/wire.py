"""The wire protocol between the controller daemon and the device side (the emulator or
a real OpenHaptics bridge). One definition, imported by both; docs/wire-protocol.md
documents the same layouts for a C or C++ bridge.

Key expressions, under ``<key_prefix>/<device_id>/``:

  state          device → daemon   StateMsg, one per servo tick
  command        daemon → device   CommandMsg, one per state
  status         daemon → anyone   JSON, at ``daemon.status_rate_hz`` (≤ 10 Hz)
  ctl            daemon queryable  JSON request {"cmd": ...} → JSON reply
  alive/bridge   liveliness token of the device side
  alive/controller  liveliness token of the daemon

All binary messages are little-endian, fixed length, and start with the same header.
A payload with the wrong magic, version, kind, length or device id, with NaN/Inf, with
encoder counts beyond one revolution, a negative time, status or command flag bits this
version does not define, or a reserved word that is not zero, raises WireError with a
short reason (REJECT_REASONS); nothing else is ever raised, whatever the bytes. Unknown
fault bits are accepted: any fault bit is a device fault to the daemon.
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING, NamedTuple

from omni_hil.control.safety import Command
from omni_hil.types import Vec3

if TYPE_CHECKING:
    from omni_hil.config import OmniConfig

MAGIC = b"OMNI"
VERSION = 1
KIND_STATE = 1
KIND_COMMAND = 2
NO_SEQ = 0xFFFF_FFFF_FFFF_FFFF   # "no command applied yet"

# header: magic, version, kind, device id (NUL-padded ASCII)
_HEADER = "<4sHH16s"
# state: header, seq, device_time_ns, counts[3], buttons, status flags, fault bits, 2 × reserved,
#        applied_cmd_seq, applied_cmd_latency_ns, late_commands, rejected_commands
# (the reserved words keep every 8-byte field 8-byte aligned, as a C struct would have it)
_STATE = struct.Struct(_HEADER + "Qq3iIIIIIQqII")
# command: header, answers_seq, daemon_time_ns, torque_nm[3], flags, reserved
_COMMAND = struct.Struct(_HEADER + "Qq3dII")
STATE_SIZE = _STATE.size      # 96
COMMAND_SIZE = _COMMAND.size  # 72

# state status flags
FLAG_WATCHDOG = 1 << 0        # the device is applying zero torque: no fresh command
FLAG_TORQUE_ON = 1 << 1       # the device is applying a commanded (enabled) torque
FLAG_LOCKSTEP = 1 << 2        # the device side runs in lock-step
FLAG_CLAMPED = 1 << 3         # the device clamped the last command

# state fault bits (OpenHaptics error conditions a bridge may report)
FAULT_MAX_FORCE = 1 << 0
FAULT_MAX_VELOCITY = 1 << 1
FAULT_MOTOR_TEMP = 1 << 2
FAULT_COMM = 1 << 3
FAULT_CALIBRATION = 1 << 4
FAULT_FORCE_OFF = 1 << 5       # force output off while the device side commands torque (omni-bridge)
FAULT_POSE = 1 << 6            # the position interlock refused torque: f(θ) and the device disagree (omni-bridge)

STATE_FLAGS = FLAG_WATCHDOG | FLAG_TORQUE_ON | FLAG_LOCKSTEP | FLAG_CLAMPED

# command flags
CMD_ENABLE = 1 << 0           # 0: the device must apply zero torque

# Every reason a receiver rejects a payload for (the keys of the daemon's `rejected` count).
REJECT_REASONS = ("length", "magic", "version", "kind", "device_id", "counts_range", "time", "flags",
                  "reserved", "non_finite")


class WireError(ValueError):
    """A payload that must be rejected; str() is a short reason used as a counter key."""


class StateMsg(NamedTuple):
    seq: int
    device_time_ns: int
    counts: tuple[int, int, int]
    buttons: int
    flags: int
    faults: int
    applied_cmd_seq: int          # the state seq the applied torque answered, NO_SEQ if none
    applied_cmd_latency_ns: int   # state sent → that command received, on the device's clock; -1 if none
    late_commands: int            # commands that arrived after their tick, since start
    rejected_commands: int        # command payloads the device rejected, since start


class CommandMsg(NamedTuple):
    answers_seq: int
    daemon_time_ns: int
    torque_nm: Vec3
    enable: bool


def _device_id_bytes(device_id: str) -> bytes:
    raw = device_id.encode("ascii")
    if len(raw) > 16:
        raise ValueError("device id longer than 16 bytes")
    return raw.ljust(16, b"\0")


class Codec:
    """Encoder and validating decoder for one device id and encoder resolution."""

    def __init__(self, device_id: str, counts_per_rev: int):
        self.device_id = _device_id_bytes(device_id)
        self.max_abs_counts = counts_per_rev

    @classmethod
    def from_config(cls, cfg: "OmniConfig", device_id: str | None = None) -> "Codec":
        """The codec of the configured device (transport.device_id), or of ``device_id``
        (one of a bridge's several devices)."""
        return cls(device_id or cfg.transport.device_id, cfg.device.counts_per_rev)

    # ------------------------------------------------------------------ header check
    def _check(self, data: bytes, size: int, kind: int) -> None:
        if len(data) != size:
            raise WireError("length")
        if data[0:4] != MAGIC:
            raise WireError("magic")
        version, k = struct.unpack_from("<HH", data, 4)
        if version != VERSION:
            raise WireError("version")
        if k != kind:
            raise WireError("kind")
        if data[8:24] != self.device_id:
            raise WireError("device_id")

    # ------------------------------------------------------------------------ state
    def encode_state(self, m: StateMsg) -> bytes:
        return _STATE.pack(MAGIC, VERSION, KIND_STATE, self.device_id, m.seq, m.device_time_ns, *m.counts,
                           m.buttons, m.flags, m.faults, 0, 0, m.applied_cmd_seq, m.applied_cmd_latency_ns,
                           m.late_commands, m.rejected_commands)

    def decode_state(self, data: bytes) -> StateMsg:
        self._check(data, STATE_SIZE, KIND_STATE)
        (_, _, _, _, seq, t_ns, c1, c2, c3, buttons, flags, faults, r1, r2,
         acs, lat, late, rej) = _STATE.unpack(data)
        m = self.max_abs_counts
        if not (-m <= c1 <= m and -m <= c2 <= m and -m <= c3 <= m):
            raise WireError("counts_range")
        if t_ns < 0:
            raise WireError("time")
        if flags & ~STATE_FLAGS:
            raise WireError("flags")
        if r1 or r2:
            raise WireError("reserved")
        return StateMsg(seq, t_ns, (c1, c2, c3), buttons, flags, faults, acs, lat, late, rej)

    # ---------------------------------------------------------------------- command
    def encode_command(self, answers_seq: int, daemon_time_ns: int, command: Command) -> bytes:
        if type(command) is not Command:
            raise TypeError("encode_command takes a safety.Command: torques leave only through safety")
        return _COMMAND.pack(MAGIC, VERSION, KIND_COMMAND, self.device_id, answers_seq, daemon_time_ns,
                             *command.torque_nm, CMD_ENABLE if command.enable else 0, 0)

    def decode_command(self, data: bytes) -> CommandMsg:
        self._check(data, COMMAND_SIZE, KIND_COMMAND)
        _, _, _, _, seq, t_ns, t1, t2, t3, flags, res = _COMMAND.unpack(data)
        if not (math.isfinite(t1) and math.isfinite(t2) and math.isfinite(t3)):
            raise WireError("non_finite")
        if flags & ~CMD_ENABLE:
            raise WireError("flags")
        if res:
            raise WireError("reserved")
        return CommandMsg(seq, t_ns, (t1, t2, t3), bool(flags & CMD_ENABLE))


class Keys(NamedTuple):
    state: str
    command: str
    status: str
    ctl: str
    alive_device: str      # the key's last chunk is "bridge" whichever process plays the device (the contract's name)
    alive_controller: str


def keys(key_prefix: str, device_id: str) -> Keys:
    base = f"{key_prefix}/{device_id}"
    return Keys(f"{base}/state", f"{base}/command", f"{base}/status", f"{base}/ctl",
                f"{base}/alive/bridge", f"{base}/alive/controller")
