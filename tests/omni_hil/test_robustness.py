"""omni-hil robustness: the family, plant files, the sweep, the verdicts and the margins."""

from __future__ import annotations

import json

import pytest

from omni_hil import cli
from omni_hil.config import ConfigError, load_config, with_overrides
from omni_hil.tools import sim
from omni_hil.tools.robustness import family, margin
from omni_hil.tools.robustness.sweep import Bounds, run_plant, sweep, tally
from tests.support.config import make_config

AXES = family.Axes().model_dump()
LIGHTEST, HEAVIEST = family.extreme(AXES, False, False), family.extreme(AXES, True, False)


def _spec(cfg, name, dev):
    return family.PlantSpec(name, dev, family.overrides_for(cfg, dev))


# --------------------------------------------------------------------------- the family
def test_default_family_spans_the_box_and_is_reproducible():
    cfg = make_config()
    plants = family.expand(cfg, family.FAMILIES["default"])
    assert plants[0].name == "nominal" and plants[0].deviation == {}
    assert plants == family.expand(cfg, family.FAMILIES["default"])          # seeded: the same list
    names = [p.name for p in plants]
    assert len(names) == len(set(names)) and len(plants) > 100
    devs = [p.deviation for p in plants]
    for heavy in (False, True):
        for late in (False, True):
            assert family.extreme(AXES, heavy, late) in devs
    coulomb = [p.overrides["emulator.friction.coulomb_nm"] for p in plants]
    assert [0.0, 0.0, 0.0] in coulomb and [0.03, 0.03, 0.03] in [[round(c, 6) for c in v] for v in coulomb]
    assert any(len(set(v)) > 1 for v in coulomb)                            # corners vary joint by joint
    delays = {p.overrides["sim.command_delay_periods"] for p in plants}
    assert max(delays) == cfg.daemon.reply_deadline_periods and min(delays) == 0.0
    for p in plants[:5] + plants[-5:]:
        with_overrides(cfg, p.overrides)                                    # every plant is a valid config


def test_family_delay_at_1khz_is_whole_ticks():
    cfg = make_config(**{"loop.rate_hz": 1000.0, "daemon.reply_deadline_periods": 1.0, "estimator.stages": 2})
    delays = {p.overrides["sim.command_delay_periods"] for p in family.expand(cfg, family.FAMILIES["default"])}
    assert delays == {0.0, 1.0}


def test_plant_file_is_read_and_validated(tmp_path):
    cfg = make_config()
    good = tmp_path / "plants.yaml"
    good.write_text("plants:\n  - name: ours\n    set:\n      emulator.friction.coulomb_nm: [0.002, 0.004, 0.003]\n"
                    "      sim.command_delay_periods: 0.2\n")
    (spec,) = family.load_plant_file(good, cfg)
    assert spec.name == "ours" and spec.overrides["sim.command_delay_periods"] == 0.2
    bad = tmp_path / "bad.yaml"
    bad.write_text("plants:\n  - name: typo\n    set:\n      emulator.friction.colomb_nm: [0, 0, 0]\n")
    with pytest.raises(ConfigError, match="colomb_nm"):
        family.load_plant_file(bad, cfg)
    ctrl = tmp_path / "ctrl.yaml"
    ctrl.write_text("plants:\n  - name: sneaky\n    set:\n      controller.robust_adaptive.torque_unit_nm: 1.0\n")
    with pytest.raises(ConfigError, match="torque_unit_nm.*a plant sets only"):
        family.load_plant_file(ctrl, cfg)
    value = tmp_path / "value.yaml"
    value.write_text("plants:\n  - name: negative\n    set:\n      emulator.plant.m2_kg: -1\n")
    with pytest.raises(ConfigError, match="m2_kg"):
        family.load_plant_file(value, cfg)


def test_cli_refuses_a_plant_file_with_a_bad_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plants:\n  - name: typo\n    set:\n      emulator.friction.colomb_nm: [0, 0, 0]\n")
    assert cli.main(["robustness", "--plants", str(bad), "--out", str(tmp_path / "o"), "--jobs", "1"]) == 2
    assert "emulator.friction.colomb_nm" in capsys.readouterr().err


