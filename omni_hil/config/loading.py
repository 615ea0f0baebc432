"""Loading the configuration tree: YAML files (with ``extends``), ``--set`` overrides,
configs recorded in logs (with fields that moved since), and one-line errors."""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from omni_hil.config.schema import ConfigError, EmulatorConfig, OmniConfig
from omni_hil.provenance import source_root

def format_validation_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"].removeprefix("Value error, ")
        parts.append(f"{loc}: {msg}")
    return "; ".join(parts)


# The configs shipped in the package (omni_hil/configs/, copied there from configs/ when the
# wheel is built: setup.py); a checkout reads its own configs/ instead.
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "configs"


def default_config_dir() -> Path:
    """configs/ of the source tree when running from a checkout, else the copy shipped in
    the package (omni_hil/configs)."""
    root = source_root()
    if root is not None and (root / "configs" / "default.yaml").is_file():
        return root / "configs"
    return SHIPPED_DIR


def default_config_path() -> Path:
    return default_config_dir() / "default.yaml"


def config_names() -> list[str]:
    """The shipped configs' names (default, real-omni, ...), as --config takes them."""
    return sorted(p.stem for p in default_config_dir().glob("*.yaml"))


def is_config_name(text: str) -> bool:
    """A bare name (no path separator, no .yaml/.yml suffix) names a shipped config."""
    return bool(text) and Path(text).name == text and not text.endswith((".yaml", ".yml"))


def config_path(path: str | Path) -> Path:
    """The file --config means: a name (str, is_config_name) is the shipped config of that
    name, anything else a path. Raises ConfigError for a name nothing ships."""
    if isinstance(path, Path) or not is_config_name(path):
        return Path(path)
    p = default_config_dir() / f"{path}.yaml"
    if not p.is_file():
        raise ConfigError(f"{path}: no shipped config of that name (shipped: {', '.join(config_names())}; "
                          f"a file needs a path, e.g. ./{path}.yaml)")
    return p


def _extended(p: Path, parent: str) -> Path:
    """The file ``extends: parent`` in p names: relative to p, else (a bare file name) the
    shipped config of that name, so a user's /etc/omni-hil/lab.yaml can extend default.yaml."""
    near = p.parent / parent
    if near.is_file() or Path(parent).name != parent:
        return near
    shipped = default_config_dir() / (parent if parent.endswith((".yaml", ".yml")) else f"{parent}.yaml")
    return shipped if shipped.is_file() else near


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set a dotted path; a number indexes a list (bridge.devices.0.hd_device_name)."""
    keys = dotted.split(".")
    node: Any = data
    for k in keys[:-1]:
        if isinstance(node, list) and k.isdigit() and int(k) < len(node) and isinstance(node[int(k)], dict):
            node = node[int(k)]
        elif isinstance(node, dict) and isinstance(node.get(k), (dict, list)):
            node = node[k]
        else:
            raise ConfigError(f"override {dotted}: {k} is not a section")
    last = keys[-1]
    if isinstance(node, list):
        if not (last.isdigit() and int(last) < len(node)):
            raise ConfigError(f"override {dotted}: {last} is not an index of that list")
        node[int(last)] = value
    else:
        node[last] = value


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """['a.b=1', 'c=[1,2]'] -> {'a.b': 1, 'c': [1, 2]}; values are parsed as YAML."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. loop.rate_hz=1000")
        try:
            out[key.strip()] = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML ({exc.__class__.__name__})") from None
    return out


def config_from_dict(data: Any, overrides: dict[str, Any] | None = None, source: str = "<dict>") -> OmniConfig:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections")
    data = copy.deepcopy(data)
    for dotted, value in (overrides or {}).items():
        if moved_path(dotted) != dotted:
            print(f"--set {dotted}: now {moved_path(dotted)}; set there", file=sys.stderr)
        _set_path(data, moved_path(dotted), value)
    try:
        return OmniConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{source}: {format_validation_error(err)}") from None


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_yaml(p: Path, chain: tuple[Path, ...] = ()) -> Any:
    """Parse a YAML file; a top-level ``extends: FILE`` (relative to it, else a shipped
    config: ``_extended``) is loaded first and this file's keys are merged over it, so a
    preset states only what it changes."""
    if p.resolve() in chain:
        raise ConfigError(f"{p}: 'extends' loops back to itself")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: not valid YAML{where}") from None
    if isinstance(data, dict):
        data = _moved(data, str(p), say=True)      # before the merge: this file's old name wins over its base's
    if isinstance(data, dict) and "extends" in data:
        data = dict(data)
        parent = data.pop("extends")
        if not isinstance(parent, str):
            raise ConfigError(f"{p}: extends: expected a file name")
        base_path = _extended(p, parent)
        base = _read_yaml(base_path, chain + (p.resolve(),))
        if not isinstance(base, dict):
            raise ConfigError(f"{base_path}: the top level must be a mapping of sections")
        data = _merge(base, data)
    return data


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> OmniConfig:
    """Read and validate a YAML config: a path, or the name of a shipped config
    (``config_path``); None means the default. Raises ConfigError."""
    p = config_path(path) if path is not None else default_config_path()
    return config_from_dict(_read_yaml(p), overrides, source=str(p))


