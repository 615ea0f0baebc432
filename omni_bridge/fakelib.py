"""The fake OpenHaptics library of the tests (tests/omni_bridge/fakehd.c), built on
demand: for the test fixtures and for ``omni-hil bench``, which measures the bridge on it
and never on a real device (a bench must not move an arm). Source checkouts only."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "tests" / "omni_bridge" / "fakehd.c"


def build(out_dir: Path) -> Path | str:
    """Compile the fake into out_dir/libHD.so; returns its path, or why it cannot be built."""
    if not SOURCE.is_file():
        return f"no {SOURCE} (not a source checkout)"
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return "no C compiler (cc) on this machine"
    out = out_dir / "libHD.so"
    res = subprocess.run([cc, "-shared", "-fPIC", "-pthread", "-O2", "-Wall", "-Werror", "-o", str(out), str(SOURCE),
                          "-lm"], capture_output=True, text=True)
    if res.returncode != 0:
        return f"cc failed: {res.stderr.strip()[:500]}"
    return out
