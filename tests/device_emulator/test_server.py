"""The emulator's command handling, in process (the Zenoh side is in tests/omni_hil)."""

import time

from device_emulator.server import ZERO, Emulator
from omni_hil import safety, wire


def _command(emu: Emulator, answers_seq: int) -> bytes:
    return emu.codec.encode_command(answers_seq, time.monotonic_ns(), safety.Command((0.1, 0.1, 0.1), True))


def test_a_fresh_command_is_applied(cfg):
    emu = Emulator(cfg, "realtime")
    emu.seq = 10
    emu._tx_ns[10] = time.monotonic_ns()
    emu._on_command(_command(emu, 10))
    assert emu._choose_torque(time.monotonic_ns()) == (0.1, 0.1, 0.1)
    assert emu.flags & wire.FLAG_TORQUE_ON


def test_a_command_arriving_now_for_an_old_state_is_not_applied(cfg):
    """Queued while this process or the link stalled: it arrives now, but it answers a
    state sent longer ago than the watchdog, so the torque is zero."""
    emu = Emulator(cfg, "realtime")
    emu.seq = 10
    emu._tx_ns[5] = time.monotonic_ns() - round(1.5 * emu.watchdog_ns)
    emu._on_command(_command(emu, 5))
    assert emu._latest is not None                        # accepted: it answers a state of ours
    assert emu._choose_torque(time.monotonic_ns()) == ZERO
    assert emu.flags & wire.FLAG_WATCHDOG and not emu.flags & wire.FLAG_TORQUE_ON
