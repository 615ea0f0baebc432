"""``omni-hil compare``: the README's table of the three configs from their logs, the
config differences, the deltas, rotated runs, bad paths, and a daemon's log."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest

from omni_hil import cli
from omni_hil.config import with_overrides
from omni_hil.recording.recorder import Recorder
from omni_hil.tools import compare, sim
from tests.support import CONFIGS
from tests.support.cli import run_cli
from tests.support.config import make_config

CONFIG_NAMES = ("default", "baseline_pd", "paper")   # README, "The paper's gains"


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    """`omni-hil sim` in process for each config, short: name -> (run directory, its summary.json)."""
    root = tmp_path_factory.mktemp("three")
    out = {}
    for name in CONFIG_NAMES:
        d = root / name
        assert cli.main(["sim", "--duration", "6", "--config", str(CONFIGS / f"{name}.yaml"), "--out", str(d)]) == 0
        out[name] = (d, json.loads((d / "summary.json").read_text()))
    return out


def _compare(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main(["compare", *args])
    got = capsys.readouterr()
    return rc, got.out, got.err


def _table(text: str, names: list[str]) -> dict[str, list[str]]:
    """The metrics table as label -> cells, one per run, checking the header's columns."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.split() == names)
    rows = {}
    for ln in lines[start + 1:]:
        if not ln.strip() or ln.lstrip().startswith(("(", "note:")):
            break
        cells = re.split(r"\s{2,}", ln.strip())
        assert len(cells) == len(names) + 1, ln
        rows[cells[0]] = cells[1:]
    return rows


def test_the_three_configs_compare_as_their_own_summaries_report(three_runs, capsys, tmp_path):
    dirs = [str(three_runs[n][0]) for n in CONFIG_NAMES]
    rc, out, err = _compare(capsys, *dirs, "--json", str(tmp_path / "c.json"), "--out", str(tmp_path / "fig"))
    assert rc == 0, err
    table = _table(out, list(CONFIG_NAMES))
    doc = json.loads((tmp_path / "c.json").read_text())
    rows = {r["key"]: r for r in doc["rows"]}
    for i, name in enumerate(CONFIG_NAMES):
        s = three_runs[name][1]
        assert table["rms error [mm]"][i].split()[0] == f"{s['rms_error_m'] * 1e3:.4f}"
        assert table["max error [mm]"][i].split()[0] == f"{s['max_abs_error_m'] * 1e3:.4f}"
        assert table["saturated after blend [%]"][i].split()[0] == f"{s['saturated_fraction'] * 100:.2f}"
        assert table["faults"][i].split()[0] == str(len(s["faults"]))
        assert table["law"][i] == s["law"]
        for key in ("rms_error_m", "max_abs_error_m", "saturated_fraction", "max_abs_torque_nm", "duration_s"):
            assert rows[key]["values"][i] == s[key], (name, key)
        assert doc["runs"][i]["metrics"]["cycles"] == s["cycles"]
    # paper's printed gains fault at once (README): the table says so, and a note that its error is not tracking
    fault = three_runs["paper"][1]["faults"][0]
    assert table["first fault"][2] == f"{fault['reason']} at {fault['t_s']:.2f} s"
    assert "note: paper: faulted" in out
    import matplotlib.image as mpimg

    assert [Path(f).name for f in doc["figures"]] == ["compare_error.png", "compare_torque.png"]
    for f in doc["figures"]:
        img = mpimg.imread(f)
        assert img.shape[0] > 300 and img.shape[1] > 500 and img.std() > 0.01     # not blank


def test_the_config_differences_are_listed_with_both_values(three_runs, capsys, tmp_path):
    dirs = [str(three_runs[n][0]) for n in CONFIG_NAMES]
    rc, out, _ = _compare(capsys, *dirs, "--json", str(tmp_path / "c.json"))
    assert rc == 0
    diffs = {d["path"]: d["values"] for d in json.loads((tmp_path / "c.json").read_text())["config_differences"]}
    assert diffs["controller.law"] == ["robust_adaptive", "pd_gravity", "robust_adaptive"]
    unit = make_config().controller.robust_adaptive.torque_unit_nm      # default.yaml's, which baseline_pd keeps
    assert diffs["controller.robust_adaptive.torque_unit_nm"] == [unit, unit, 1.0]
    assert diffs["reference.blend_s"][2] == 0.0 and diffs["reference.blend_s"][0] > 0
    assert "loop.rate_hz" not in diffs and "controller" not in diffs     # the same, or walked into
    line = next(ln for ln in out.splitlines() if ln.split()[:1] == ["controller.law"])
    assert line.split() == ["controller.law", '"robust_adaptive"', '"pd_gravity"', "="]


