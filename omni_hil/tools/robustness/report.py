"""What a sweep and a margin search print and draw: the table, robustness.json's body, the
map (rms over Coulomb friction × inertia scale, one panel per mass scale, failures marked)
and every plant's rms against the bound."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any

from omni_hil.tools.robustness.sweep import Bounds


def _mm(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v * 1e3:.4f}"


# A family's axes as a person reads them (family.Axes): name, unit, and the factor from the
# axis's own unit to the one shown (a payload in g reads better than in kg).
_AXES = {"coulomb_scale": ("Coulomb", "×", 1.0), "viscous_scale": ("viscous", "×", 1.0),
         "mass_scale": ("masses", "×", 1.0), "inertia_scale": ("inertias", "×", 1.0),
         "payload_kg": ("payload", " g", 1e3), "noise_counts": ("noise σ", " count", 1.0),
         "delay_deadlines": ("reply late", "× deadline", 1.0)}


def plant_label(row: dict[str, Any]) -> str:
    """A family plant's deviation, one axis after another, each with its unit ("Coulomb
    3/0/0×, payload 50 g, noise σ 1 count, reply late 0.5× deadline"); a plant a lab named
    (a plant file, whose deviation is its config keys) keeps its name."""
    dev = row["deviation"]
    if not dev or not set(dev) <= set(_AXES):
        return row["name"]
    parts = []
    for key, v in dev.items():
        name, unit, scale = _AXES[key]
        vs = list(v) if isinstance(v, (list, tuple)) else [v]
        if unit == " count" and vs != [1]:
            unit = " counts"
        parts.append(f"{name} {'/'.join(f'{x * scale:g}' for x in vs)}{unit}")
    return ", ".join(parts)


def format_table(rows: list[dict[str, Any]], bounds: Bounds) -> str:
    labels = [plant_label(r) for r in rows]
    width = max([len("plant")] + [len(lb) for lb in labels])
    head = f"  {'plant':<{width}}  {'rms mm':>9}  {'max mm':>9}  {'sat %':>6}  {'faults':<16}  result"
    lines = [head, "  " + "-" * (len(head) - 2)]
    for r, label in zip(rows, labels):
        verdict = "pass" if r["passed"] else "FAIL (" + ", ".join(r["failed_on"]) + ")"
        lines.append(f"  {label:<{width}}  {_mm(r['rms_error_m']):>9}  {_mm(r['max_abs_error_m']):>9}  "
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


# Up to this many plants, the all-plants figure names each (one bar a row); more are bars only.
NAMED_BARS = 16


def map_figure(plt, rows: list[dict[str, Any]], bounds: Bounds, title: str):
    """The map: rms over Coulomb friction × inertia scale, one panel per mass scale, each
    cell labelled with its rms (or "fault"), failures in red with ✗; None without grid
    plants. Constrained layout: the title and the colour bar fit the figure, however
    many panels."""
    import numpy as np

    grid = _grid_rows(rows)
    if not grid:
        return None
    masses = sorted({r["deviation"].get("mass_scale", 1.0) for r in grid})
    cs = sorted({r["deviation"].get("coulomb_scale", 1.0) for r in grid})
    js = sorted({r["deviation"].get("inertia_scale", 1.0) for r in grid})
    width = max(6.4, len(masses) * (1.0 + 0.55 * len(cs)) + 1.6)
    fig, axes = plt.subplots(1, len(masses), figsize=(width, 4.0), squeeze=False, sharey=True, layout="constrained")
    im = None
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
        ax.set_title(f"masses {m:g}×", fontsize=10)
    axes[0][0].set_ylabel("inertias (× nominal)")
    fig.colorbar(im, ax=axes[0].tolist(), label="log10 rms error [mm]", shrink=0.9, pad=0.015)
    fig.suptitle(f"{title}\nrms tracking error of the true pose, ✗ = outside the bounds", fontsize=11)
    return fig


def plants_figure(plt, rows: list[dict[str, Any]], bounds: Bounds, title: str):
    """Every plant's rms against the bound, sorted; up to NAMED_BARS plants one named bar a
    row, more as columns without names (the table and robustness.json name them)."""
    order = sorted(rows, key=lambda r: r["rms_error_m"] if math.isfinite(r["rms_error_m"]) else math.inf)
    y = [max(r["rms_error_m"] * 1e3, 1e-4) if math.isfinite(r["rms_error_m"]) else 1e3 for r in order]
    colors = ["tab:green" if r["passed"] else "tab:red" for r in order]
    bound = bounds.max_rms_m * 1e3
    named = len(order) <= NAMED_BARS
    if named:
        labels = [textwrap.fill(plant_label(r), 48) for r in order]
        lines = sum(lb.count("\n") + 1 for lb in labels)
        fig, ax = plt.subplots(figsize=(9, 1.3 + 0.2 * lines + 0.1 * len(order)), layout="constrained")
        ax.barh(range(len(order)), y, color=colors)
        ax.set_yticks(range(len(order)), labels, fontsize=8)
        ax.invert_yaxis()
        ax.axvline(bound, color="black", linestyle="--", label=f"bound {bound:g} mm")
        ax.set_xscale("log")
        ax.set_xlabel("rms error [mm]; red: outside the bounds")
    else:
        fig, ax = plt.subplots(figsize=(9, 3.6), layout="constrained")
        ax.bar(range(len(order)), y, color=colors, width=0.9)
        ax.set_xticks([])
        ax.set_xlim(-0.5, len(order) - 0.5)
        ax.axhline(bound, color="black", linestyle="--", label=f"bound {bound:g} mm")
        ax.set_yscale("log")
        ax.set_xlabel(f"{len(order)} plants, sorted by rms; red: outside the bounds")
        ax.set_ylabel("rms error [mm]")
    fig.suptitle(f"{title}: {sum(r['passed'] for r in rows)} of {len(rows)} plants hold", fontsize=11)
    fig.legend(loc="outside upper right", fontsize=8)       # beside the title, over no bar
    return fig


def draw(rows: list[dict[str, Any]], bounds: Bounds, out: Path, title: str) -> list[Path]:
    """The map and the all-plants figure; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for name, fig in (("robustness_map.png", map_figure(plt, rows, bounds, title)),
                      ("robustness_plants.png", plants_figure(plt, rows, bounds, title))):
        if fig is None:
            continue
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
