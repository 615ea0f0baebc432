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


# ---------------------------------------------------------------- progress: stderr's terminal only
def test_the_progress_bar_writes_nothing_off_a_terminal(capsys):
    from omni_hil.tools import progress

    with progress.bar(True, 10, "working") as update:
        update(3)
        update()
    assert capsys.readouterr() == ("", "")


def test_the_progress_bar_draws_on_the_terminal_it_is_given_never_on_stdout(capsys):
    import io

    from rich.console import Console

    from omni_hil.tools import progress

    term = Console(file=io.StringIO(), force_terminal=True, width=100)
    with progress.bar(True, 10, "working", console=term) as update:
        update(5)
    assert "working" in term.file.getvalue()
    assert capsys.readouterr().out == ""


def test_the_default_bar_is_on_stderr():
    import sys

    from omni_hil.tools import progress

    assert progress.stderr_console().file is sys.stderr


# ---------------------------------------------------------------- excite: progress while it searches
def test_excite_reports_its_search_as_it_goes_and_designs_the_same(cfg):
    from omni_hil.tools import excite

    d = excite.Design(duration_s=10.0, starts=2, evaluations_per_start=15)
    seen: list[tuple[int, int]] = []
    ec, _ = excite.design(cfg, d, lambda done, total: seen.append((done, total)))
    assert len(seen) > 2 * 15 / 2
    assert {t for _, t in seen} == {30}
    assert [n for n, _ in seen] == sorted(n for n, _ in seen) and seen[-1][0] == 30
    assert ec == excite.design(cfg, d)[0]            # the progress changes nothing


def test_excite_off_a_terminal_says_when_it_starts_and_a_line_per_start(capsys):
    from omni_hil.commands.excite import search_progress
    from omni_hil.tools import excite

    d = excite.Design(starts=2, evaluations_per_start=3)
    with search_progress(d) as update:
        for done in (1, 2, 3, 3, 4, 6, 6):
            update(done, 6)
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("omni-hil excite: searching for a 60 s motion from 2 random starts (1 to 3 minutes")
    assert [line.split(" (")[0] for line in lines[1:]] == ["omni-hil excite: start 1 of 2 done",
                                                           "omni-hil excite: start 2 of 2 done"]


def test_excite_help_says_how_long_it_takes(capsys):
    from omni_hil import cli

    with pytest.raises(SystemExit):
        cli.main(["excite", "--help"])
    assert "1 to 3 minutes" in " ".join(capsys.readouterr().out.split())


# ---------------------------------------------------------------- omni-hil run: a line at start, one at exit
def _daemon(cfg, out_dir=None):
    from omni_hil.daemon.memory_port import MemoryPort
    from omni_hil.daemon.runner import Daemon

    d = Daemon(cfg, out_dir, clock=lambda: 10**9)
    d.attach(MemoryPort(), prepare=lambda: None)
    return d


def test_run_start_line_names_config_device_rate_endpoints_and_recording(cfg, tmp_path):
    from omni_hil.daemon.runner import start_line

    d = _daemon(cfg)
    line = start_line(d, "default", None)
    assert line.startswith(f"config default: device {cfg.transport.device_id} at 100 Hz, ")
    for ep in cfg.transport.daemon.connect + cfg.transport.daemon.listen:
        assert ep in line
    assert "not recording, no summary (--out DIR records)" in line and "until SIGTERM" in line
    assert "for 5 s" in start_line(_daemon(cfg, tmp_path), "x", 5.0)
    assert f"summary.json to {tmp_path}" in start_line(_daemon(cfg, tmp_path), "x", 5.0)


def test_run_end_line_says_no_device_answered_and_fails(cfg):
    from omni_hil.daemon.runner import end_line

    d = _daemon(cfg)
    line, answered = end_line(d, d.summary(), 1.5, 2.0)
    assert not answered
    assert line.startswith(f"no device answered in 1.5 s (device {cfg.transport.device_id}, connect ")
    line, answered = end_line(d, {**d.summary(), "rejected": {"bad_version": 4}}, 1.5, 2.0)
    assert not answered and "no valid state" in line and "4 rejected (bad_version 4)" in line


