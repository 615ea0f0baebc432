"""What keeps the ``process`` marker honest. A test is ``process`` when it starts a real
process or opens a real Zenoh session; tests/conftest.py's autouse fixture refuses both to
every other test, so a test that does either without the mark fails, and says why, and
``pytest -m "not process"`` (``make test-fast``) runs nothing that does.

A session- or module-scoped fixture that starts processes (the fake HD library's build
with cc, a module's sim log) is set up before the guard, a function-scoped fixture: such
fixtures are declared with ``@process_fixture``, and an unmarked test that asks for one
fails at once."""

from __future__ import annotations

import atexit
import os
import platform
import shutil
import subprocess
import sys
import tempfile

# A new machine, every run: matplotlib's config and font cache go in a directory of this
# run's own, so no test leans on a cache an earlier run (or the user) left behind. The
# processes the tests start inherit it. matplotlib builds its font cache the first time it
# draws, with `fc-list`: build it now, before any guard refuses that process (on a machine
# that had no cache, 4 in-process tests failed so the first time; issue 26).
# Nothing of the user's shell decides a test: the fake HD library's settings (a rehearsal's
# `export FAKEHD_HAND=sweep`, docs/real-omni.md) and rich's terminal overrides (FORCE_COLOR,
# TTY_INTERACTIVE make a pipe a terminal) are dropped, for the tests and the processes they start.
for _name in [k for k in os.environ if k.startswith("FAKEHD_") or k in ("FORCE_COLOR", "TTY_INTERACTIVE")]:
    del os.environ[_name]
assert "matplotlib" not in sys.modules, "tests/support/guard.py must set MPLCONFIGDIR before matplotlib is imported"
os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="omni-hil-tests-mpl-")
atexit.register(shutil.rmtree, os.environ["MPLCONFIGDIR"], True)
import matplotlib.font_manager  # noqa: E402  (after MPLCONFIGDIR, on purpose)

import zenoh  # noqa: E402

from omni_hil import provenance  # noqa: E402

# The standard library's own: platform.platform() (the recorder's metadata) reads the
# processor with `uname -p` once per interpreter and keeps it. Read it now, before any
# guard, so that an in-process recording is not taken for a test that starts a process.
platform.uname().processor
# The same for the checkout's commit (omni_hil.provenance: summary.json, the MCAP
# metadata), which `git rev-parse HEAD` gives once per interpreter.
provenance.git_commit()

MESSAGE = "this test starts a process / opens a Zenoh session: mark it process (@pytest.mark.process)"

PROCESS_FIXTURES: set[str] = set()

_Popen = subprocess.Popen


class ProcessNotMarked(RuntimeError):
    """Raised in a test without the process mark that starts a process or opens a session."""


def process_fixture(fn):
    """Declare a fixture that starts processes (apply under @pytest.fixture)."""
    PROCESS_FIXTURES.add(fn.__name__)
    return fn


class Guard:
    """Refuses subprocess.Popen (which subprocess.run and the rest go through) and
    zenoh.open while installed, and keeps what it refused: an error a test caught (or code
    under test swallowed) still fails the test at teardown."""

    def __init__(self, nodeid: str):
        self.nodeid = nodeid
        self.refused: list[str] = []

    def _refuse(self, what: str) -> ProcessNotMarked:
        self.refused.append(what)
        return ProcessNotMarked(f"{self.nodeid}: {MESSAGE} ({what})")

    def install(self, monkeypatch) -> None:
        guard = self

        class RefusedPopen(_Popen):
            def __init__(self, args, *rest, **kw):
                raise guard._refuse(f"subprocess.Popen({args!r})")

            def __del__(self):       # never started: nothing to reap
                pass

        def refused_open(*args, **kw):
            raise guard._refuse("zenoh.open")

        monkeypatch.setattr(subprocess, "Popen", RefusedPopen)
        monkeypatch.setattr(zenoh, "open", refused_open)