# --------------------------------------------------------------------------- the sim's delay and true error
class _Recording:
    """A plant that records what it was told (SimPlant)."""

    def __init__(self):
        self.t_ns, self.calls = 0, []

    def read_counts(self):
        return (0, -620, -1194)

    def apply_torque(self, tau):
        self.calls.append(("apply", tau))
        return tau

    def advance(self, n):
        self.calls.append(("advance", n))
        self.t_ns += n * 1_000_000


def test_command_delay_holds_the_previous_command_that_long():
    cfg = make_config(**{"sim.command_delay_periods": 0.3})
    plant = _Recording()
    sim.run(cfg, 0.03, plant=plant)
    assert plant.calls[:6] == [("advance", 3), plant.calls[1], ("advance", 7), ("advance", 3), plant.calls[4],
                               ("advance", 7)]
    assert plant.calls[1][0] == plant.calls[4][0] == "apply"
    with pytest.raises(ConfigError, match="command_delay_periods"):
        make_config(**{"sim.command_delay_periods": 0.25})              # not a whole 1 ms step of 10 ms


def test_true_error_leaves_out_the_encoder_noise():
    quiet = sim.run(make_config(), 30.0)
    noisy = sim.run(make_config(**{"emulator.noise.encoder_sigma_counts": 1.0}), 30.0)
    assert quiet["rms_error_true_m"] < quiet["rms_error_m"] * 1.5
    # what the controller saw is the arm's error and the noise, uncorrelated: the noise part
    # is about the tip's displacement of one count per joint, 0.1 mm
    noise_part = (noisy["rms_error_m"] ** 2 - noisy["rms_error_true_m"] ** 2) ** 0.5
    assert 0.06e-3 < noise_part < 0.15e-3 and noisy["rms_error_m"] > 1.4 * noisy["rms_error_true_m"]


# --------------------------------------------------------------------------- the default holds
@pytest.mark.parametrize("dev", [{"coulomb_scale": 0.0}, LIGHTEST], ids=["frictionless", "lightest"])
def test_default_holds_without_friction_and_on_the_lightest_corner(dev):
    cfg = make_config()
    row = run_plant(cfg, _spec(cfg, "p", dev), 40.0, Bounds())
    assert row["passed"], row


def test_default_on_the_heaviest_corner_is_stable_but_outside_the_bound():
    """At 100 Hz no torque unit holds the whole family (docs/robustness.md): the heaviest
    corner tracks at about 0.2 mm, stable, without saturating. This pins the map's finding."""
    cfg = make_config()
    row = run_plant(cfg, _spec(cfg, "p", HEAVIEST), 40.0, Bounds())
    assert row["failed_on"] == ["rms"] and row["rms_error_m"] < 0.5e-3 and not row["faults"]


@pytest.mark.long     # four 1 kHz sims of seconds each
@pytest.mark.parametrize("dev", [LIGHTEST, HEAVIEST, family.extreme(AXES, False, True), family.extreme(AXES, True, True)],
                         ids=["lightest", "heaviest", "lightest-late", "heaviest-late"])
def test_1khz_holds_on_the_corners(dev):
    cfg = make_config(load_config("1khz"))
    row = run_plant(cfg, _spec(cfg, "p", dev), 40.0, Bounds())
    assert row["passed"], row


def test_a_verdict_can_fail():
    cfg = make_config(**{"controller.robust_adaptive.torque_unit_nm": 0.5})
    row = run_plant(cfg, _spec(cfg, "nominal", {}), 10.0, Bounds())
    assert not row["passed"] and row["failed_on"]


def test_sweep_in_process_and_tally():
    cfg = make_config()
    plants = family.expand(cfg, family.FAMILIES["small"])
    rows = sweep(cfg, plants, 20.0, Bounds(), jobs=1)
    assert [r["name"] for r in rows] == [p.name for p in plants]
    t = tally(rows)
    assert t["plants"] == len(plants) and t["passed"] == sum(r["passed"] for r in rows)


