"""The emulator keeps only its plant and pacer: the device side's decisions are the shared
module's (tests/omni_hil/test_device_side.py); here, that the emulator uses them."""

import time

from device_emulator.server import Emulator
from omni_hil.control import safety
from omni_hil.protocol import wire


def _command(emu: Emulator, answers_seq: int) -> bytes:
    return emu.dev.codec.encode_command(answers_seq, time.monotonic_ns(), safety.Command((0.1, 0.1, 0.1), True))


def test_a_fresh_command_is_applied_through_the_plant(cfg):
    emu = Emulator(cfg, "realtime")
    dev = emu.dev
    dev.publish(lambda data: None)
    emu._on_command(_command(emu, 0))
    dev.apply_and_advance(dev.side.choose(time.monotonic_ns()), 1)
    assert dev.plant.tau_nm == (0.1, 0.1, 0.1)
    assert dev.side.flags & wire.FLAG_TORQUE_ON
    assert not dev.docked          # an enabled torque takes the arm out of its inkwell


def test_the_plant_clamp_shows_in_the_flags(cfg):
    emu = Emulator(cfg, "realtime")
    dev = emu.dev
    dev.publish(lambda data: None)
    big = dev.codec.encode_command(0, 0, safety.Command((0.0, 5.0, 0.0), True))
    emu._on_command(big)
    dev.apply_and_advance(dev.side.choose(time.monotonic_ns()), 1)
    assert dev.plant.tau_nm[1] == cfg.device.torque_limit_nm[1]
    assert dev.side.flags & wire.FLAG_CLAMPED
