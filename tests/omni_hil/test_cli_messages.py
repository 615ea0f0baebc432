"""What the commands say to a user: where a bad config came from (the file or a --set),
"did you mean" for an unknown key."""

from __future__ import annotations

import pytest

from omni_hil.config import ConfigError, did_you_mean, field_paths, load_config, with_overrides
from tests.support import CONFIGS


def _error(capsys, main, *argv: str) -> str:
    assert main(list(argv)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _hil(argv):
    from omni_hil.cli import main

    return main(argv)


def _emulator(argv):
    from device_emulator.cli import main

    return main(argv)


def _bridge(argv):
    from omni_bridge.cli import main

    return main(argv)


@pytest.mark.parametrize("main,prog", [(_hil, "omni-hil check-config"), (_emulator, "omni-emulator"),
                                       (_bridge, "omni-bridge")])
def test_a_bad_set_is_named_as_the_source_not_the_config_file(capsys, main, prog):
    argv = (["check-config"] if main is _hil else []) + ["--set", "loop.rate_hz=-100"]
    line = _error(capsys, main, *argv)
    assert line == f"{prog}: config error: --set loop.rate_hz=-100: loop.rate_hz: Input should be greater than 0"
    assert "default.yaml" not in line


@pytest.mark.parametrize("main", [_hil, _emulator, _bridge])
def test_an_unknown_set_key_gets_a_did_you_mean(capsys, main):
    argv = (["check-config"] if main is _hil else []) + ["--set", "loop.rate_hzz=100"]
    line = _error(capsys, main, *argv)
    assert line.endswith("config error: --set loop.rate_hzz=100: loop.rate_hzz: Extra inputs are not permitted "
                         "(did you mean loop.rate_hz?)")


def test_a_set_into_a_misspelt_section_gets_a_did_you_mean(capsys):
    line = _error(capsys, _hil, "check-config", "--set", "lop.rate_hz=100")
    assert line == "omni-hil check-config: config error: --set lop.rate_hz=100: lop is not a section (did you mean loop.rate_hz?)"


def test_an_error_the_file_has_is_the_files_and_one_a_set_made_is_the_sets(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {CONFIGS / 'default.yaml'}\nloop:\n  rate_hz: -5\n")
    with pytest.raises(ConfigError) as e:
        load_config(bad, {"safety.torque_limit_nm": [0.2, -0.35, 0.2]}, {"safety.torque_limit_nm": "--set T"})
    assert str(e.value) == (f"{bad}: loop.rate_hz: Input should be greater than 0; "
                            "--set T: safety.torque_limit_nm.1: Input should be greater than 0")
    with pytest.raises(ConfigError, match=rf"^{bad}: loop.rate_hz: Input should be greater than 0$"):
        load_config(bad, {"sim.error_window_s": 5.0})


def test_a_check_across_sections_that_a_set_broke_names_the_set():
    """No field of its own: the file alone passes, so the --set is at fault."""
    with pytest.raises(ConfigError, match=r"^--set loop.rate_hz=333: <root>: emulator.physics_dt_s .* must divide"):
        load_config(None, {"loop.rate_hz": 333})


def test_a_set_of_a_moved_field_is_named_with_the_name_it_was_given(capsys):
    with pytest.raises(ConfigError, match=r"^--set emulator.watchdog_periods=-1: device.watchdog_periods: "):
        load_config(None, {"emulator.watchdog_periods": -1})
    assert "now device.watchdog_periods" in capsys.readouterr().err


def test_an_unknown_key_in_a_file_gets_a_did_you_mean_too(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {CONFIGS / 'default.yaml'}\ncontroller:\n  robust_adaptve: {{}}\n")
    with pytest.raises(ConfigError, match=r"controller.robust_adaptve: .*\(did you mean controller.robust_adaptive\?\)"):
        load_config(bad)


def test_with_overrides_keeps_its_plain_source_unless_told_the_labels(cfg):
    with pytest.raises(ConfigError, match=r"^<overrides>: loop.rate_hz: "):
        with_overrides(cfg, {"loop.rate_hz": -1})
    with pytest.raises(ConfigError, match=r"^--plant-set loop.rate_hz=-1: loop.rate_hz: "):
        with_overrides(cfg, {"loop.rate_hz": -1}, {"loop.rate_hz": "--plant-set loop.rate_hz=-1"})


@pytest.mark.parametrize("typed,meant", [
    ("loop.rate_hzz", "loop.rate_hz"), ("lop.rate_hz", "loop.rate_hz"), ("rate_hz", "loop.rate_hz"),
    ("devce.watchdog_period", "device.watchdog_periods"),
    ("controller.robust_adaptve.gamma_per_s", "controller.robust_adaptive.gamma_per_s"),
    ("bridge.devices.2.hd_device_nme", "bridge.devices.2.hd_device_name"),
])
def test_did_you_mean_finds_the_schemas_path(typed, meant):
    assert meant.replace(".2.", ".0.") in field_paths()
    assert did_you_mean(typed) == f" (did you mean {meant}?)"


def test_did_you_mean_is_quiet_for_a_known_path_or_nothing_close():
    assert did_you_mean("loop.rate_hz") == "" and did_you_mean("xyzzy") == ""
