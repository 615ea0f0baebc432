"""Rehearsing omni-bridge without a unit, as docs/real-omni.md ("Rehearse without a unit")
tells a lab: the fake HD library built with ``python -m omni_bridge.fakelib build``, no
control file, its settings from the environment, its scripted hand moving the stylus, so
that ``--check-pose`` shows a moving pose and ``--fit-joint-map`` fits the fake's map."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import yaml

from omni_bridge.fakelib import SETTINGS, SOURCE
from tests.support import REPO
from tests.support.cli import env

pytestmark = pytest.mark.process

# the unit the fake plays: not the bridge's default map, a relative elbow, a frame offset
TRUE_SIGN, TRUE_OFFSET_RAD, TRUE_ELBOW, FRAME_OFFSET_MM = (1, -1, 1), (0.1, -0.2, 0.3), "relative", (5.0, -3.0, 12.0)
FAST_HAND_PERIOD_S = (1.7, 1.1, 0.7)      # the default's tenth: every joint through its sweep in a few seconds


def _csv(v) -> str:
    return ",".join(f"{x:g}" for x in v)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(the library's path, what the build printed), built by the documented command."""
    out = tmp_path_factory.mktemp("rehearse") / "fake"
    res = subprocess.run([sys.executable, "-m", "omni_bridge.fakelib", "build", "--out", str(out)], cwd=REPO,
                         env=env(), capture_output=True, text=True, timeout=120)
    if res.returncode == 1 and "cannot build" in res.stderr:
        pytest.skip(res.stderr.strip())
    assert res.returncode == 0, res.stderr
    lib = out / "libHD.so"
    return lib, res.stdout


def _bridge(lib, *args: str, **fake_env: str) -> subprocess.CompletedProcess:
    """omni-bridge on the default config and the fake, with no FAKEHD_CONTROL: a lab's shell."""
    e = {k: v for k, v in env().items() if not k.startswith("FAKEHD_")}
    return subprocess.run([sys.executable, "-m", "omni_bridge.cli", "--set", f"bridge.library={lib}", *args],
                          cwd=REPO, env={**e, **fake_env}, capture_output=True, text=True, timeout=60)


def test_the_build_says_what_to_set_and_every_setting_the_fake_reads_is_documented(built):
    lib, text = built
    assert text.splitlines()[0] == f"built {lib.resolve()}" and lib.is_file()
    assert "  export FAKEHD_HAND=sweep\n" in text
    assert f"omni-bridge --fit-joint-map --set bridge.library={lib.resolve()}" in text
    read = set(re.findall(r'"(FAKEHD_[A-Z_]+)"', SOURCE.read_text()))     # every name it quotes
    assert read == set(SETTINGS)
    docs = (REPO / "docs" / "real-omni.md").read_text()
    for name in read:
        assert re.search(rf"^  {name} ", text, re.M), name
        assert f"`{name}" in docs, f"{name} is not in docs/real-omni.md"


def test_check_pose_without_a_control_file_shows_the_hand_moving_the_stylus(built):
    lib, _ = built
    res = _bridge(lib, "--check-pose", "--count", "4", FAKEHD_HAND="sweep")
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("omni0: ")]
    poses = [re.search(r"hd_rad (\[[^]]*\])", ln).group(1) for ln in lines]
    assert len(poses) == 4 and len(set(poses)) == 4, res.stdout         # a new pose every line
    assert all(" diff_mm 0.0" in ln for ln in lines), res.stdout        # the fake's map is the bridge's default
    # without the hand it rests
    res = _bridge(lib, "--check-pose", "--count", "2")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("hd_rad [+0.0000, +0.0000, +0.0000]") == 2, res.stdout


def test_fit_joint_map_finds_the_map_the_fake_was_given(built, tmp_path):
    lib, _ = built
    out = tmp_path / "joint_map.yaml"
    res = _bridge(lib, "--fit-joint-map", "--duration", "3", "--out", str(out), FAKEHD_HAND="sweep",
                  FAKEHD_HAND_PERIOD_S=_csv(FAST_HAND_PERIOD_S), FAKEHD_TRUE_SIGN=_csv(TRUE_SIGN),
                  FAKEHD_TRUE_OFFSET_RAD=_csv(TRUE_OFFSET_RAD), FAKEHD_TRUE_ELBOW=TRUE_ELBOW,
                  FAKEHD_FRAME_OFFSET_MM=_csv(FRAME_OFFSET_MM))
    assert res.returncode == 0, res.stderr
    fit = yaml.safe_load(out.read_text())["joint_map"]
    assert fit["sign"] == list(TRUE_SIGN) and fit["hd_elbow"] == TRUE_ELBOW, fit
    assert fit["offset_rad"] == pytest.approx(TRUE_OFFSET_RAD, abs=1e-4), fit
    assert fit["frame_offset_mm"] == pytest.approx(FRAME_OFFSET_MM, abs=0.01), fit


@pytest.mark.parametrize("name, value, expected", [
    ("FAKEHD_HAND", "on", "sweep or off"),
    ("FAKEHD_TRUE_SIGN", "1,2,1", "three of 1 and -1"),
    ("FAKEHD_TRUE_OFFSET_RAD", "0.1,0.2", "three numbers separated by commas"),
    ("FAKEHD_HAND_PERIOD_S", "1,0,1", "three periods above 0"),
    ("FAKEHD_TRUE_ELBOW", "rel", "absolute or relative"),
    ("FAKEHD_SCHED_FIFO", "abc", "a priority 1 to 99"),     # was atoi'd: ignored in silence
    ("FAKEHD_SCHED_FIFO", "200", "a priority 1 to 99"),
])
def test_a_bad_setting_is_one_line_and_exit_2(built, name, value, expected):
    lib, _ = built
    res = _bridge(lib, "--check-pose", "--count", "1", **{name: value})
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1] == f"fakehd: {name}={value}: expected {expected}" + (
        " [s]" if name == "FAKEHD_HAND_PERIOD_S" else ""), res.stderr
    assert "Traceback" not in res.stderr and os.path.exists(lib)


def test_the_fake_says_it_is_the_fake_and_never_overwrites_another_library(built, tmp_path):
    """A fake left in bridge.library (or on the loader's path) is never taken for a unit, and
    `build --out` into the vendor's directory does not replace its libHD.so."""
    lib, _ = built
    res = _bridge(lib, "--check-pose", "--count", "1")
    assert res.returncode == 0, res.stderr
    assert "is the project's FAKE HD library (omni_bridge/fakehd.c): no device is served" in res.stderr
    vendor = tmp_path / "vendor"
    vendor.mkdir()
    (vendor / "libHD.so").write_bytes(b"\x7fELF not the fake")
    res = subprocess.run([sys.executable, "-m", "omni_bridge.fakelib", "build", "--out", str(vendor)], cwd=REPO,
                         env=env(), capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "is not this fake: refusing to overwrite it" in res.stderr, res.stderr
    assert (vendor / "libHD.so").read_bytes() == b"\x7fELF not the fake"
    # a fake built there before is rebuilt in place
    res = subprocess.run([sys.executable, "-m", "omni_bridge.fakelib", "build", "--out", str(lib.parent)], cwd=REPO,
                         env=env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
