"""The fake OpenHaptics library (fakehd.c, shipped beside this module), built on demand:
for the tests and for ``omni-hil bench``, which measures the bridge on it and never on a
real device (a bench must not move an arm).

``python -m omni_bridge.fakelib DIR`` builds DIR/libHD.so and prints its path (exit 0),
or prints why it cannot (exit 1): the bench runs it as a process, so omni_hil never
imports this package."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "fakehd.c"


def build(out_dir: Path) -> Path | str:
    """Compile the fake into out_dir/libHD.so; returns its path, or why it cannot be built."""
    if not SOURCE.is_file():
        return f"no {SOURCE} (an install without the fake's source)"
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return "no C compiler (cc) on this machine"
    out = out_dir / "libHD.so"
    res = subprocess.run([cc, "-shared", "-fPIC", "-pthread", "-O2", "-Wall", "-Werror", "-o", str(out), str(SOURCE),
                          "-lm"], capture_output=True, text=True)
    if res.returncode != 0:
        return f"cc failed: {res.stderr.strip()[:500]}"
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m omni_bridge.fakelib DIR", file=sys.stderr)
        return 2
    out = build(Path(args[0]))
    print(out)
    return 0 if isinstance(out, Path) else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
