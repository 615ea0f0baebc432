"""The console entries as a user runs them: real processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from . import REPO


def env(extra: dict | None = None) -> dict:
    """This environment, with the repository first on PYTHONPATH (and ``extra``)."""
    e = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    e.update(extra or {})
    return e


def run_cli(module: str, *args: str, cwd: Path | None = None, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run `python -m module args` as a real process."""
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd or REPO, env=env(),
                          capture_output=True, text=True, timeout=timeout)