def _fill(base: dict[str, Any], data: dict[str, Any], prefix: str = "") -> tuple[dict[str, Any], list[str]]:
    """data with every field it lacks taken from base, and the dotted paths so filled. In a
    list of sections (bridge.devices) each item is filled from base's first item. A section
    data sets to null stays null."""
    out, filled = dict(data), []
    for k, v in base.items():
        if k not in data:
            out[k] = copy.deepcopy(v)
            filled.append(prefix + k)
        elif isinstance(v, dict) and isinstance(data[k], dict):
            out[k], more = _fill(v, data[k], f"{prefix}{k}.")
            filled += more
        elif isinstance(v, list) and v and isinstance(v[0], dict) and isinstance(data[k], list):
            items = []
            for i, item in enumerate(data[k]):
                if isinstance(item, dict):
                    item, more = _fill(v[0], item, f"{prefix}{k}.{i}.")
                    filled += more
                items.append(item)
            out[k] = items
    return out, filled


# Fields that moved, old dotted path -> new: a recorded config, a user's file and a --set
# are read in today's shape (a file or a --set with an old name says so on stderr).
MOVED_FIELDS = {
    "emulator.watchdog_periods": "device.watchdog_periods",
    "sim.error_window_s": "loop.error_window_s",     # the daemon's summary reads it too, not only the sim
    "transport.emulator": "transport.device",     # the device side's endpoints, emulator or bridge
    "security.bridge": "security.device",         # the device side's identity, emulator or bridge
}


def moved_path(dotted: str) -> str:
    """Today's path of a dotted path that may name a moved field (or lie under one)."""
    for old, new in MOVED_FIELDS.items():
        if dotted == old or dotted.startswith(old + "."):
            return new + dotted[len(old):]
    return dotted


def _moved(data: dict[str, Any], source: str, say: bool = False) -> dict[str, Any]:
    """data with every moved field at its new place; a file that names both is refused."""
    data = copy.deepcopy(data)
    for old, new in MOVED_FIELDS.items():
        *osec, okey = old.split(".")
        node = data
        for k in osec:
            node = node.get(k) if isinstance(node, dict) else None
        if not isinstance(node, dict) or okey not in node:
            continue
        value = node.pop(okey)
        *nsec, nkey = new.split(".")
        target = data
        for k in nsec:
            target = target.setdefault(k, {}) if isinstance(target, dict) else target
        if not isinstance(target, dict):
            continue
        if nkey in target:
            raise ConfigError(f"{source}: {old} and {new} are the same field (it moved): keep only {new}")
        target[nkey] = value
        if say:
            print(f"{source}: {old} is now {new}; read there (rename it in the file)", file=sys.stderr)
    return data


def config_from_recorded(data: Any, source: str) -> tuple[OmniConfig, list[str]]:
    """The config a log recorded. A field that moved since is read at its new place
    (MOVED_FIELDS). A log written before a field existed lacks it: such fields take
    today's defaults (configs/default.yaml), and their dotted paths are returned so the
    reader can say so. Anything else wrong is a ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections")
    data = _moved(data, source)
    data, filled = _fill(_read_yaml(default_config_path()), data)
    return config_from_dict(data, source=source), filled


def with_overrides(cfg: OmniConfig, overrides: dict[str, Any]) -> OmniConfig:
    """A validated copy of cfg with dotted-path overrides applied."""
    return config_from_dict(cfg.model_dump(mode="python"), overrides, source="<overrides>")


def emulator_or_default(cfg: OmniConfig) -> EmulatorConfig:
    """cfg's emulator section, else the shipped default's: the nominal plant a config
    without one (a real unit's) is designed, identified and compared against."""
    return cfg.emulator if cfg.emulator is not None else load_config("default").require("emulator")
