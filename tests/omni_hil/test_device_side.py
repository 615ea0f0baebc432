"""The shared device side's decisions, in process, with scripted payloads and times: what
both the emulator and the OpenHaptics bridge do with a command (docs/wire-protocol.md)."""

import pytest

from omni_hil.control import safety
from omni_hil.protocol import wire
from omni_hil.protocol.device_side import SENT_RING, DeviceSide, Reading

PERIOD = 10_000_000
WATCHDOG = 3 * PERIOD


class Arm:
    """A fake hardware: a fixed reading, a clamp, and every torque it was given."""

    def __init__(self, clamp=0.2, faults=0):
        self.clamp, self.faults, self.applied = clamp, faults, []

    def read(self):
        return Reading(0, (1, 2, 3), 0, self.faults)

    def apply_torque(self, t):
        out = tuple(max(-self.clamp, min(self.clamp, v)) for v in t)
        self.applied.append(out)
        return out


@pytest.fixture
def side():
    return DeviceSide(wire.Codec("omni0", 15000), WATCHDOG)


def cmd(side, seq, torque=(0.1, -0.1, 0.05), enable=True):
    return side.codec.encode_command(seq, 0, safety.Command(torque, enable))


def publish(side, seq, t_ns):
    return side.codec.decode_state(side.state(seq, Reading(t_ns, (0, 0, 0), 0, 0), t_ns))


def test_before_any_command_the_state_says_none_and_the_watchdog_holds(side):
    arm = Arm()
    assert side.tick(arm, 0) == (0.0, 0.0, 0.0)
    m = publish(side, 0, 0)
    assert m.applied_cmd_seq == wire.NO_SEQ and m.applied_cmd_latency_ns == -1
    assert m.flags == wire.FLAG_WATCHDOG


def test_a_fresh_enabled_command_is_applied_with_its_latency(side):
    publish(side, 7, 1_000)
    assert side.on_command(cmd(side, 7), 301_000) is not None
    assert side.tick(Arm(), 2_000_000) == (0.1, -0.1, 0.05)
    m = publish(side, 8, PERIOD)
    assert m.flags == wire.FLAG_TORQUE_ON
    assert m.applied_cmd_seq == 7 and m.applied_cmd_latency_ns == 300_000


def test_a_fresh_command_with_enable_off_is_zero_without_watchdog(side):
    publish(side, 0, 0)
    side.on_command(cmd(side, 0, enable=False), 100)
    assert side.tick(Arm(), PERIOD) == (0.0, 0.0, 0.0)
    m = publish(side, 1, PERIOD)
    assert m.flags == 0 and m.applied_cmd_seq == 0


def test_the_watchdog_judges_the_age_of_the_answered_state_not_the_arrival(side):
    publish(side, 0, 0)
    side.on_command(cmd(side, 0), WATCHDOG + 5)          # arrives late, is accepted
    assert side.tick(Arm(), WATCHDOG) != (0.0, 0.0, 0.0)  # exactly at the watchdog: still fresh
    assert side.tick(Arm(), WATCHDOG + 1) == (0.0, 0.0, 0.0)
    assert side.flags & wire.FLAG_WATCHDOG and not side.flags & wire.FLAG_TORQUE_ON
    assert side.watchdog_ticks == 1


def test_newest_means_the_highest_answered_seq(side):
    publish(side, 0, 0)
    publish(side, 1, PERIOD)
    side.on_command(cmd(side, 1, (0.01, 0.0, 0.0)), PERIOD + 10)
    assert side.on_command(cmd(side, 0, (0.09, 0.0, 0.0)), PERIOD + 20) is None   # reordered: older
    assert side.tick(Arm(), PERIOD + 30) == (0.01, 0.0, 0.0)
    assert side.late_commands == 1


def test_a_command_after_the_next_state_is_late_once(side):
    publish(side, 0, 0)
    publish(side, 1, PERIOD)
    side.on_command(cmd(side, 0), PERIOD + 10)
    for k in range(3):
        side.tick(Arm(), PERIOD + 20 + k)
    assert side.late_commands == 1


def test_a_command_for_an_unsent_or_forgotten_state_is_rejected(side):
    publish(side, 0, 0)
    assert side.on_command(cmd(side, 5), 10) is None
    for s in range(1, SENT_RING + 1):
        publish(side, s, s)
    assert side.on_command(cmd(side, 0), SENT_RING + 1) is None    # overwritten in the ring
    assert side.rejected_commands == 2 and side.newest is None


@pytest.mark.parametrize("payload", [b"", b"OMNI" + bytes(68), bytes(72)])
def test_malformed_commands_are_rejected_and_counted(side, payload):
    publish(side, 0, 0)
    assert side.on_command(payload, 1) is None
    assert publish(side, 1, 1).rejected_commands == 1


def test_a_device_fault_forces_zero_and_the_clamp_shows(side):
    publish(side, 0, 0)
    side.on_command(cmd(side, 0, (0.5, 0.0, 0.0)), 10)
    arm = Arm(clamp=0.2)
    assert side.tick(arm, 20) == (0.2, 0.0, 0.0)
    assert side.flags & wire.FLAG_CLAMPED and side.flags & wire.FLAG_TORQUE_ON
    side.note_faults(wire.FAULT_COMM)
    assert side.tick(arm, 30) == (0.0, 0.0, 0.0)
    assert not side.flags & (wire.FLAG_TORQUE_ON | wire.FLAG_CLAMPED)


def test_a_fault_is_latched_until_a_disabled_command(side):
    publish(side, 0, 0)
    side.on_command(cmd(side, 0), 10)
    side.note_faults(wire.FAULT_MAX_FORCE)
    assert publish(side, 1, PERIOD).faults == wire.FAULT_MAX_FORCE
    side.on_command(cmd(side, 1), PERIOD + 10)                 # still enabled: still latched
    assert side.tick(Arm(), PERIOD + 20) == (0.0, 0.0, 0.0)
    assert publish(side, 2, 2 * PERIOD).faults == wire.FAULT_MAX_FORCE
    side.on_command(cmd(side, 2, enable=False), 2 * PERIOD + 10)
    assert publish(side, 3, 3 * PERIOD).faults == 0
    side.on_command(cmd(side, 3), 3 * PERIOD + 10)
    assert side.tick(Arm(), 3 * PERIOD + 20) == (0.1, -0.1, 0.05)


def test_a_condition_the_reading_reports_stays_in_every_state(side):
    publish(side, 0, 0)
    side.on_command(cmd(side, 0, enable=False), 10)
    calib = Reading(PERIOD, (0, 0, 0), 0, wire.FAULT_CALIBRATION)
    assert side.codec.decode_state(side.state(1, calib, PERIOD)).faults == wire.FAULT_CALIBRATION
