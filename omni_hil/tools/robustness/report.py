"""What a sweep and a margin search print and draw: the table, robustness.json's body, the
map (rms over Coulomb friction × inertia scale, one panel per mass scale, failures marked)
and every plant's rms against the bound."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from omni_hil.tools.robustness.sweep import Bounds


def _mm(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v * 1e3:.4f}"


def format_table(rows: list[dict[str, Any]], bounds: Bounds) -> str:
    width = max([len("plant")] + [len(r["name"]) for r in rows])
    head = f"  {'plant':<{width}}  {'rms mm':>9}  {'max mm':>9}  {'sat %':>6}  {'faults':<16}  result"
    lines = [head, "  " + "-" * (len(head) - 2)]
    for r in rows:
        verdict = "pass" if r["passed"] else "FAIL (" + ", ".join(r["failed_on"]) + ")"
        lines.append(f"  {r['name']:<{width}}  {_mm(r['rms_error_m']):>9}  {_mm(r['max_abs_error_m']):>9}  "
                     f"{r['saturated_fraction'] * 100:6.2f}  {','.join(r['faults']) or '-':<16}  {verdict}")
    passed = sum(r["passed"] for r in rows)
    lines.append(f"  {passed} of {len(rows)} plants within the bounds (rms ≤ {bounds.max_rms_m * 1e3:g} mm of the "
                 f"arm's true pose, saturation ≤ {bounds.max_saturated_fraction * 100:g} % after the blend, no fault)")
    return "\n".join(lines)


def format_margins(results: list[dict[str, Any]]) -> str:
    labels = {"torque_unit_up": "torque unit, up to", "torque_unit_down": "torque unit, down to",
              "coulomb": "Coulomb friction, down to", "viscous": "viscous friction, down to",
              "delay": "command delay, up to"}
    lines = []
    for r in results:
        m = r.get("margin")
        if m is None:
            value = r["note"]
        elif r.get("holds_at_end"):
            value = f"holds at {m:g} {r['unit']} (the search's end)"
        else:
            value = f"{m:.4g} {r['unit']} ({r['note']})"
        lines.append(f"  {labels.get(r['name'], r['name']):<28}  {value}")
    return "\n".join(lines)


def _grid_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows on the main grid: deviations of Coulomb (all joints alike), inertia, mass only."""
    keys = {"coulomb_scale", "inertia_scale", "mass_scale"}
    return [r for r in rows if set(r["deviation"]) <= keys
            and isinstance(r["deviation"].get("coulomb_scale", 1.0), (int, float))]


def draw(rows: list[dict[str, Any]], bounds: Bounds, out: Path, title: str) -> list[Path]:
    """The map and the all-plants figure; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    written = []
    grid = _grid_rows(rows)
    masses = sorted({r["deviation"].get("mass_scale", 1.0) for r in grid})
    if grid:
        fig, axes = plt.subplots(1, len(masses), figsize=(4.2 * len(masses), 3.8), squeeze=False, sharey=True)
        cs = sorted({r["deviation"].get("coulomb_scale", 1.0) for r in grid})
        js = sorted({r["deviation"].get("inertia_scale", 1.0) for r in grid})
        for ax, m in zip(axes[0], masses):
            z = np.full((len(js), len(cs)), np.nan)
            for r in grid:
                d = r["deviation"]
                if d.get("mass_scale", 1.0) != m:
                    continue
                i, j = js.index(d.get("inertia_scale", 1.0)), cs.index(d.get("coulomb_scale", 1.0))
                z[i, j] = r["rms_error_m"] * 1e3 if r["passed"] or not r["faults"] else np.nan
                mark = "" if r["passed"] else "✗"
                text = (_mm(r["rms_error_m"]) if not r["faults"] else "fault") + ("\n" + mark if mark else "")
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="black" if r["passed"] else "red")
            im = ax.imshow(np.log10(np.clip(z, 1e-3, None)), origin="lower", cmap="viridis", aspect="auto",
                           vmin=math.log10(0.01), vmax=math.log10(max(10 * bounds.max_rms_m * 1e3, 0.1)))
            ax.set_xticks(range(len(cs)), [f"{c:g}×" for c in cs])
            ax.set_yticks(range(len(js)), [f"{j:g}×" for j in js])
            ax.set_xlabel("Coulomb friction (× nominal)")
            ax.set_title(f"masses {m:g}×")
        axes[0][0].set_ylabel("inertias (× nominal)")
        fig.colorbar(im, ax=axes[0].tolist(), label="log10 rms error [mm]")
        fig.suptitle(f"{title}: rms tracking error, ✗ = outside the bounds")
        p = out / "robustness_map.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    fig, ax = plt.subplots(figsize=(9, 3.6))
    order = sorted(rows, key=lambda r: r["rms_error_m"] if math.isfinite(r["rms_error_m"]) else math.inf)
    y = [max(r["rms_error_m"] * 1e3, 1e-4) if math.isfinite(r["rms_error_m"]) else 1e3 for r in order]
    colors = ["tab:green" if r["passed"] else "tab:red" for r in order]
    ax.bar(range(len(order)), y, color=colors)
    ax.axhline(bounds.max_rms_m * 1e3, color="black", linestyle="--", label=f"bound {bounds.max_rms_m * 1e3:g} mm")
    ax.set_yscale("log")
    ax.set_xlabel("plant (sorted by rms); red: outside the bounds")
    ax.set_ylabel("rms error [mm]")
    ax.set_title(f"{title}: {sum(r['passed'] for r in rows)} of {len(rows)} plants hold")
    ax.legend(loc="upper left")
    fig.tight_layout()
    p = out / "robustness_plants.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)
    return written
