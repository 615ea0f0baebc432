"""Where a run's code and config came from, for what it writes (summary.json, the MCAP
metadata): the version, the git commit when the code runs from a checkout, and a hash of
the effective config. Bottom layer: it knows a config only by its ``model_dump``.

``source_root()`` is the checkout the code runs from, or None when it is installed (a
wheel, in site-packages); the config loader looks for configs/ there first."""

from __future__ import annotations

import functools
import hashlib
import json
import re
import subprocess
from pathlib import Path
from typing import Any

from omni_hil import __version__

ROOT = Path(__file__).resolve().parent.parent    # the directory holding the package
GIT_TIMEOUT_S = 2.0
_COMMIT = re.compile(r"[0-9a-f]{40}([0-9a-f]{24})?")   # sha-1, or sha-256 object names


def source_root() -> Path | None:
    """The source tree this code runs from (a checkout, or an editable install of one):
    the package's parent holds pyproject.toml and configs/. None when installed."""
    if (ROOT / "pyproject.toml").is_file() and (ROOT / "configs").is_dir():
        return ROOT
    return None


def commit_of(root: Path | None) -> str | None:
    """``git rev-parse HEAD`` in root, if root is a git checkout's top (``.git`` there, a
    directory or a worktree's file); None if it is not, or git is missing, slow, or fails."""
    if root is None or not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, stdin=subprocess.DEVNULL,
                             capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and _COMMIT.fullmatch(commit) else None


@functools.cache
def git_commit() -> str | None:
    """The commit of the checkout this code runs from; None when installed. Asked once
    per process (the answer is kept)."""
    return commit_of(source_root())


def config_sha256(cfg: Any) -> str:
    """sha256 of the effective config: its ``model_dump(mode="json")`` as canonical JSON
    (sorted keys, no spaces, UTF-8). The YAML a log records loads back to the same data,
    so ``config_sha256_of(yaml.safe_load(...))`` gives the same hash."""
    return config_sha256_of(cfg.model_dump(mode="json"))


def config_sha256_of(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def provenance(cfg: Any) -> dict[str, str]:
    """{"version", "git_commit" (from a checkout only), "config_sha256"}: every value a string."""
    out = {"version": __version__}
    commit = git_commit()
    if commit is not None:
        out["git_commit"] = commit
    out["config_sha256"] = config_sha256(cfg)
    return out
