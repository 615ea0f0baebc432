"""A lab installs it with pip: the wheel built from this source tree, installed (not
editable) into a fresh virtual environment, works with no source tree in sight.

The wheel is built offline from a copy of the tree (``pip wheel --no-build-isolation``
with the project venv's setuptools; the C servo tick is compiled). The new venv has
none of the dependencies: a .pth file makes the project venv's site-packages visible, so
nothing is downloaded; omni_hil itself comes from the new venv (checked). The commands
run with their working directory in a temporary directory."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from omni_hil import __version__, provenance
from omni_hil.config import load_config
from tests.support import CONFIGS, REPO

pytestmark = pytest.mark.process

# What a build of the tree does not need (and a clean clone does not have)
NOT_SOURCES = shutil.ignore_patterns(".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__",
                                     ".pytest_cache", "*.so", "*.mcap")


def _run(argv: list, cwd: Path, env: dict | None = None, timeout: float = 300.0) -> subprocess.CompletedProcess:
    res = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{argv}: exit {res.returncode}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """{"venv", "bin", "run" (the working directory), "env", "wheel"}: the wheel installed."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=NOT_SOURCES, symlinks=True)
    quiet = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-index", "--no-deps", "--no-build-isolation",
          "-w", tmp / "dist", src], tmp, quiet, timeout=600.0)
    wheel, = (tmp / "dist").glob("omni_hil-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp)
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--quiet", "--no-index", "--no-deps", wheel], tmp, quiet)
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp).stdout.strip())
    deps = sorted({sysconfig.get_paths()[k] for k in ("purelib", "platlib")})    # the project venv's
    (site / "project-deps.pth").write_text("".join(f"{d}\n" for d in deps))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    run = tmp / "run"
    run.mkdir()
    return {"venv": venv, "bin": venv / "bin", "run": run, "env": env, "wheel": wheel}


def cmd(installed: dict, *argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return _run([installed["bin"] / argv[0], *argv[1:]], installed["run"], installed["env"], timeout)


def test_the_wheel_is_named_by_the_one_version(installed):
    assert installed["wheel"].name.startswith(f"omni_hil-{__version__}-")


def test_the_packages_come_from_the_new_venv_not_a_source_tree(installed):
    res = cmd(installed, "python", "-c",
              "import json, sys, omni_hil, device_emulator, omni_bridge, omni_bridge.servo as s\n"
              "from omni_hil.provenance import source_root\n"
              "from omni_hil.config import default_config_dir\n"
              "print(json.dumps({'files': [m.__file__ for m in (omni_hil, device_emulator, omni_bridge)],\n"
              "  'servo': str(s.library_path()), 'loaded': bool(s.load()), 'root': source_root() and str(source_root()),\n"
              "  'configs': str(default_config_dir()), 'path': sys.path}))")
    got = json.loads(res.stdout)
    venv = installed["venv"].resolve()
    for f in got["files"] + [got["servo"], got["configs"]]:
        assert Path(f).resolve().is_relative_to(venv), f
    assert got["root"] is None
    assert not any(Path(p).resolve() == REPO for p in got["path"] if p)
    shipped = Path(got["configs"])
    for c in CONFIGS.glob("*.yaml"):             # every config shipped in the package, unchanged
        assert (shipped / c.name).read_bytes() == c.read_bytes()


def test_the_units_and_the_config_templates_go_under_share(installed):
    share = installed["venv"] / "share" / "omni-hil"
    assert sorted(p.name for p in (share / "systemd").iterdir()) == sorted(p.name for p in CONFIGS.glob("*.service"))
    assert sorted(p.name for p in (share / "configs").iterdir()) == sorted(p.name for p in CONFIGS.glob("*.yaml"))


def test_version(installed):
    for prog in ("omni-hil", "omni-emulator", "omni-bridge"):
        assert cmd(installed, prog, "--version").stdout.strip() == f"{prog} {__version__}"


def test_sim_writes_its_summary_with_provenance_and_no_commit(installed):
    out = installed["run"] / "sim"
    res = cmd(installed, "omni-hil", "sim", "--duration", "2", "--out", str(out))
    assert "2 s simulated" in res.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["cycles"] == 200 and not s["faults"]
    # installed: no commit; the config the wheel ships is the tree's default
    assert s["provenance"] == {"version": __version__,
                               "config_sha256": provenance.config_sha256(load_config(CONFIGS / "default.yaml"))}
    assert (out / "sim.mcap").is_file()


def test_check_config_by_name_and_a_users_file_extending_a_shipped_one(installed):
    res = cmd(installed, "omni-hil", "check-config", "--config", "real-omni")
    assert "emulator: null" in res.stdout
    etc = installed["run"] / "etc" / "omni-hil"
    etc.mkdir(parents=True)
    (etc / "omni0.yaml").write_text("extends: real-omni.yaml\nloop: {rate_hz: 250}\n")
    res = cmd(installed, "omni-hil", "check-config", "--config", str(etc / "omni0.yaml"))
    assert "rate_hz: 250" in res.stdout and "emulator: null" in res.stdout


def test_the_device_sides_run(installed):
    assert "tip x" in cmd(installed, "omni-emulator", "--print-model").stdout
    assert "--check-pose" in cmd(installed, "omni-bridge", "--help").stdout


@pytest.mark.slow     # the plugin beside the installed wheel, then sim and a demo: 7-8 s
def test_the_example_law_plugin_installs_beside_the_wheel_and_runs_sim_and_demo(installed, tmp_path):
    """examples/law_plugin, from its folder, into the same fresh venv: a third party's law,
    found by its entry point, runs in sim and in the two-process demo; summary.json names it."""
    plugin = tmp_path / "law_plugin"
    shutil.copytree(REPO / "examples" / "law_plugin", plugin, ignore=NOT_SOURCES)
    quiet = dict(installed["env"], PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    _run([sys.executable, "-m", "pip", "--python", installed["bin"] / "python", "install", "--quiet", "--no-index",
          "--no-deps", "--no-build-isolation", plugin], tmp_path, quiet)
    config = plugin / "joint_pd.yaml"
    out = installed["run"] / "plugin-sim"
    cmd(installed, "omni-hil", "sim", "--duration", "3", "--config", str(config), "--out", str(out))
    assert json.loads((out / "summary.json").read_text())["law"] == "joint_pd"
    demo = installed["run"] / "plugin-demo"
    cmd(installed, "omni-hil", "demo", "--duration", "4", "--config", str(config), "--out", str(demo), timeout=180.0)
    s = json.loads((demo / "summary.json").read_text())
    assert s["law"] == "joint_pd" and s["cycles"] > 0