# --------------------------------------------------------------------------- the margin
@pytest.mark.long
def test_margin_finds_the_torque_unit_where_the_loop_goes_unstable():
    cfg = make_config()
    (up,) = [s for s in margin.searches(cfg) if s.name == "torque_unit_up"]
    found = margin.find(cfg, up, 30.0, Bounds(), steps=5)
    assert found["margin"] is not None and not found["holds_at_end"]
    assert 1.0 <= found["margin"] < found["first_failure"]
    unit = cfg.controller.robust_adaptive.torque_unit_nm
    past = sim.run(make_config(**{"controller.robust_adaptive.torque_unit_nm": unit * found["first_failure"] * 1.2}), 30.0)
    assert past["faults"] or past["rms_error_m"] > 1e-3 or past["saturated_fraction"] > 0   # diverges past it
    inside = sim.run(make_config(**{"controller.robust_adaptive.torque_unit_nm": unit * found["margin"]}), 30.0)
    assert not inside["faults"] and inside["rms_error_true_m"] <= 1e-4


@pytest.mark.process
def test_robustness_command_on_a_small_family(tmp_path, capsys):
    out = tmp_path / "r"
    code = cli.main(["robustness", "--family", "small", "--duration", "10", "--jobs", "2", "--out", str(out),
                     "--no-progress"])
    text = capsys.readouterr().out
    body = json.loads((out / "robustness.json").read_text())
    assert code == (0 if body["tally"]["passed"] == body["tally"]["plants"] else 1)
    assert body["tally"]["plants"] == len(body["rows"]) >= 3
    assert "nominal" in text and (out / "robustness_map.png").stat().st_size > 0
    assert (out / "robustness_plants.png").stat().st_size > 0


# --------------------------------------------------------------------------- the report's labels and figures
def _rows_of(plants, rms=lambda i: 4e-5 * (1 + i % 7)) -> list[dict]:
    """Rows as the sweep makes them, without running: every seventh plant faulted."""
    return [{"name": p.name, "deviation": p.deviation, "rms_error_m": rms(i), "max_abs_error_m": 2 * rms(i),
             "saturated_fraction": 0.0, "faults": ["joint_velocity"] if i % 7 == 6 else [],
             "passed": i % 7 < 2, "failed_on": [] if i % 7 < 2 else ["rms"]} for i, p in enumerate(plants)]


def test_a_plants_label_reads_axis_by_axis_with_units():
    """Not "payload kg0 noise counts1 delay×deadline 0": each axis its name, value and unit."""
    from omni_hil.tools.robustness.report import format_table, plant_label

    cfg = make_config()
    rows = _rows_of(family.expand(cfg, family.FAMILIES["small"]))
    labels = [plant_label(r) for r in rows]
    assert labels[0] == "nominal" and "Coulomb 0×" in labels
    corner = next(lb for lb in labels if "payload" in lb)
    parts = corner.split(", ")
    assert parts[0].startswith("Coulomb ") and parts[0].endswith("×"), corner
    assert any(p in ("payload 0 g", "payload 50 g") for p in parts), corner
    assert any(p in ("noise σ 0 counts", "noise σ 1 count") for p in parts), corner
    assert any(p in ("reply late 0× deadline", "reply late 1× deadline") for p in parts), corner
    assert plant_label({"name": "our-unit", "deviation": {"emulator.mismatch.payload_kg": 0.02}}) == "our-unit"
    table = format_table(rows, Bounds())
    assert corner in table and "kg0" not in table


@pytest.mark.parametrize("name", ["small", "default"])
def test_the_figures_fit_their_canvas_with_no_empty_margin(name):
    """Nothing drawn past the figure's edge (the small map's title was cut at both ends),
    and no wide empty margin (the full map's right quarter was blank)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from omni_hil.tools.robustness.report import map_figure, plants_figure

    rows = _rows_of(family.expand(make_config(), family.FAMILIES[name]))
    for fig in (map_figure(plt, rows, Bounds(), f"default on family {name}"),
                plants_figure(plt, rows, Bounds(), f"default on family {name}")):
        fig.canvas.draw()
        w, h = fig.get_size_inches()
        box = fig.get_tightbbox(fig.canvas.get_renderer())
        try:
            assert box.x0 >= -0.01 and box.y0 >= -0.01 and box.x1 <= w + 0.01 and box.y1 <= h + 0.01, (box, w, h)
            assert max(box.x0, w - box.x1) < 0.06 * w and max(box.y0, h - box.y1) < 0.08 * h, (box, w, h)
        finally:
            plt.close(fig)
