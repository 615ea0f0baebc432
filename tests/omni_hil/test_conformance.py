"""omni-hil conformance against real device-side processes: the emulator passes every
clause, and a device side that breaks one fails that clause and exits 1. (The bridge on
the fake HD library: tests/omni_bridge/test_bridge.py.)"""

import subprocess
import sys

import pytest

from tests.support import REPO
from tests.support.conformance import conformance, rows

pytestmark = pytest.mark.process


def test_the_emulator_passes_every_clause(loop):
    h = loop(device__watchdog_periods=3.0)
    h.start_emulator()
    res = conformance(h)
    r = rows(res)
    assert res.returncode == 0, res.stdout + res.stderr
    assert len(r) >= 15 and all(r.values()), res.stdout


@pytest.mark.parametrize("flaw, clause", [
    ("no_watchdog", "watchdog, ENABLE on: no command for watchdog_periods -> WATCHDOG, no TORQUE_ON"),
    ("last_arrival_wins", "newest = highest answered seq: an older command arriving later is not applied"),
])
def test_a_broken_device_side_fails_its_clause(loop, flaw, clause):
    h = loop()
    log = open(h.tmp / "broken.log", "w")
    h.procs.append(subprocess.Popen([sys.executable, "-m", "tests.support.broken_device", flaw, "--config",
                                     str(h.cfg_path)], cwd=REPO, env=h._env(), stdout=log, stderr=subprocess.STDOUT))
    res = conformance(h)
    r = rows(res)
    assert res.returncode == 1, res.stdout + res.stderr
    assert r[clause] is False, res.stdout
    assert sum(not ok for ok in r.values()) <= 2, res.stdout     # the flaw, not everything
