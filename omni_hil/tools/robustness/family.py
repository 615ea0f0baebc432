"""Families of plants: each plant is a set of ``--set``-style overrides of the plant's own
sections (``emulator.*`` and ``sim.command_delay_periods``), applied to a base config.

A family is either built in (``FAMILIES``: a grid on the main axes plus a seeded random
sample of the corners of the whole box, as deviations from the base config's plant), or a
plant file a lab writes::

    plants:
      - name: our-unit
        set:
          emulator.friction.coulomb_nm: [0.002, 0.004, 0.003]
          emulator.mismatch.payload_kg: 0.02

A plant file is checked whole before anything runs: a key outside the plant's sections, or
one the config does not have, or a bad value, is refused with the field named."""

from __future__ import annotations

import itertools
import random
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from pydantic import BaseModel, ConfigDict, Field

from omni_hil.config import ConfigError, OmniConfig, with_overrides

PLANT_KEYS = ("emulator.",)                       # prefixes a plant may set
PLANT_FIELDS = ("sim.command_delay_periods",)     # and these fields


class PlantSpec(NamedTuple):
    name: str
    deviation: dict[str, Any]     # what differs from nominal, as the axes say it (scales, grams, counts)
    overrides: dict[str, Any]     # dotted config path -> value


class Axes(BaseModel):
    """The box a family spans, as deviations from the base config's plant."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    coulomb_scale: tuple[float, float] = Field((0.0, 3.0), description="Coulomb friction × nominal, per joint")
    viscous_scale: tuple[float, float] = Field((0.2, 5.0), description="viscous friction × nominal")
    mass_scale: tuple[float, float] = Field((0.7, 1.3), description="link masses × nominal (gravity with them)")
    inertia_scale: tuple[float, float] = Field((0.5, 1.5), description="link and rotor inertias × nominal")
    payload_kg: tuple[float, float] = Field((0.0, 0.05), description="a point mass at the tip [kg]")
    noise_counts: tuple[float, float] = Field((0.0, 1.0), description="encoder noise σ [counts]")
    delay_deadlines: tuple[float, float] = Field((0.0, 1.0), description=(
        "the command takes effect this late, in units of the daemon's reply deadline "
        "(daemon.reply_deadline_periods: 0.5 at 100 Hz, 1 period at 1 kHz); a later reply is a miss"))


class Family(BaseModel):
    """A built-in family: a grid on the main axes, lines along the others, random corners."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    axes: Axes = Axes()
    grid_coulomb_scale: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0)
    grid_inertia_scale: tuple[float, ...] = (0.5, 1.0, 1.5)
    grid_mass_scale: tuple[float, ...] = (0.7, 1.0, 1.3)
    lines: dict[str, tuple[float, ...]] = Field(default_factory=lambda: {
        "viscous_scale": (0.2, 0.5, 2.0, 5.0), "payload_kg": (0.025, 0.05),
        "noise_counts": (0.5, 1.0), "delay_deadlines": (0.5, 1.0)})
    extremes: bool = Field(True, description=(
        "the lightest (no friction, least mass and inertia, no payload) and heaviest corners, each on time "
        "and at the latest delay, always in the family"))
    corners: int = Field(64, ge=0, description="random corners of the whole box (Coulomb per joint)")
    seed: int = 1


FAMILIES: dict[str, Family] = {
    "default": Family(),
    # a handful of plants for a quick look and the tests: nominal, frictionless, the corners
    "small": Family(grid_coulomb_scale=(0.0, 1.0), grid_inertia_scale=(1.0,), grid_mass_scale=(1.0,),
                    lines={}, extremes=False, corners=2),
}

_NOMINAL = {"coulomb_scale": (1.0, 1.0, 1.0), "viscous_scale": 1.0, "mass_scale": 1.0, "inertia_scale": 1.0,
            "payload_kg": 0.0, "noise_counts": 0.0, "delay_deadlines": 0.0}
_INERTIAS = ("i2p_kgm2", "i2t_kgm2", "i2l_kgm2", "i3p_kgm2", "i3t_kgm2", "i3l_kgm2", "i1_kgm2")


def overrides_for(base: OmniConfig, dev: dict[str, Any]) -> dict[str, Any]:
    """The config overrides of a deviation from base's plant (missing axes: nominal)."""
    d = {**_NOMINAL, **dev}
    emu = base.require("emulator")
    p, f = emu.plant, emu.friction
    c = d["coulomb_scale"]
    c = (c, c, c) if isinstance(c, (int, float)) else tuple(c)
    out: dict[str, Any] = {
        "emulator.friction.coulomb_nm": [f.coulomb_nm[i] * c[i] for i in range(3)],
        "emulator.friction.viscous_nm_s_per_rad": [v * d["viscous_scale"] for v in f.viscous_nm_s_per_rad],
        "emulator.plant.m2_kg": p.m2_kg * d["mass_scale"],
        "emulator.plant.m3_kg": p.m3_kg * d["mass_scale"],
        "emulator.plant.rotor_inertia_kgm2": [r * d["inertia_scale"] for r in p.rotor_inertia_kgm2],
        "emulator.mismatch.payload_kg": d["payload_kg"],
        "emulator.noise.encoder_sigma_counts": d["noise_counts"],
        "sim.command_delay_periods": _delay(base, d["delay_deadlines"] * base.daemon.reply_deadline_periods),
    }
    for name in _INERTIAS:
        out[f"emulator.plant.{name}"] = getattr(p, name) * d["inertia_scale"]
    return out


