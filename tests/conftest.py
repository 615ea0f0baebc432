"""Shared fixtures: the default config, and running the real console scripts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from omni_hil.config import OmniConfig, load_config, with_overrides

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"


@pytest.fixture(scope="session")
def cfg() -> OmniConfig:
    return load_config(CONFIGS / "default.yaml")


@pytest.fixture
def cfg_with(cfg):
    def make(**dotted) -> OmniConfig:
        return with_overrides(cfg, {k.replace("__", "."): v for k, v in dotted.items()})
    return make


def run_cli(module: str, *args: str, cwd: Path | None = None, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run `python -m module args` as a real process."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd or REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)
