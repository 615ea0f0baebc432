"""What the tests share, and only that: test modules import from here (and take fixtures
from the conftest.py files), never from each other.

- config: ``make_config(base, **dotted)``, the one config factory, and TOLERANT
- net: ``free_port()``
- factory: ``closing_factory(build)``, what a factory fixture yields from (it closes all it made)
- cli: ``run_cli``, a console entry as a real process
- harness: LoopHarness (real emulator and daemon processes), StateWatcher, start_running
- notify: NotifyListener, a stand-in for systemd's notify socket
- faults: what every injected fault must leave (zero torque, re-arm without a step, a full log)
- credentials: the router's users file and each role's password file
- conformance: ``omni-hil conformance`` run and read
- fakehd, bridge: the fake HD library's control file (ctypes) and omni-bridge on it
- broken_device: a device side with one clause broken (``python -m tests.support.broken_device``)
- guard: what keeps the ``process`` marker honest (tests/conftest.py applies it)
- laws: the example law plugin (examples/law_plugin), and a law installed in-process (install_law)
"""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"