def _delay(base: OmniConfig, periods: float) -> float:
    """The nearest delay the physics step can hold (at 1 kHz a period is one step: 0 or 1)."""
    n = base.physics_substeps
    return round(periods * n) / n


def _name(dev: dict[str, Any]) -> str:
    parts = []
    for k, v in dev.items():
        if isinstance(v, (tuple, list)):
            v = "/".join(f"{x:g}" for x in v)
        else:
            v = f"{v:g}"
        parts.append(f"{k.replace('_scale', '×').replace('_kg', ' kg').replace('_counts', ' counts').replace('delay_deadlines', 'delay×deadline ')}{v}")
    return " ".join(parts) or "nominal"


def expand(base: OmniConfig, fam: Family) -> list[PlantSpec]:
    """The family's plants, nominal first; the same family and base give the same list."""
    devs: list[dict[str, Any]] = []
    for c, i, m in itertools.product(fam.grid_coulomb_scale, fam.grid_inertia_scale, fam.grid_mass_scale):
        devs.append({k: v for k, v in (("coulomb_scale", c), ("inertia_scale", i), ("mass_scale", m))
                     if v != _NOMINAL[k] and not (k == "coulomb_scale" and v == 1.0)})
    for axis, values in fam.lines.items():
        devs.extend({axis: v} for v in values)
    ax = fam.axes.model_dump()
    if fam.extremes:
        devs.extend(extreme(ax, heavy, late) for heavy in (False, True) for late in (False, True))
    dims = ["coulomb_1", "coulomb_2", "coulomb_3"] + [k for k in ax if k != "coulomb_scale"]
    total = 2 ** len(dims)
    picks = random.Random(fam.seed).sample(range(total), min(fam.corners, total))
    for bits in picks:
        corner = {d: ax["coulomb_scale" if d.startswith("coulomb") else d][(bits >> j) & 1] for j, d in enumerate(dims)}
        dev = {"coulomb_scale": (corner.pop("coulomb_1"), corner.pop("coulomb_2"), corner.pop("coulomb_3")), **corner}
        devs.append(dev)
    seen, out = set(), []
    devs.sort(key=lambda d: d != {})
    for dev in devs:
        key = _name(dev)
        if key in seen:
            continue
        seen.add(key)
        out.append(PlantSpec(key, dev, overrides_for(base, dev)))
    return out


def extreme(ax: dict[str, Any], heavy: bool, late: bool) -> dict[str, Any]:
    """The lightest (heavy False) or heaviest corner of the box, noise-free, on time or late."""
    i = 1 if heavy else 0
    return {"coulomb_scale": ax["coulomb_scale"][i], "viscous_scale": ax["viscous_scale"][i],
            "mass_scale": ax["mass_scale"][i], "inertia_scale": ax["inertia_scale"][i],
            "payload_kg": ax["payload_kg"][i], "delay_deadlines": ax["delay_deadlines"][1 if late else 0]}


def _plant_key(key: str) -> bool:
    return key.startswith(PLANT_KEYS) or key in PLANT_FIELDS


def load_plant_file(path: Path, base: OmniConfig) -> list[PlantSpec]:
    """A lab's plants; each is validated against base now (ConfigError naming the field)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict) or not isinstance(data.get("plants"), list) or not data["plants"]:
        raise ConfigError(f"{path}: expected a mapping with a non-empty list 'plants' (each: name, set)")
    out: list[PlantSpec] = []
    for i, item in enumerate(data["plants"]):
        where = f"{path}: plants[{i}]"
        if not isinstance(item, dict) or set(item) - {"name", "set"} or not isinstance(item.get("set", {}), dict):
            raise ConfigError(f"{where}: expected a mapping with 'name' and 'set' (dotted key: value)")
        name = str(item.get("name", f"plant {i}"))
        sets = item.get("set") or {}
        for key in sets:
            if not _plant_key(str(key)):
                raise ConfigError(f"{where} ({name}): {key}: a plant sets only emulator.* and "
                                  f"{', '.join(PLANT_FIELDS)}, not the controller's or the loop's fields")
        try:
            with_overrides(base, dict(sets))
        except ConfigError as exc:
            raise ConfigError(f"{where} ({name}): {str(exc).removeprefix('<overrides>: ')}") from None
        out.append(PlantSpec(name, dict(sets), dict(sets)))
    return out
