"""The lock-step sim over a family of plants, in parallel processes: one row per plant,
judged against the bounds. Each plant's run is ``omni-hil sim`` with its overrides, so a
row is reproduced by ``omni-hil sim --config C --set KEY=VALUE ...`` with the same keys."""

from __future__ import annotations

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Iterable, NamedTuple, TypeVar

from omni_hil.config import OmniConfig, with_overrides
from omni_hil.tools import sim
from omni_hil.tools.robustness.family import PlantSpec

T = TypeVar("T")


class Bounds(NamedTuple):
    """What a plant must meet to pass."""

    max_rms_m: float = 1e-4             # rms tracking error over the summary's window [m]
    max_saturated_fraction: float = 0.0  # of the cycles after the start blend


def run_plant(base: OmniConfig, spec: PlantSpec, duration_s: float, bounds: Bounds) -> dict[str, Any]:
    """One plant's row: the sim's summary figures and the verdict."""
    cfg = with_overrides(base, spec.overrides)
    s = sim.run(cfg, duration_s)
    faults = [str(f["reason"]) for f in s["faults"]]
    # judged on what the arm did (the plant's true angles): one count of encoder noise alone
    # puts the error the controller sees near 0.1 mm, whatever the control does
    true = s.get("rms_error_true_m")
    rms, sat = (true if true is not None else s["rms_error_m"]), s["saturated_fraction"]
    why = []
    if faults:
        why.append("fault " + ",".join(faults))
    if not (rms <= bounds.max_rms_m):
        why.append("rms")
    if sat > bounds.max_saturated_fraction:
        why.append("saturation")
    return {"name": spec.name, "deviation": spec.deviation, "overrides": spec.overrides,
            "rms_error_m": rms, "max_abs_error_m": s.get("max_abs_error_true_m") or s["max_abs_error_m"],
            "rms_error_seen_m": s["rms_error_m"], "judged_on": "true" if true is not None else "seen",
            "saturated_fraction": sat,
            "max_abs_torque_nm": s["max_abs_torque_nm"], "faults": faults,
            "passed": not why, "failed_on": why}


def parallel(fn: Callable[..., T], jobs_args: list[tuple], jobs: int,
             on_done: Callable[[T], None] | None = None) -> list[T]:
    """fn(*args) for each args, in `jobs` processes (in this one if jobs is 1), results in
    order; `on_done` is called in this process as each finishes (for a progress bar)."""
    if jobs <= 1:
        out = []
        for a in jobs_args:
            out.append(fn(*a))
            if on_done is not None:
                on_done(out[-1])
        return out
    ctx = multiprocessing.get_context("spawn")      # no fork of a process with threads
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = [pool.submit(fn, *a) for a in jobs_args]
        results = []
        for f in futures:       # in order; the callback below reports as they finish
            if on_done is not None:
                f.add_done_callback(lambda fut: on_done(fut.result()) if fut.exception() is None else None)
        for f in futures:
            results.append(f.result())
        return results


def sweep(base: OmniConfig, plants: Iterable[PlantSpec], duration_s: float, bounds: Bounds, jobs: int,
          on_row: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Every plant's row, in the plants' order; `on_row` is called as each finishes."""
    return parallel(run_plant, [(base, p, duration_s, bounds) for p in plants], jobs, on_row)


def tally(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """How many passed, and the worst figures."""
    rms = [r["rms_error_m"] for r in rows if math.isfinite(r["rms_error_m"])]
    return {"plants": len(rows), "passed": sum(r["passed"] for r in rows),
            "failed": [r["name"] for r in rows if not r["passed"]],
            "worst_rms_error_m": max(rms) if rms else math.nan,
            "worst_saturated_fraction": max((r["saturated_fraction"] for r in rows), default=0.0),
            "faulted": sum(bool(r["faults"]) for r in rows)}
