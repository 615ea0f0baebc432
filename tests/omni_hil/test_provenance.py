"""Provenance (omni_hil.provenance): the version, the checkout's commit and the effective
config's hash, the same in every writer: sim's and the daemon's summary.json and each
MCAP file's metadata."""

import hashlib
import json
import re

import pytest
import yaml

from omni_hil import __version__, provenance
from omni_hil.daemon import report
from omni_hil.daemon.core import DaemonCore
from omni_hil.recording.recorder import metadata
from omni_hil.tools import sim
from tests.support import REPO

IN_A_CHECKOUT = (REPO / ".git").exists()


def test_the_config_hash_is_sha256_of_its_canonical_json(cfg, cfg_with):
    canonical = json.dumps(cfg.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    assert provenance.config_sha256(cfg) == hashlib.sha256(canonical.encode()).hexdigest()
    assert provenance.config_sha256(cfg_with(loop__rate_hz=100.0)) == provenance.config_sha256(cfg)
    assert provenance.config_sha256(cfg_with(loop__rate_hz=1000.0)) != provenance.config_sha256(cfg)


def test_the_fields_and_the_commit_of_a_checkout(cfg):
    p = provenance.provenance(cfg)
    assert p["version"] == __version__ and p["config_sha256"] == provenance.config_sha256(cfg)
    if IN_A_CHECKOUT:
        assert list(p) == ["version", "git_commit", "config_sha256"]
        assert re.fullmatch(r"[0-9a-f]{40}", p["git_commit"])
    else:
        assert list(p) == ["version", "config_sha256"]
    assert all(isinstance(v, str) for v in p.values())     # MCAP metadata holds strings only


def test_no_checkout_no_commit_and_no_git_asked(tmp_path):
    """Not a checkout's top (an installed package's parent: site-packages): no git process
    (this test is not marked process, so starting one would fail it)."""
    assert provenance.commit_of(None) is None
    assert provenance.commit_of(tmp_path) is None
    (tmp_path / "sub").mkdir()
    assert provenance.commit_of(tmp_path / "sub") is None


@pytest.mark.process
def test_a_broken_checkout_or_no_git_is_no_commit_never_an_error(tmp_path, monkeypatch):
    if IN_A_CHECKOUT:     # (HEAD may have moved since git_commit() was asked: the format only)
        assert re.fullmatch(r"[0-9a-f]{40}", provenance.commit_of(REPO) or "")
    (tmp_path / ".git").mkdir()                      # not a repository: git fails
    assert provenance.commit_of(tmp_path) is None
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))   # no git at all
    assert provenance.commit_of(REPO) is None


def test_sims_summary_carries_it(cfg):
    s = sim.run(cfg, 0.1)
    assert s["provenance"] == provenance.provenance(cfg)
    json.dumps(s["provenance"], allow_nan=False)


def test_the_daemons_summary_carries_it(cfg):
    core = DaemonCore(cfg)
    assert report.summary(core, 0, None, None)["provenance"] == provenance.provenance(cfg)


def test_each_mcap_files_metadata_carries_it_and_the_hash_is_of_the_recorded_config(cfg_with):
    c = cfg_with(loop__rate_hz=500.0)
    md = metadata(c, "sim", 2)
    assert md["omni_hil.provenance"] == provenance.provenance(c)
    assert {"omni_hil.config", "omni_hil.software", "omni_hil.run"} <= set(md)     # kept as they were
    recorded = yaml.safe_load(md["omni_hil.config"]["yaml"])
    assert provenance.config_sha256_of(recorded) == md["omni_hil.provenance"]["config_sha256"]


def test_a_logs_provenance_reads_back_with_its_info(cfg, tmp_path):
    """read_info reads every metadata record before the data, the provenance among them."""
    from omni_hil.recording import logs
    from omni_hil.recording.recorder import Recorder
    from omni_hil.tools import sim

    rec = Recorder(cfg, tmp_path, "sim", "sim")
    sim.run(cfg, 0.1, recorder=rec)
    rec.close()
    (path,) = tmp_path.glob("*.mcap")
    info = logs.read_info(path)
    assert info.provenance == provenance.provenance(cfg) and info.provenance["config_sha256"]
