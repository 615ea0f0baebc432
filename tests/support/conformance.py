"""``omni-hil conformance`` against a harness's device side, run as a user runs it, and its
table read back (test_conformance.py, and the bridge's in test_bridge.py)."""

import subprocess
import sys

from . import REPO


def conformance(h) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "omni_hil.cli", "conformance", "--config", str(h.cfg_path)],
                          cwd=REPO, env=h._env(), capture_output=True, text=True, timeout=120)


def rows(res) -> dict[str, bool]:
    """Clause -> passed, from the PASS/FAIL lines."""
    out = {}
    for line in res.stdout.splitlines():
        verdict, _, rest = line.partition("  ")
        if verdict in ("PASS", "FAIL"):
            out[rest.partition(" — ")[0]] = verdict == "PASS"
    return out
