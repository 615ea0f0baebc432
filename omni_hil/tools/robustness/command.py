"""``omni-hil robustness``: the sweep or the margin search, with a progress bar, the table,
robustness.json and the figures."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from omni_hil.config import OmniConfig
from omni_hil.control.metrics import json_safe
from omni_hil.provenance import provenance
from omni_hil.tools import progress
from omni_hil.tools.robustness import family, margin, report
from omni_hil.tools.robustness.sweep import Bounds, sweep, tally


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def plants_of(cfg: OmniConfig, family_name: str | None, plants_file: Path | None) -> tuple[str, list[family.PlantSpec]]:
    """The family to run and its name; ConfigError for a bad plant file."""
    if plants_file is not None:
        return str(plants_file), family.load_plant_file(plants_file, cfg)
    name = family_name or "default"
    return name, family.expand(cfg, family.FAMILIES[name])


def run_sweep(cfg: OmniConfig, config_name: str, family_name: str, plants: list[family.PlantSpec],
              duration_s: float, jobs: int, out: Path, bounds: Bounds, show_progress: bool) -> int:
    t0 = time.perf_counter()
    with progress.bar(show_progress, len(plants), f"{len(plants)} plants") as update:
        rows = sweep(cfg, plants, duration_s, bounds, jobs, lambda _row: update())
    wall = time.perf_counter() - t0
    t = tally(rows)
    title = f"{config_name} on family {Path(family_name).name}"
    print(f"omni-hil robustness: {title}, {len(rows)} plants, {duration_s:g} s each, {jobs} jobs, {wall:.0f} s wall")
    print(report.format_table(rows, bounds))
    figures = report.draw(rows, bounds, out, title)
    body = {"config": config_name, "family": family_name, "duration_s": duration_s, "jobs": jobs,
            "wall_s": wall, "bounds": bounds._asdict(), "tally": t, "rows": rows, "figures": [str(f) for f in figures],
            "judged_on": "the error of the plant's true angles (rms_error_m); the controller's view is rms_error_seen_m",
            "provenance": provenance(cfg)}
    path = out / "robustness.json"
    path.write_text(json.dumps(json_safe(body), indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    for f in figures:
        print(f"wrote {f}")
    return 0 if t["passed"] == t["plants"] else 1


def run_margin(cfg: OmniConfig, config_name: str, duration_s: float, jobs: int, out: Path, bounds: Bounds,
               show_progress: bool) -> int:
    t0 = time.perf_counter()
    n = len(margin.searches(cfg))
    with progress.bar(show_progress, n, f"{n} margin searches") as update:
        results = margin.margins(cfg, duration_s, bounds, jobs, lambda _result: update())
    print(f"omni-hil robustness --margin: {config_name}, {duration_s:g} s runs, "
          f"{time.perf_counter() - t0:.0f} s wall; where the loop leaves the bounds:")
    print(report.format_margins(results))
    path = out / "margin.json"
    path.write_text(json.dumps(json_safe({"config": config_name, "duration_s": duration_s, "bounds": bounds._asdict(),
                                          "margins": results, "provenance": provenance(cfg)}),
                               indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    failed_as_is = any(r.get("margin") is None for r in results)
    if failed_as_is:
        print("omni-hil robustness --margin: the plant as configured is already outside the bounds", file=sys.stderr)
    return 1 if failed_as_is else 0
