"""The gains' margins on one plant (the config's own): how far a parameter can move before
the loop fails the bounds, each found by bisection on the lock-step sim.

- torque unit: the factor on ``torque_unit_nm`` above which the loop fails (it goes
  unstable), and the one below which it fails (too soft to track within the bound);
- Coulomb and viscous friction: the factor on the plant's own below which it fails (1 is
  the plant as configured; "holds at 0" if it never does);
- the command delay: the delay, in periods, past which it fails.

Bisection assumes one crossing between the bracket's ends; each search says its bracket,
and a bracket whose ends agree is reported as such (the margin lies outside it)."""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

from omni_hil.config import OmniConfig
from omni_hil.tools.robustness.family import PlantSpec
from omni_hil.tools.robustness.sweep import Bounds, parallel, run_plant


class Search(NamedTuple):
    name: str
    unit: str
    good: float          # an end where the loop holds (the plant as configured)
    bad: float           # the far end of the bracket
    log: bool            # bisect in log space


def searches(cfg: OmniConfig) -> list[Search]:
    """The torque unit's searches only for a law that has one (robust_adaptive)."""
    unit = [Search("torque_unit_up", "× torque_unit_nm", 1.0, 20.0, True),
            Search("torque_unit_down", "× torque_unit_nm", 1.0, 0.02, True)]
    return (unit if cfg.controller.law == "robust_adaptive" else []) + [
        Search("coulomb", "× coulomb_nm", 1.0, 0.0, False),
        Search("viscous", "× viscous_nm_s_per_rad", 1.0, 0.0, False),
        Search("delay", "periods", cfg.sim.command_delay_periods, 1.0, False),
    ]


def _overrides(cfg: OmniConfig, name: str, x: float) -> dict[str, Any]:
    if name.startswith("torque_unit"):
        return {"controller.robust_adaptive.torque_unit_nm": cfg.controller.robust_adaptive.torque_unit_nm * x}
    f = cfg.require("emulator").friction
    if name == "coulomb":
        return {"emulator.friction.coulomb_nm": [c * x for c in f.coulomb_nm]}
    if name == "viscous":
        return {"emulator.friction.viscous_nm_s_per_rad": [v * x for v in f.viscous_nm_s_per_rad]}
    n = cfg.physics_substeps
    return {"sim.command_delay_periods": math.floor(x * n + 1e-9) / n}


def _holds(cfg: OmniConfig, name: str, x: float, duration_s: float, bounds: Bounds) -> tuple[bool, dict]:
    ov = _overrides(cfg, name, x)
    row = run_plant(cfg, PlantSpec(f"{name}={x:g}", {name: x}, ov), duration_s, bounds)
    return row["passed"], row


def find(cfg: OmniConfig, s: Search, duration_s: float, bounds: Bounds, steps: int = 7) -> dict[str, Any]:
    """The crossing between s.good and s.bad, to within a 1/2**steps of the bracket."""
    ok_good, row_good = _holds(cfg, s.name, s.good, duration_s, bounds)
    out: dict[str, Any] = {"name": s.name, "unit": s.unit, "bracket": [s.good, s.bad]}
    if not ok_good:
        return {**out, "margin": None, "note": "fails as configured", "row": row_good}
    ok_bad, row_bad = _holds(cfg, s.name, s.bad, duration_s, bounds)
    if ok_bad:
        return {**out, "margin": s.bad, "holds_at_end": True, "note": f"holds out to {s.bad:g}"}
    good, bad = s.good, s.bad
    quantum = 1.0 / cfg.physics_substeps if s.name == "delay" else 0.0
    for _ in range(steps):
        mid = math.sqrt(good * bad) if s.log else 0.5 * (good + bad)
        if quantum:
            mid = math.floor(mid / quantum + 1e-9) * quantum
            if mid <= good + 1e-12 or mid >= bad - 1e-12:
                break
        ok, row = _holds(cfg, s.name, mid, duration_s, bounds)
        if ok:
            good = mid
        else:
            bad, row_bad = mid, row
    return {**out, "margin": good, "first_failure": bad, "holds_at_end": False,
            "note": f"holds at {good:.4g}, fails at {bad:.4g}: {', '.join(row_bad['failed_on'])}",
            "failure": {k: row_bad[k] for k in ("rms_error_m", "saturated_fraction", "faults")}}


def margins(cfg: OmniConfig, duration_s: float, bounds: Bounds, jobs: int,
            on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Every search, run in parallel (one per process)."""
    return parallel(find, [(cfg, s, duration_s, bounds) for s in searches(cfg)], jobs, on_done)