def test_deltas_are_against_the_first_run_with_their_sign(three_runs, capsys, tmp_path):
    (paper, sp), (default, sd) = three_runs["paper"], three_runs["default"]
    for first, second, s1, s2 in ((default, paper, sd, sp), (paper, default, sp, sd)):
        rc, out, _ = _compare(capsys, str(first), str(second), "--json", str(tmp_path / "c.json"))
        assert rc == 0
        rms = next(r for r in json.loads((tmp_path / "c.json").read_text())["rows"] if r["key"] == "rms_error_m")
        want = s2["rms_error_m"] - s1["rms_error_m"]
        assert rms["deltas"] == [None, want] and abs(want) > 1e-3
        cell = _table(out, [first.name, second.name])["rms error [mm]"][1]
        assert cell == f"{s2['rms_error_m'] * 1e3:.4f} ({want * 1e3:+.4f})"
        assert cell.split()[1].startswith("(+" if want > 0 else "(-")


def test_a_bad_run_is_one_clear_line_and_exit_2(three_runs, capsys, tmp_path):
    good = str(three_runs["default"][0])
    (tmp_path / "notes.txt").write_text("not a log\n")
    (tmp_path / "empty").mkdir()
    two = tmp_path / "two"
    two.mkdir()
    for name in ("a.mcap", "b.mcap"):
        (two / name).write_bytes((three_runs["default"][0] / "sim.mcap").read_bytes())
    for bad, says in ((tmp_path / "nope", "no such file or directory"),
                      (tmp_path / "notes.txt", "not an omni-hil log"),
                      (tmp_path / "empty", "no .mcap log in this directory"),
                      (two, "2 runs (a.mcap, b.mcap) in this directory: name one of the files")):
        rc, out, err = _compare(capsys, good, str(bad))
        assert rc == 2 and out == ""
        assert err.count("\n") == 1 and err.startswith(f"omni-hil compare: {bad}: ") and says in err, err
    for option in ("--out", "--json"):                  # a place that cannot be written: the same
        rc, out, err = _compare(capsys, good, option, str(tmp_path / "notes.txt" / "x"))
        assert rc == 2 and out == "" and err.count("\n") == 1 and "omni-hil compare: cannot write " in err, err


def test_a_rotated_run_is_read_whole_in_order(cfg, capsys, tmp_path):
    c = with_overrides(cfg, {"recording.rotate_max_s": 0.02, "recording.chunk_interval_s": 0.01})
    rec = Recorder(c, tmp_path / "rot", "sim", "sim")
    # paced so that the writer thread flushes (and rotates) between records
    summary = sim.run(c, 4.0, recorder=rec, on_cycle=lambda s, d: time.sleep(0.002) if s.seq % 20 == 0 else None)
    files = [Path(p) for p in rec.close()["files"]]
    assert len(files) >= 3
    results = {}
    for given in (tmp_path / "rot", files[0]):
        rc, out, err = _compare(capsys, str(given), "--json", str(tmp_path / "c.json"))
        assert rc == 0, err
        doc = json.loads((tmp_path / "c.json").read_text())
        assert doc["runs"][0]["files"] == [str(f) for f in files]
        assert f"{len(files)} files of one rotated run, read in order: " in out
        results[given] = {r["key"]: r["values"][0] for r in doc["rows"]}
    whole = results[files[0]]
    assert results[tmp_path / "rot"] == whole
    assert whole["rms_error_m"] == summary["rms_error_m"] and whole["duration_s"] == summary["duration_s"]
    assert whole["max_abs_error_m"] == summary["max_abs_error_m"]
    rc, out, _ = _compare(capsys, str(files[1]))                     # a continuation: alone, and said so
    assert rc == 0 and f"{files[1].name} is file 1 of a rotated run: read alone" in out