def test_run_end_line_counts_the_run_and_says_where_it_wrote(cfg, tmp_path):
    from omni_hil.daemon.runner import end_line

    d = _daemon(cfg, tmp_path)
    d.recording = {"files": [str(tmp_path / "run-1.mcap")]}
    s = {**d.summary(), "samples_handled": 120, "cycles": 100, "deadline_misses": 2,
         "faults": [{"t_s": 3.25, "reason": "stale_input"}], "mode_at_stop": "FAULT"}
    line, answered = end_line(d, s, 4.0, 5.0)
    assert answered
    assert line == (f"stopped 5.0 s after start: 120 states answered, 100 control cycles, 2 deadline misses, "
                    f"1 fault (last: stale_input at 3.25 s), FAULT at stop; "
                    f"wrote {tmp_path / 'summary.json'}, {tmp_path / 'run-1.mcap'}")


@pytest.mark.process
def test_run_with_no_device_says_so_and_exits_1(tmp_path):
    from tests.support.cli import run_cli
    from tests.support.net import free_port

    res = run_cli("omni_hil.cli", "run", "--duration", "0.5",
                  "--set", f"transport.daemon.connect=['tcp/127.0.0.1:{free_port()}']",
                  "--set", "transport.daemon.listen=[]", "--set", "transport.multicast_scouting=false", timeout=60)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines[-2].startswith("omni-hil run: config default: device omni0 at 100 Hz, connect tcp/127.0.0.1:")
    assert lines[-1].startswith("omni-hil run: no device answered in ")
    assert res.stdout == ""


# ---------------------------------------------------------------- demo: the table on one clock
def test_demo_table_counts_fault_times_from_the_start_of_the_run():
    from omni_hil.tools.demo import since_running

    s = {"duration_s": 14.28, "faults": [{"t_s": 15.81, "t_mono_s": 99.0, "reason": "stalls"}],
         "transitions": [{"t_s": 1.2, "from": "IDLE", "to": "ARMED", "reason": "enable"},
                         {"t_s": 1.5, "from": "ARMED", "to": "RUNNING", "reason": "still"},
                         {"t_s": 15.81, "from": "RUNNING", "to": "FAULT", "reason": "stalls"}]}
    shown = since_running(s)
    assert shown["faults"][0]["t_s"] == pytest.approx(14.31) and shown["faults"][0]["reason"] == "stalls"
    assert s["faults"][0]["t_s"] == 15.81                              # the summary itself is left as written
    assert since_running({"faults": [], "transitions": []}) == {"faults": [], "transitions": []}


def test_excite_refuses_a_duration_too_short_for_its_ramps_in_one_line(capsys, tmp_path):
    from omni_hil import cli

    assert cli.main(["excite", "--duration", "5", "--out", str(tmp_path / "exc.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["omni-hil excite: --duration 5: duration_s (5.0) must be at least twice ramp_s (3.0)"]
    assert not (tmp_path / "exc.yaml").exists()


@pytest.mark.process
def test_run_stopped_by_sigterm_before_any_device_says_so_and_exits_0():
    """systemd's stop (SIGTERM) is an operator's stop, not a failure of the unit: the line
    says no device answered, the exit code is 0 (configs/omni-hil@.service)."""
    import subprocess
    import sys

    from tests.support.cli import env
    from tests.support.net import free_port

    p = subprocess.Popen([sys.executable, "-m", "omni_hil.cli", "run",
                          "--set", f"transport.daemon.connect=['tcp/127.0.0.1:{free_port()}']",
                          "--set", "transport.daemon.listen=[]", "--set", "transport.multicast_scouting=false"],
                         env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import select

        ready, _, _ = select.select([p.stderr], [], [], 60.0)    # never a hang of the suite
        first = p.stderr.readline() if ready else ""             # the start line: it serves from here on
        assert first.startswith("omni-hil run: config default: device omni0 at 100 Hz"), first
        p.terminate()
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("omni-hil run: no device answered in ") and last.endswith("Stopped by a signal: exit 0."), err
    assert out == ""


@pytest.mark.parametrize("typed, says", [
    ("lop.rate_hz", " (did you mean loop.rate_hz?)"),
    ("lop.xyz", ""),                                        # no such field under loop either: nothing
    ("transport.emulator.connct", " (did you mean transport.device.connect?)"),   # a moved name, misspelt
    ("controller.robust_adaptive.gama_per_s", " (did you mean controller.robust_adaptive.gamma_per_s?)"),
    ("loop.rate_hz", ""),
])
def test_did_you_mean_suggests_only_a_field_the_schema_has(typed, says):
    assert did_you_mean(typed) == says
    if says:
        assert says[len(" (did you mean "):-len("?)")] in field_paths()
