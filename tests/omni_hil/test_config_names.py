"""--config by name and ``extends`` beyond the file's directory: a bare name is a shipped
config (configs/ in a checkout, omni_hil/configs in a wheel), a path stays a path, and a
user's file elsewhere (/etc/omni-hil) extends a shipped config by its file name."""

import shutil

import pytest

from omni_hil.config import ConfigError, config_names, default_config_dir, load_config
from omni_hil.config import loading
from tests.support import CONFIGS, REPO


def test_a_checkout_reads_its_own_configs():
    assert default_config_dir() == CONFIGS
    assert set(config_names()) >= {"default", "real-omni", "paper", "1khz", "secure"}


def test_a_bare_name_is_the_shipped_config_of_that_name():
    assert load_config("default") == load_config(CONFIGS / "default.yaml")
    assert load_config("real-omni") == load_config(CONFIGS / "real-omni.yaml")
    assert load_config("1khz", {"loop.rate_hz": 500}).loop.rate_hz == 500


def test_an_unknown_name_is_refused_listing_the_shipped_ones():
    with pytest.raises(ConfigError, match=r"no-such: no shipped config of that name \(shipped: 1khz, .*default.*real-omni"):
        load_config("no-such")


@pytest.mark.parametrize("given", ["default.yaml", "./default", "sub/default"])
def test_a_path_stays_a_path(given, tmp_path, monkeypatch):
    """A suffix or a separator makes it a file, relative to the working directory."""
    (tmp_path / "sub").mkdir()
    for name in ("default.yaml", "default", "sub/default"):
        (tmp_path / name).write_text("extends: real-omni.yaml\nloop: {rate_hz: 250}\n")
    monkeypatch.chdir(tmp_path)
    assert load_config(given).loop.rate_hz == 250


def test_a_missing_path_is_not_taken_for_a_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="default.yaml: cannot read"):
        load_config("default.yaml")


def test_a_file_elsewhere_extends_a_shipped_config_by_its_file_name(tmp_path):
    etc = tmp_path / "etc" / "omni-hil"
    etc.mkdir(parents=True)
    (etc / "omni0.yaml").write_text("extends: real-omni.yaml\nloop: {rate_hz: 250}\n")
    (etc / "omni1.yaml").write_text("extends: default\nloop: {rate_hz: 200}\n")      # the name alone too
    cfg = load_config(etc / "omni0.yaml")
    assert cfg.loop.rate_hz == 250 and cfg.emulator is None     # real-omni's: no emulator section
    assert cfg.controller == load_config("real-omni").controller
    assert load_config(etc / "omni1.yaml").loop.rate_hz == 200


def test_extends_looks_beside_the_file_first(tmp_path):
    (tmp_path / "default.yaml").write_text("extends: real-omni.yaml\nloop: {rate_hz: 500}\n")
    (tmp_path / "lab.yaml").write_text("extends: default.yaml\n")
    assert load_config(tmp_path / "lab.yaml").loop.rate_hz == 500


def test_extends_of_a_path_or_of_nothing_shipped_names_the_file_it_missed(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: nothing.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: sub/default.yaml\n")
    with pytest.raises(ConfigError, match=f"{tmp_path / 'nothing.yaml'}: cannot read"):
        load_config(tmp_path / "a.yaml")
    with pytest.raises(ConfigError, match=f"{tmp_path / 'sub' / 'default.yaml'}: cannot read"):
        load_config(tmp_path / "b.yaml")


def test_installed_the_configs_come_from_the_package(tmp_path, monkeypatch):
    """No source tree (a wheel in site-packages): names, the default and ``extends`` all
    read omni_hil/configs, here a copy whose default differs."""
    shipped = tmp_path / "site-packages" / "omni_hil" / "configs"
    shutil.copytree(CONFIGS, shipped, ignore=shutil.ignore_patterns("*.service"))
    text = (shipped / "default.yaml").read_text()
    (shipped / "default.yaml").write_text(text.replace("rate_hz: 100", "rate_hz: 200", 1))
    monkeypatch.setattr(loading, "source_root", lambda: None)
    monkeypatch.setattr(loading, "SHIPPED_DIR", shipped)
    user = tmp_path / "etc" / "lab.yaml"
    user.parent.mkdir()
    user.write_text("extends: 1khz.yaml\n")
    assert default_config_dir() == shipped and config_names() == sorted(p.stem for p in CONFIGS.glob("*.yaml"))
    assert load_config(None).loop.rate_hz == 200 == load_config("default").loop.rate_hz
    assert load_config("1khz").loop.rate_hz == 1000 == load_config(user).loop.rate_hz
    assert load_config(user).device == load_config("1khz").device


def test_the_source_tree_is_the_repository():
    from omni_hil.provenance import source_root

    assert source_root() == REPO