def test_names_are_the_runs_and_collisions_take_the_parent(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert compare.run_names([tmp_path / "a", tmp_path / "b"]) == ["a", "b"]
    assert compare.run_names([tmp_path / "a" / "sim.mcap", tmp_path / "b" / "sim.mcap"]) == ["a/sim", "b/sim"]
    assert compare.run_names([tmp_path / "a", tmp_path / "a"]) == ["a#1", "a#2"]


def test_differences_walk_sections_and_mark_what_is_absent():
    got = compare.differences([{"s": {"x": 1, "y": [1, 2]}, "e": None},
                               {"s": {"x": 1, "y": [1, 3]}, "e": {"k": 2}},
                               {"s": {"x": 2, "y": [1, 2], "z": 0}, "e": None}])
    assert got == [{"path": "s.x", "values": [1, 1, 2], "absent": [False, False, False]},
                   {"path": "s.y", "values": [[1, 2], [1, 3], [1, 2]], "absent": [False, False, False]},
                   {"path": "s.z", "values": [None, None, 0], "absent": [True, True, False]},
                   {"path": "e", "values": [None, {"k": 2}, None], "absent": [False, False, False]}]


@pytest.mark.process
def test_a_demo_log_compares_with_its_timing(three_runs, tmp_path):
    res = run_cli("omni_hil.cli", "demo", "--duration", "3", "--out", str(tmp_path / "d"),
                  "--set", "daemon.stale_after_periods=20", "--set", "device.watchdog_periods=20", timeout=120)
    assert res.returncode == 0, res.stderr + res.stdout
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    res = run_cli("omni_hil.cli", "compare", str(three_runs["default"][0]), str(tmp_path / "d"),
                  "--json", str(tmp_path / "c.json"))
    assert res.returncode == 0, res.stderr
    rows = {r["key"]: r["values"] for r in json.loads((tmp_path / "c.json").read_text())["rows"]}
    assert rows["kind"] == ["sim", "daemon"]
    assert abs(rows["rms_error_m"][1] - s["rms_error_m"]) <= 1e-9
    assert abs(rows["max_abs_error_m"][1] - s["max_abs_error_m"]) <= 1e-9
    assert rows["deadline_misses"] == [None, s["deadline_misses"]] and rows["seq_gaps"][1] == s["seq_gaps"]
    assert rows["latency_p99_us"][1] == s["latency_us"]["p99"] and rows["latency_p99_us"][0] is None
    table = _table(res.stdout, ["default", "d"])
    assert table["deadline misses"] == ["—", str(s["deadline_misses"])]
    assert table["reply latency p99 [µs]"][1] == f"{s['latency_us']['p99']:.0f}"
    assert "daemon.stale_after_periods" in res.stdout                    # the demo's --set, from its log
    # its what-if replay beside it: no deadline, no latency (the daemon's column keeps its own)
    log = next((tmp_path / "d").glob("run-*.mcap"))
    res = run_cli("omni_hil.cli", "replay", str(log), "--set", "controller.robust_adaptive.torque_unit_nm=0.02",
                  "--out", str(tmp_path / "w"))
    assert res.returncode == 0, res.stderr
    res = run_cli("omni_hil.cli", "compare", str(tmp_path / "d"), str(tmp_path / "w"), "--json", str(tmp_path / "w.json"))
    assert res.returncode == 0, res.stderr
    rows = {r["key"]: r["values"] for r in json.loads((tmp_path / "w.json").read_text())["rows"]}
    assert rows["kind"] == ["daemon", "replay"] and rows["deadline_misses"] == [s["deadline_misses"], None]
    assert _table(res.stdout, ["d", "w"])["deadline misses"] == [str(s["deadline_misses"]), "—"]


def test_a_sims_what_if_replay_has_no_deadline_misses(three_runs, capsys, tmp_path):
    """An open-loop replay ran against no deadline: '—' (it printed 0), and with no run a
    daemon's, no timing rows at all."""
    log = three_runs["default"][0] / "sim.mcap"
    assert cli.main(["replay", str(log), "--set", "controller.robust_adaptive.torque_unit_nm=0.02",
                     "--out", str(tmp_path / "w")]) == 0
    whatif = tmp_path / "w" / "sim-whatif.mcap"
    rc, out, err = _compare(capsys, str(log), str(whatif), "--json", str(tmp_path / "c.json"))
    assert rc == 0, err
    rows = {r["key"]: r for r in json.loads((tmp_path / "c.json").read_text())["rows"]}
    assert rows["kind"]["values"] == ["sim", "replay"] and rows["deadline_misses"]["values"] == [None, None]
    assert rows["latency_p99_us"]["values"] == [None, None]
    table = _table(out, ["sim", "sim-whatif"])
    assert "deadline misses" not in table and "rms error [mm]" in table
    assert "(no deadline misses, gaps, latency or compute times: simulated time or an open-loop replay)" in out


def _metrics(**over) -> dict:
    m = {"law": "robust_adaptive", "kind": "sim", "duration_s": 1.0, "error_window_s": 1.0, "rms_error_m": 1e-4,
         "max_abs_error_m": 2e-4, "max_abs_torque_nm": [0.01, 0.02, 0.03], "saturated_fraction": 0.0, "faults": [],
         "deadline_misses": None, "seq_gaps": 0, "latency_us": {}, "compute_us": {}, "tracks_reference": True}
    return {**m, **over}


def test_the_error_of_a_law_that_tracks_no_reference_is_a_dash_and_no_delta_is_negative_zero():
    from types import SimpleNamespace

    runs = [SimpleNamespace(metrics=_metrics()), SimpleNamespace(metrics=_metrics(rms_error_m=1e-4 - 1e-12)),
            SimpleNamespace(metrics=_metrics(law="excitation", tracks_reference=False, rms_error_m=0.117))]
    rows = {r["key"]: r for r in compare.table_rows(runs)}
    assert rows["rms_error_m"]["values"][2] is None and rows["max_abs_error_m"]["cells"][2] == "—"
    assert rows["rms_error_m"]["cells"][:2] == ["0.1000", "0.1000 (+0.0000)"]     # not (-0.0000)
