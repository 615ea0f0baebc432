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
