"""The fake OpenHaptics HD library (fakehd.c, shipped beside this module), built on demand:
for the tests, for ``omni-hil bench``, which measures the bridge on it and never on a real
device (a bench must not move an arm), and for a lab that rehearses omni-bridge before its
unit arrives (docs/real-omni.md, "Rehearse without a unit").

``python -m omni_bridge.fakelib build --out DIR`` builds DIR/libHD.so and prints its path,
the settings it reads from the environment and the commands to try on it (exit 0), or why
it cannot be built (exit 1). ``python -m omni_bridge.fakelib DIR`` (what the bench runs, as
a process of its own, so omni_hil never imports this package) builds it and prints only its
path."""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "fakehd.c"

# what the fake reads from the environment when it first attaches (fakehd.c's header
# comment), every one optional; each applies to every device
SETTINGS = {
    "FAKEHD_HAND": "sweep: a scripted hand moves the stylus through a slow sweep while force output is off "
                   "(it lets go when force output goes on); off (the default): the arm rests",
    "FAKEHD_HAND_CENTER_RAD": "the sweep's centre per joint, paper frame (default 0,0.45,0.15) [rad]",
    "FAKEHD_HAND_AMPLITUDE_RAD": "its amplitude per joint (default 0.7,0.4,0.35) [rad]",
    "FAKEHD_HAND_PERIOD_S": "its period per joint (default 17,11,7) [s]",
    "FAKEHD_TRUE_SIGN": "the unit's true joint map, θ = S·A·q + o: S (default 1,1,1, the bridge's default)",
    "FAKEHD_TRUE_OFFSET_RAD": "its o (default 0,0,0) [rad]",
    "FAKEHD_TRUE_ELBOW": "its A: absolute (the default) or relative",
    "FAKEHD_FRAME_OFFSET_MM": "added to the device's tip position, HD_CURRENT_POSITION (default 0,0,0) [mm]",
    "FAKEHD_CONTROL": "a file the fake shares its whole state in (struct fake_control; the tests map it); "
                      "unset: its state lives in the process only",
    "FAKEHD_SCHED_FIFO": "its servo thread at SCHED_FIFO priority N, as a library that raises its own would (the bench)",
}


def build(out_dir: Path) -> Path | str:
    """Compile the fake into out_dir/libHD.so (out_dir made if need be); returns its path, or
    why it cannot be built."""
    if not SOURCE.is_file():
        return f"no {SOURCE} (an install without the fake's source)"
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return "no C compiler (cc) on this machine"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot make {out_dir}: {exc.strerror or exc}"
    out = out_dir / "libHD.so"
    if out.exists() and b"fakehd_control_size" not in out.read_bytes():
        return f"{out} exists and is not this fake: refusing to overwrite it (the vendor's library?); choose another --out"
    res = subprocess.run([cc, "-shared", "-fPIC", "-pthread", "-O2", "-Wall", "-Werror", "-o", str(out), str(SOURCE),
                          "-lm"], capture_output=True, text=True)
    if res.returncode != 0:
        return f"cc failed: {res.stderr.strip()[:500]}"
    return out


def howto(lib: Path) -> str:
    """What ``build`` prints after the path: the settings to export and the commands."""
    lib_arg = shlex.quote(f"bridge.library={lib}")
    width = max(map(len, SETTINGS))
    return "\n".join([
        "Rehearse omni-bridge on it (docs/real-omni.md, \"Rehearse without a unit\"): a scripted hand moves",
        "the stylus while force output is off. In a shell:",
        "  export FAKEHD_HAND=sweep",
        f"  omni-bridge --check-pose --set {lib_arg} --count 20",
        f"  omni-bridge --fit-joint-map --set {lib_arg} --duration 60",
        "Settings it reads from the environment (all optional; three values: comma-separated):",
        *(f"  {name:<{width}}  {what}" for name, what in SETTINGS.items()),
    ])


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] != ["build"]:                   # the bench's form: DIR, and only the path printed
        if len(args) != 1 or args[0].startswith("-"):
            print("usage: python -m omni_bridge.fakelib build --out DIR  (or: python -m omni_bridge.fakelib DIR)",
                  file=sys.stderr)
            return 2
        out = build(Path(args[0]))
        print(out)
        return 0 if isinstance(out, Path) else 1
    p = argparse.ArgumentParser(prog="python -m omni_bridge.fakelib build",
                                description="build the fake OpenHaptics HD library, to rehearse omni-bridge without a unit")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="where to write libHD.so")
    ns = p.parse_args(args[1:])
    out = build(ns.out)
    if isinstance(out, str):
        print(f"python -m omni_bridge.fakelib: cannot build the fake HD library: {out}", file=sys.stderr)
        return 1
    print(f"built {out.resolve()}")
    print(howto(out.resolve()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
