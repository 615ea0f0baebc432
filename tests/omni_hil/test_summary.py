import math

import numpy as np

from omni_hil.tools import sim
from omni_hil.control.metrics import SummaryAccumulator, format_table


def test_error_window_covers_the_last_seconds(cfg_with):
    c = cfg_with(loop__error_window_s=2.0)
    diags = []
    summary = sim.run(c, 6.0, on_cycle=lambda s, d: diags.append(d))
    tail = np.array([d.e_m for d in diags[-200:]])
    norms = np.linalg.norm(tail, axis=1)
    assert math.isclose(summary["rms_error_m"], float(np.sqrt(np.mean(norms ** 2))), rel_tol=1e-12)
    assert math.isclose(summary["max_abs_error_m"], float(norms.max()), rel_tol=1e-12)
    assert summary["cycles"] == 600 and summary["error_window_s"] == 2.0
    tau = np.abs(np.array([d.torque_nm for d in diags])).max(axis=0)
    np.testing.assert_array_equal(summary["max_abs_torque_nm"], tau)
    assert "rms error" in format_table(summary)


def test_saturated_fraction_counts_cycles_after_the_blend(cfg_with):
    c = cfg_with(safety__torque_limit_nm=[0.001, 0.001, 0.001])
    acc = SummaryAccumulator(c)
    sat_after = total_after = 0

    def count(s, d):
        nonlocal sat_after, total_after
        if d.t_s >= c.reference.blend_s:
            total_after += 1
            sat_after += d.saturated

    s = sim.run(c, 6.0, on_cycle=count)
    assert s["saturated_fraction"] == sat_after / total_after > 0.5
    assert acc.result()["cycles"] == 0


def test_the_table_of_a_run_with_no_cycle_has_dashes_not_a_crash(cfg):
    """A daemon that faults at its first cycle writes a summary whose figures are null
    (`omni-hil demo` printed a traceback for it instead of the table)."""
    import json

    from omni_hil.control.metrics import json_safe

    s = {**sim.run(cfg, 0.1), **json.loads(json.dumps(json_safe(SummaryAccumulator(cfg).result())))}
    assert s["rms_error_m"] is None
    table = format_table(s)
    assert "rms error" in table and "—" in table.split("rms error")[1].splitlines()[0]


# --------------------------------------------------------------------------- each law its own rows
EXCITATION = {"controller.law": "excitation", "controller.excitation": {
    "kp_nm_per_rad": [1.0, 1.0, 1.0], "kd_nm_s_per_rad": [0.02, 0.02, 0.02], "center_rad": [0.0, -0.26, -0.5],
    "base_frequency_hz": 0.5, "ramp_s": 0.2, "duration_s": 1.0,
    "sine_rad": [[0.01], [0.01], [0.01]], "cosine_rad": [[0.0], [0.0], [0.0]]}}


def _rows(table: str) -> dict[str, str]:
    """The table as label -> value (two spaces or more between them)."""
    import re

    return dict(re.split(r"\s{2,}", ln.strip(), maxsplit=1) for ln in table.splitlines())


def test_each_law_shows_the_rows_it_declares(cfg):
    """The error against x_ref only for a law that tracks it (excitation tracks its own
    joint trajectory: 117 mm of 'rms error' were printed for it); the estimates under the
    law's own label and unit, their bounds only where it has them (pd_gravity and
    excitation printed 'phi_hat within bounds None')."""
    from tests.support import CONFIGS
    from omni_hil.config import load_config, with_overrides

    paper = sim.run(cfg, 0.5)
    rows = _rows(format_table(paper))
    assert paper["tracks_reference"] is True and paper["estimates"]["label"] == "phi_hat"
    assert rows["phi_hat (l1, l2) final"].endswith(" mm") and rows["phi_hat within bounds"] == "True"
    assert "rms error (last 0.5 s)" in rows

    pd = sim.run(load_config(CONFIGS / "baseline_pd.yaml"), 0.5)
    rows = _rows(format_table(pd))
    assert "rms error (last 0.5 s)" in rows and pd["estimates"] is None
    assert not any("phi_hat" in k or "estimates" in k or "bounds" in k for k in rows), rows

    exc = sim.run(with_overrides(cfg, EXCITATION), 0.5)
    rows = _rows(format_table(exc))
    assert exc["tracks_reference"] is False and exc["faults"] == [], exc["faults"]
    assert not any(k.startswith(("rms error", "max error")) for k in rows), rows
    assert rows["error against x_ref"] == "— (excitation tracks a reference of its own)"
    assert not any("phi_hat" in k or "bounds" in k for k in rows), rows


def test_a_plugin_laws_estimates_are_labelled_its_own_way(tmp_path, monkeypatch):
    """joint_pd (examples/law_plugin) declares nothing new: the default label and its own
    names and unit, not the paper's phi_hat."""
    from omni_hil.config import load_config
    from tests.support.laws import PLUGIN_CONFIG, install_plugin

    install_plugin(tmp_path, monkeypatch)
    s = sim.run(load_config(PLUGIN_CONFIG), 0.5)
    rows = _rows(format_table(s))
    assert not any("phi_hat" in k for k in rows), rows
    final = rows["estimates (d1, d2, d3) final"]
    assert final.startswith("[") and final.endswith("] mN·m")
    assert rows["estimates within bounds"] == "True" and "rms error (last 0.5 s)" in rows


def test_a_negative_zero_prints_as_zero():
    from omni_hil.control.metrics import no_negative_zero

    assert no_negative_zero(-1e-7, "{:.3f} mm") == "0.000 mm" and no_negative_zero(-0.0, "{:+.2f}") == "+0.00"
    assert no_negative_zero(-0.0006, "{:.3f}") == "-0.001" and no_negative_zero(2.5, "{:.1f}") == "2.5"


def test_the_timing_rows_show_what_the_run_has_and_dashes_for_what_it_has_not():
    from omni_hil.control.metrics import format_timing

    daemon = {"deadline_misses": 12, "seq_gaps": 9, "max_sample_gap_ms": 113.945,
              "stalls": {"count": 3, "max_ms": 113.945, "total_ms": 199.3, "watchdog_zeroed": 1},
              "latency_us": {"p50": 860.0, "p99": 4780.0, "max": 85509.0}, "compute_us": {"p50": 205.0, "p99": 1043.0,
                                                                                          "max": 5508.0}}
    rows = _rows(format_timing(daemon))
    assert rows == {"deadline misses": "12", "sequence gaps": "9", "largest sample gap": "113.9 ms",
                    "stalls ridden through": "3 (longest 113.9 ms, 1 zeroed by the device)",
                    "reply latency": "p50 860  p99 4780  max 85509 µs", "compute": "p50 205  p99 1043  max 5508 µs"}
    replay = {"deadline_misses": None, "seq_gaps": 0, "max_sample_gap_ms": None, "stalls": None,
              "latency_us": {"p50": None}, "compute_us": {"p50": None}}
    rows = _rows(format_timing(replay))
    assert rows["deadline misses"] == "—" and rows["sequence gaps"] == "0"
    assert rows["largest sample gap"] == rows["stalls ridden through"] == rows["reply latency"] == "—"
