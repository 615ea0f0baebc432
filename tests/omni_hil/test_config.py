import math
import typing

import pytest

from omni_hil.config import ConfigError, config_from_dict, load_config, parse_overrides, with_overrides
from tests.support import CONFIGS
from tests.support.cli import run_cli


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_default_and_presets_load(cfg):
    assert cfg.loop.rate_hz == 100.0
    assert cfg.loop.period_ns == 10_000_000
    assert cfg.physics_substeps == 10
    for name in ("paper.yaml", "baseline_pd.yaml"):
        load_config(CONFIGS / name)


def test_config_is_frozen(cfg):
    with pytest.raises(Exception):
        cfg.loop.rate_hz = 1000.0  # type: ignore[misc]


def test_paper_preset_has_the_printed_gains_exactly():
    p = load_config(CONFIGS / "paper.yaml")
    ra = p.controller.robust_adaptive
    assert p.controller.law == "robust_adaptive"
    assert ra.alpha_per_s == (40.0, 30.0, 20.0)
    assert ra.beta == (0.1, 0.1, 0.1) and ra.gamma_per_s == (0.1, 0.1, 0.1)
    assert ra.k == (0.12, 0.03, 0.02)
    assert ra.adaptation_gain == (2.0, 2.0)
    assert ra.torque_unit_nm == 1.0
    assert p.loop.rate_hz == 100.0
    assert p.emulator.initial_q_rad == (0.0, -0.26, -0.5)


def test_default_keeps_the_printed_gains_and_only_rescales_the_output():
    d = load_config(CONFIGS / "default.yaml").controller.robust_adaptive
    p = load_config(CONFIGS / "paper.yaml").controller.robust_adaptive
    assert d.model_copy(update={"torque_unit_nm": 1.0}) == p
    assert d.torque_unit_nm < 1.0


@pytest.mark.parametrize("dotted, value, path", [
    ("controller.robust_adaptive.alpha_per_s", [40, -1, 20], "controller.robust_adaptive.alpha_per_s.1"),
    ("loop.rate_hz", 0, "loop.rate_hz"),
    ("device.counts_per_rev", 1.5, "device.counts_per_rev"),
    ("controller.law", "magic", "controller.law"),
    ("emulator.plant.m2_kg", float("nan"), "emulator.plant.m2_kg"),
    ("safety.torque_limit_nm", [0.2, 0.3], "safety.torque_limit_nm"),
])
def test_bad_field_names_its_path(cfg, dotted, value, path):
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {dotted: value})
    msg = str(ei.value)
    assert path in msg and "\n" not in msg


def test_unknown_key_is_rejected(cfg):
    with pytest.raises(ConfigError, match=r"controller\.robust_adaptive\.gain_typo: Extra inputs"):
        with_overrides(cfg, {"controller.robust_adaptive.gain_typo": 1})


def test_cross_field_checks(cfg):
    with pytest.raises(ConfigError, match="phi_hat0_m"):
        with_overrides(cfg, {"controller.robust_adaptive.phi_hat0_m": [0.2, 0.13]})
    with pytest.raises(ConfigError, match="physics_dt_s"):
        with_overrides(cfg, {"emulator.physics_dt_s": 0.003})
    with pytest.raises(ConfigError, match="Nyquist"):
        with_overrides(cfg, {"estimator.cutoff_hz": 60})
    with pytest.raises(ConfigError, match="joint_min_rad"):
        with_overrides(cfg, {"device.joint_min_rad": [1.0, -0.6, -1.0]})
    with pytest.raises(ConfigError, match="initial_q_rad"):
        with_overrides(cfg, {"emulator.initial_q_rad": [0.0, -1.0, -0.5]})


