"""A deliberately broken device side, for the conformance test: the emulator with one
clause of the contract broken. ``python -m tests.support.broken_device FLAW --config C``."""

import sys

from device_emulator import cli
from omni_hil.protocol import device_side

FLAWS = {
    # applies the newest command however old the state it answers: no watchdog
    "no_watchdog": lambda: setattr(device_side.DeviceSide, "choose", _no_watchdog),
    # the last command to arrive wins, even one answering an older state
    "last_arrival_wins": lambda: setattr(device_side.DeviceSide, "on_command", _last_wins(device_side.DeviceSide.on_command)),
}


def _no_watchdog(self, now_ns):
    n = self.newest
    if n is None or not n.msg.enable:
        self.flags = self._base_flags
        return device_side.ZERO3
    self.flags = self._base_flags | device_side.wire.FLAG_TORQUE_ON
    return n.msg.torque_nm


def _last_wins(original):
    def on_command(self, payload, rx_ns):
        self.newest = None          # so that nothing is ever "older than the newest"
        return original(self, payload, rx_ns)
    return on_command


if __name__ == "__main__":
    FLAWS[sys.argv[1]]()
    sys.exit(cli.main(sys.argv[2:]))