def test_yaml_errors_and_extends(tmp_path):
    with pytest.raises(ConfigError, match=r"not valid YAML at line \d"):
        load_config(write(tmp_path, "loop:\n  rate_hz: [1,\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="loops back"):
        load_config(write(tmp_path, "extends: c.yaml\n"))
    base = write(tmp_path, (CONFIGS / "default.yaml").read_text(), "base.yaml")
    child = write(tmp_path, f"extends: {base.name}\nloop:\n  rate_hz: 1000.0\n", "child.yaml")
    c = load_config(child)
    assert c.loop.rate_hz == 1000.0 and c.device.counts_per_rev == 15000


def test_overrides_parse_as_yaml():
    assert parse_overrides(["loop.rate_hz=1000", "a.b=[1, 2]"]) == {"loop.rate_hz": 1000, "a.b": [1, 2]}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_overrides(["loop.rate_hz"])


@pytest.mark.process
def test_cli_bad_config_exits_2_with_one_line_and_writes_nothing(tmp_path):
    bad = write(tmp_path, f"extends: {CONFIGS / 'default.yaml'}\nloop:\n  rate_hz: -5\n")
    out = tmp_path / "out"
    res = run_cli("omni_hil.cli", "sim", "--config", str(bad), "--duration", "1", "--out", str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "loop.rate_hz" in lines[0] and "greater than 0" in lines[0]
    assert not out.exists()


@pytest.mark.process
def test_cli_bad_usage_is_clear(tmp_path):
    res = run_cli("omni_hil.cli", "sim", "--duration", "-3")
    assert res.returncode == 2 and "positive number of seconds" in res.stderr
    res = run_cli("omni_hil.cli", "sim", "--set", "nokey")
    assert res.returncode == 2 and "KEY=VALUE" in res.stderr


@pytest.mark.process
@pytest.mark.parametrize("module,args,says", [
    ("omni_hil.cli", ["frobnicate"], "invalid choice: 'frobnicate'"),
    ("omni_hil.cli", ["ctl", "frobnicate"], "invalid choice: 'frobnicate'"),
    ("omni_hil.cli", ["replay", "/nonexistent.mcap"], "/nonexistent.mcap: no such file"),
    ("omni_hil.cli", ["analyze", "configs/default.yaml"], "not an omni-hil log"),
    ("omni_hil.cli", ["sim", "--config", "/nonexistent.yaml"], "/nonexistent.yaml: cannot read"),
    ("omni_hil.cli", ["sim", "--set", "nosuch.section=1"], "nosuch is not a section"),
    ("omni_hil.cli", ["run", "--duration", "abc"], "not a number: 'abc'"),
    ("omni_hil.cli", ["router"], "security.enabled is false"),
    ("device_emulator.cli", ["--mode", "fast"], "invalid choice: 'fast'"),
    ("device_emulator.cli", ["--set", "emulator.mode=warp"], "emulator.mode: Input should be"),
])
def test_bad_command_lines_exit_2_with_the_reason_and_no_traceback(module, args, says):
    res = run_cli(module, *args, timeout=60)
    assert res.returncode == 2, res.stderr
    assert says in res.stderr.strip().splitlines()[-1]
    assert "Traceback" not in res.stderr


@pytest.mark.process
def test_check_config_prints_resolved_tree():
    res = run_cli("omni_hil.cli", "check-config", "--set", "loop.rate_hz=250")
    assert res.returncode == 0 and "rate_hz: 250.0" in res.stdout
    assert not math.isnan(float(res.stdout.split("rate_hz:")[1].split()[0]))


def test_realtime_measures_apply_or_say_why(cfg, capsys):
    import os

    from omni_hil.runtime import realtime

    rt = cfg.realtime.model_copy(update={"sched_fifo_priority": 0, "lock_memory": False})
    cpu = sorted(os.sched_getaffinity(0))[0]
    before = os.sched_getaffinity(0)
    try:
        notes = realtime.apply_os_settings(rt, [cpu], "test")
        assert os.sched_getaffinity(0) == {cpu} and "pinned" in notes[0]
        notes = realtime.apply_os_settings(rt, [10_000], "test")   # no such CPU
        assert "refused" in notes[0] and "refused" in capsys.readouterr().err
    finally:
        os.sched_setaffinity(0, before)


# ---------------------------------------------------------------- every field, generically
def _leaf_fields(model=None, prefix=""):
    """(dotted path, FieldInfo) of every leaf field of the config tree."""
    import typing

    from pydantic import BaseModel

    from omni_hil.config import ControllerConfig, OmniConfig
    from omni_hil.config.schema import installed_laws, law_class

    model = model or OmniConfig
    if model is ControllerConfig:     # the sections: each installed law's own config class
        for law in installed_laws():
            yield from _leaf_fields(law_class(law).Config, f"{prefix}{law}.")
    for name, info in model.model_fields.items():
        ann = info.annotation
        sub = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        if sub is None:   # Optional[Model]
            sub = next((a for a in typing.get_args(ann) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if sub is not None:   # a list of models (bridge.devices) is addressed by index
            index = "0." if typing.get_origin(ann) is list else ""
            yield from _leaf_fields(sub, f"{prefix}{name}.{index}")
        else:
            yield f"{prefix}{name}", info


LEAVES = list(_leaf_fields())


def _present(cfg, dotted):
    node = cfg.model_dump(mode="json")
    for k in dotted.split("."):
        if isinstance(node, list) and k.isdigit() and int(k) < len(node):
            node = node[int(k)]
        elif not isinstance(node, dict) or k not in node:
            return False
        else:
            node = node[k]
    return True


def _takes_a_mapping(info) -> bool:
    ann = info.annotation
    return typing.get_origin(ann) is dict or any(typing.get_origin(a) is dict for a in typing.get_args(ann))


@pytest.mark.parametrize("dotted, info", LEAVES, ids=[d for d, _ in LEAVES])
def test_every_field_of_the_wrong_type_names_its_path_in_one_line(cfg, dotted, info):
    if not _present(cfg, dotted):
        pytest.skip(f"{dotted} is not in the default config (a section left out)")
    wrong = ["not", "a mapping"] if _takes_a_mapping(info) else {"not": "a value"}   # sim.plant_config is one
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {dotted: wrong})
    msg = str(ei.value)
    assert dotted in msg and "\n" not in msg, msg


def _violations(info):
    """Values just past each bound of a scalar numeric field."""
    import annotated_types as at

    out = []
    for m in info.metadata:
        if isinstance(m, at.Gt):
            out.append(m.gt)
        elif isinstance(m, at.Ge):
            out.append(m.ge - 1 if isinstance(m.ge, int) else m.ge - 1e-3)
        elif isinstance(m, at.Lt):
            out.append(m.lt)
        elif isinstance(m, at.Le):
            out.append(m.le + 1 if isinstance(m.le, int) else m.le + 1e-3)
    return out


BOUNDED = [(d, v) for d, info in LEAVES for v in _violations(info)]


def test_bounds_are_checked_on_enough_fields():
    assert len({d for d, _ in BOUNDED}) >= 40, sorted({d for d, _ in BOUNDED})


@pytest.mark.parametrize("dotted,value", BOUNDED)
def test_every_bound_is_enforced_with_its_path(cfg, dotted, value):
    if not _present(cfg, dotted):
        pytest.skip(f"{dotted} is not in the default config")
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {dotted: value})
    msg = str(ei.value)
    assert dotted in msg and "\n" not in msg, msg


@pytest.mark.parametrize("dotted", [d for d, info in LEAVES if info.annotation is float])
def test_every_float_refuses_nan(cfg, dotted):
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {dotted: float("nan")})
    assert dotted in str(ei.value)


@pytest.mark.parametrize("unit", sorted(p.name for p in CONFIGS.glob("*.service")))
def test_every_systemd_unit_starts_a_command_line_the_cli_accepts(unit):
    import shlex

    from omni_hil import cli, commands

    text = (CONFIGS / unit).read_text()
    exec_start = next(line.split("=", 1)[1] for line in text.splitlines() if line.startswith("ExecStart="))
    argv = shlex.split(exec_start.replace("%i", "omni0"))
    assert argv[0].startswith("/opt/omni-hil/.venv/bin/")
    if argv[0].endswith("/omni-hil"):
        args = cli.build_parser().parse_args(argv[1:])
        assert args.command in {c.NAME for c in commands.COMMANDS} and args.config == "/etc/omni-hil/omni0.yaml"
        assert "Type=notify" in text and "WatchdogSec=" in text   # both send READY and ping the watchdog
    elif argv[0].endswith("/omni-bridge"):
        from omni_bridge import cli as bridge_cli

        args = bridge_cli.build_parser().parse_args(argv[1:])
        assert args.config == "/etc/omni-hil/omni0.yaml" and not args.check_pose
        assert "Type=notify" in text and "WatchdogSec=" in text   # READY once the servo loop runs, pinged
    else:
        assert argv[0].endswith("/omni-emulator") and "--config" in argv


def test_a_config_names_only_the_law_it_uses(cfg):
    from omni_hil.control import laws

    data = cfg.model_dump(mode="python")
    data["controller"] = {"law": "pd_gravity", "pd_gravity": data["controller"]["pd_gravity"]}
    only_pd = config_from_dict(data)
    assert only_pd.controller.robust_adaptive is None and laws.make(only_pd).init() is None
    assert only_pd.controller.section() == cfg.controller.pd_gravity and set(only_pd.controller.sections()) == {"pd_gravity"}
    data["controller"] = {"law": "robust_adaptive", "pd_gravity": data["controller"]["pd_gravity"]}
    with pytest.raises(ConfigError, match="needs the section controller.robust_adaptive"):
        config_from_dict(data)
    data["controller"] = {"law": "pd_gravity", "pd_gravity": data["controller"]["pd_gravity"], "robust_adaptive": None}
    assert config_from_dict(data).controller.sections().keys() == {"pd_gravity"}   # as logs recorded an absent one


def test_the_built_in_laws_come_through_their_entry_points():
    from omni_hil import plugins
    from omni_hil.config.schema import installed_laws, law_class
    from omni_hil.control.laws import Law, pd_gravity, robust_adaptive

    assert {"robust_adaptive", "pd_gravity"} <= set(installed_laws())
    assert plugins.find(plugins.LAWS, "robust_adaptive").value == "omni_hil.control.laws.robust_adaptive:RobustAdaptive"
    for module in (robust_adaptive, pd_gravity):
        cls = law_class(module.NAME)
        assert issubclass(cls, Law) and cls.name == module.NAME and cls.__module__ == module.__name__


def test_an_unknown_law_is_one_line_naming_the_installed_ones(cfg):
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {"controller.law": "magic"})
    msg = str(ei.value)
    assert "\n" not in msg and "controller.law: no control law named 'magic' is installed" in msg
    assert "(installed: " in msg and "pd_gravity" in msg and "robust_adaptive" in msg


def test_the_controller_refuses_keys_that_are_no_installed_law(cfg):
    with pytest.raises(ConfigError, match=r"controller\.robust_adaptiv: Extra inputs are not permitted"):
        with_overrides(cfg, {"controller.robust_adaptiv": {"k": [1, 1, 1]}})


LAW_SOURCE = """
    from pydantic import BaseModel, ConfigDict
    from omni_hil.control.laws import Law, LawConfig, LawOutput

    class TestLawConfig(LawConfig):
        gain: float

    class LooseConfig(BaseModel):           # a plugin's class that would let unknown keys in
        gain: float

    class TestLaw(Law):
        Config = TestLawConfig
        name = "test_law"

        def step(self, state, inp):
            return None, LawOutput(tuple(self.config.gain * e for e in inp.e_m), (0.0, 0.0, 0.0), float("nan"), None)

    class LooseLaw(TestLaw):
        Config = LooseConfig

    class NoConfig:
        pass

    raise_on_import = False
"""


def test_a_plugin_law_section_is_validated_by_its_own_class(cfg, tmp_path, monkeypatch):
    from omni_hil.control import laws
    from omni_hil.control.cycle import ControlStep, Sample
    from tests.support.laws import install_law

    install_law(tmp_path, monkeypatch, "test_law", "omni_hil_test_law", LAW_SOURCE, "TestLaw")
    c = with_overrides(cfg, {"controller": {"law": "test_law", "test_law": {"gain": 2}}})
    assert c.controller.test_law.gain == 2.0 and type(c.controller.section()).__name__ == "TestLawConfig"
    assert set(c.controller.model_dump(mode="json")) == {"law", "step", "test_law"}
    assert type(laws.make(c)).__name__ == "TestLaw"
    _, cmd, d = ControlStep(c).step(None, Sample(0, 0, (0, -620, -1194)))
    assert d.phi_hat_m == ()                  # no estimates
    for bad, where in (({"gain": "x"}, "controller.test_law.gain: Input should be a valid number"),
                       ({"gain": 1, "typo": 1}, "controller.test_law.typo: Extra inputs are not permitted"),
                       ({}, "controller.test_law.gain: Field required")):
        with pytest.raises(ConfigError, match=where):
            with_overrides(c, {"controller.test_law": bad})
    # another config may still name the built-in law and carry the plugin's section, validated
    with pytest.raises(ConfigError, match="controller.test_law.gain"):
        with_overrides(cfg, {"controller.test_law": {"gain": "x"}})


def test_a_plugin_config_class_that_allows_extras_still_refuses_them(cfg, tmp_path, monkeypatch):
    from tests.support.laws import install_law

    install_law(tmp_path, monkeypatch, "loose", "omni_hil_loose_law", LAW_SOURCE, "LooseLaw")
    with pytest.raises(ConfigError, match=r"controller\.loose\.typo: Extra inputs are not permitted"):
        with_overrides(cfg, {"controller": {"law": "loose", "loose": {"gain": 1, "typo": 2}}})


@pytest.mark.parametrize("attr, source, message", [
    ("NoConfig", LAW_SOURCE, "has no config class"),
    ("TestLaw", LAW_SOURCE.replace("raise_on_import = False", "raise RuntimeError('broken plugin')"),
     "is installed but does not load: RuntimeError: broken plugin"),
])
def test_a_broken_plugin_is_a_one_line_config_error(cfg, tmp_path, monkeypatch, attr, source, message):
    from tests.support.laws import install_law

    install_law(tmp_path, monkeypatch, "broken", "omni_hil_broken_law", source, attr)
    with pytest.raises(ConfigError) as ei:
        with_overrides(cfg, {"controller": {"law": "broken", "broken": {"gain": 1}}})
    assert message in str(ei.value) and "\n" not in str(ei.value) and "controller.law" in str(ei.value)


@pytest.mark.process
def test_a_real_device_config_has_no_emulator_section_and_only_its_consumers_mind():
    real = load_config(CONFIGS / "real-omni.yaml")
    assert real.emulator is None and real.bridge is not None
    with pytest.raises(ConfigError, match="no emulator section"):
        real.require("emulator")
    res = run_cli("device_emulator.cli", "--config", str(CONFIGS / "real-omni.yaml"))
    assert res.returncode == 2 and "no emulator section" in res.stderr and "Traceback" not in res.stderr
    res = run_cli("omni_hil.cli", "check-config", "--config", str(CONFIGS / "real-omni.yaml"))
    assert res.returncode == 0 and "emulator: null" in res.stdout


def test_the_device_sides_renamed_sections_are_read_at_their_new_place_with_a_note(tmp_path, capsys):
    """transport.emulator -> transport.device and security.bridge -> security.device: a lab's
    file with the old names still loads (its values win over the base's), and says so."""
    p = write(tmp_path, f"extends: {CONFIGS / 'default.yaml'}\n"
                        "transport:\n  emulator: {connect: [], listen: ['tcp/127.0.0.1:7999']}\n"
                        "security:\n  bridge: {user: lab-dev, password_file: d.pw, cert_file: d.pem, key_file: d.key}\n")
    c = load_config(p, parse_overrides(["transport.emulator.connect=['tcp/127.0.0.1:7001']"]))
    assert c.transport.device.listen == ["tcp/127.0.0.1:7999"] and c.transport.device.connect == ["tcp/127.0.0.1:7001"]
    assert c.security.device.user == "lab-dev"
    err = capsys.readouterr().err
    assert "transport.emulator is now transport.device" in err and "security.bridge is now security.device" in err
    assert "--set transport.emulator.connect: now transport.device.connect" in err


def test_a_file_with_both_the_old_and_the_new_name_of_a_field_is_refused(tmp_path):
    p = write(tmp_path, f"extends: {CONFIGS / 'default.yaml'}\n"
                        "transport:\n  emulator: {connect: [], listen: []}\n  device: {connect: [], listen: []}\n")
    with pytest.raises(ConfigError, match="transport.emulator and transport.device are the same field"):
        load_config(p)


def test_a_recorded_config_older_than_a_field_inside_a_list_of_sections_still_loads(cfg):
    """A log recorded before bridge.devices[].joint_map.frame_offset_mm (and the bridge's
    limits) existed: the fields take today's defaults, item by item, and are named."""
    from omni_hil.config import config_from_recorded

    old = cfg.model_dump(mode="json")
    for k in ("rated_force_lever_m", "peak_time_s"):
        del old["bridge"][k]
    old["bridge"]["devices"] = [dict(old["bridge"]["devices"][0]), dict(old["bridge"]["devices"][0], device_id="omni1")]
    for d in old["bridge"]["devices"]:
        d["joint_map"] = {k: v for k, v in d["joint_map"].items() if k != "frame_offset_mm"}
    old["emulator"] = None                     # a section the log set to null stays null
    c, filled = config_from_recorded(old, "old log")
    assert c.bridge.devices[1].joint_map.frame_offset_mm == cfg.bridge.devices[0].joint_map.frame_offset_mm
    assert c.bridge.devices[1].device_id == "omni1" and c.emulator is None
    assert set(filled) == {"bridge.rated_force_lever_m", "bridge.peak_time_s", "bridge.devices.0.joint_map.frame_offset_mm",
                           "bridge.devices.1.joint_map.frame_offset_mm"}


def test_a_config_without_sim_and_emulator_sections_serves_the_daemon_and_the_bridge(tmp_path, capsys):
    """Sections by consumer: the daemon and the bridge never read ``sim`` or ``emulator``, so
    a real unit's config written without them (no extends) is valid, and the daemon's core
    runs on it; the sim's fields then take their defaults."""
    import yaml

    from omni_hil import cli
    from omni_hil.daemon.core import DaemonCore

    data = yaml.safe_load((CONFIGS / "default.yaml").read_text())
    del data["sim"], data["emulator"]
    p = write(tmp_path, yaml.safe_dump(data))
    c = load_config(p)
    assert c.emulator is None and c.bridge is not None and c.loop.error_window_s == 20.0
    assert c.sim.plant == "emulator" and c.sim.command_delay_periods == 0.0
    DaemonCore(c)
    assert cli.main(["check-config", "--config", str(p)]) == 0
    assert "emulator: null" in capsys.readouterr().out


def test_the_error_window_moved_from_sim_to_loop_and_an_old_file_says_so(tmp_path, capsys):
    p = write(tmp_path, f"extends: {CONFIGS / 'default.yaml'}\nsim:\n  error_window_s: 5.0\n")
    assert load_config(p).loop.error_window_s == 5.0
    assert "sim.error_window_s is now loop.error_window_s" in capsys.readouterr().err
