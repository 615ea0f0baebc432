"""Loading the configuration tree: YAML files (with ``extends``), ``--set`` overrides,
configs recorded in logs (with fields that moved since), and one-line errors."""

from __future__ import annotations

import copy
import difflib
import functools
import sys
import types
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from omni_hil.config.schema import ConfigError, EmulatorConfig, OmniConfig, installed_laws, law_class
from omni_hil.provenance import source_root


def _models_in(annotation: Any) -> list[tuple[type[BaseModel], bool]]:
    """The config classes a field's annotation holds, each with whether it is a list's item
    (``X | None``, ``Annotated[X, ...]``, ``list[X]``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [(annotation, False)]
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is list and args:
        return [(m, True) for m, _ in _models_in(args[0])]
    if origin in (typing.Union, types.UnionType, typing.Annotated):
        return [m for a in (args[:1] if origin is typing.Annotated else args) for m in _models_in(a)]
    return []


def _paths(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, field in model.model_fields.items():
        path = prefix + name
        out.append(path)
        for sub, listed in _models_in(field.annotation):
            out += ([f"{path}.0"] if listed else []) + _paths(sub, f"{path}.0." if listed else f"{path}.")
    return out


@functools.cache
def field_paths() -> tuple[str, ...]:
    """Every dotted path of the schema (a list's items as index 0: bridge.devices.0.joint_map),
    with the sections of the installed laws (controller.robust_adaptive.gamma)."""
    out = _paths(OmniConfig)
    for name in installed_laws():
        try:
            out += [f"controller.{name}"] + _paths(law_class(name).Config, f"controller.{name}.")
        except ValueError:      # a law that does not load: no paths of its own to suggest
            pass
    return tuple(dict.fromkeys(out))


def did_you_mean(dotted: str) -> str:
    """' (did you mean loop.rate_hz?)' for a path the schema lacks: each segment the
    schema does not know at its place replaced by the closest one there (difflib over
    field_paths), else a field of that name elsewhere (rate_hz: loop.rate_hz); '' for a
    known path or when nothing is close."""
    keys = moved_path(dotted).split(".")      # an old name's field is looked for at its new place
    paths = field_paths()
    known = set(paths)
    got: list[str] = []
    changed = False
    for i, k in enumerate(keys):
        norm = ".".join(["0" if g.isdigit() else g for g in got] + ["0" if k.isdigit() else k])
        if norm in known:
            got.append(k)
            continue
        here = ".".join("0" if g.isdigit() else g for g in got)
        children = {p.split(".")[i] for p in paths if p.count(".") >= i and p.startswith(here + "." if here else "")}
        close = difflib.get_close_matches(k, sorted(children), n=1, cutoff=0.6)
        if not close:
            break
        got.append(close[0])
        changed = True
    else:
        return f" (did you mean {'.'.join(got)}?)" if changed else ""
    if changed:      # the rest as typed: a suggestion only if that whole path is the schema's
        guess = got + keys[len(got):]
        norm = ".".join("0" if g.isdigit() else g for g in guess)
        return f" (did you mean {'.'.join(guess)}?)" if norm in known else ""
    named = [p for p in paths if p.endswith("." + keys[-1]) and "." not in keys[-1]]
    return f" (did you mean {named[0]}?)" if len(keys) == 1 and len(named) == 1 else ""


def _error_text(e: dict[str, Any]) -> tuple[str, str]:
    loc = ".".join(str(p) for p in e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "extra_forbidden" and loc:
        msg += did_you_mean(loc)
    return loc, msg


def format_validation_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc, msg = _error_text(e)
        parts.append(f"{loc or '<root>'}: {msg}")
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


def _set_path(data: dict[str, Any], dotted: str, value: Any, label: str) -> None:
    """Set a dotted path; a number indexes a list (bridge.devices.0.hd_device_name). label:
    how the override was given, for the error (--set a.b=1)."""
    keys = dotted.split(".")
    node: Any = data
    for k in keys[:-1]:
        if isinstance(node, list) and k.isdigit() and int(k) < len(node) and isinstance(node[int(k)], dict):
            node = node[int(k)]
        elif isinstance(node, dict) and isinstance(node.get(k), (dict, list)):
            node = node[k]
        else:
            raise ConfigError(f"{label}: {k} is not a section{did_you_mean(dotted)}")
    last = keys[-1]
    if isinstance(node, list):
        if not (last.isdigit() and int(last) < len(node)):
            raise ConfigError(f"{label}: {last} is not an index of that list")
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


def override_labels(items: list[str] | None, option: str = "--set") -> dict[str, str]:
    """Each override's key -> the option as given ('--set loop.rate_hz=-100'), for errors."""
    out = {}
    for item in items or []:
        key, _, _ = item.partition("=")
        out[key.strip()] = f"{option} {item}"
    return out


def _covers(key: str, loc: str) -> bool:
    """An override of key set what an error at loc is about (the field, or inside it)."""
    return bool(loc) and (loc == key or loc.startswith(key + "."))


def _blamed(err: ValidationError, base: dict[str, Any], overrides: dict[str, Any], labels: dict[str, str],
            source: str) -> str:
    """The errors, each after what made it: the override that set its field (--set
    loop.rate_hz=-100), else the file when the file alone has it too, else the overrides
    that reach into its section (all of them if none does: the combination is at fault)."""
    keys = {k: moved_path(k) for k in overrides}
    try:
        OmniConfig.model_validate(base)
        base_errors: set[tuple[str, str]] = set()
    except ValidationError as base_err:
        base_errors = {_error_text(e) for e in base_err.errors()}
    groups: dict[str, list[str]] = {}
    for e in err.errors():
        loc, msg = _error_text(e)
        by = [k for k, path in keys.items() if _covers(path, loc)]
        if not by:
            if (loc, msg) in base_errors:
                by = [source]
            else:
                by = [k for k, path in keys.items() if not loc or path.startswith(loc + ".")] or list(keys)
        who = ", ".join(b if b == source else labels[b] for b in by)
        groups.setdefault(who, []).append(f"{loc or '<root>'}: {msg}")
    return "; ".join(f"{who}: {'; '.join(errs)}" for who, errs in groups.items())


def config_from_dict(data: Any, overrides: dict[str, Any] | None = None, source: str = "<dict>",
                     labels: dict[str, str] | None = None) -> OmniConfig:
    """The validated config of data with the dotted-path overrides applied. labels: how
    each override was given (--set loop.rate_hz=-100); with them, an error an override
    made is put on it, not on source (the file); without, every error is source's."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections")
    base = copy.deepcopy(data)
    data = copy.deepcopy(data)
    overrides = overrides or {}
    if labels is not None:
        labels = {k: labels.get(k) or f"--set {k}={_shown(v)}" for k, v in overrides.items()}
    for dotted, value in overrides.items():
        if moved_path(dotted) != dotted:
            print(f"--set {dotted}: now {moved_path(dotted)}; set there", file=sys.stderr)
        _set_path(data, moved_path(dotted), value, labels[dotted] if labels else f"override {dotted}")
    try:
        return OmniConfig.model_validate(data)
    except ValidationError as err:
        if labels and overrides:
            raise ConfigError(_blamed(err, base, overrides, labels, source)) from None
        raise ConfigError(f"{source}: {format_validation_error(err)}") from None


def _shown(value: Any) -> str:
    """An override's value as one would type it after --set KEY=."""
    if isinstance(value, str):
        return value
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()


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


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None,
                labels: dict[str, str] | None = None) -> OmniConfig:
    """Read and validate a YAML config: a path, or the name of a shipped config
    (``config_path``); None means the default. The overrides are --set's: an error one of
    them made names it (``labels``, else --set KEY=VALUE), not the file. Raises ConfigError."""
    p = config_path(path) if path is not None else default_config_path()
    return config_from_dict(_read_yaml(p), overrides, source=str(p), labels=labels or {})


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


def with_overrides(cfg: OmniConfig, overrides: dict[str, Any], labels: dict[str, str] | None = None) -> OmniConfig:
    """A validated copy of cfg with dotted-path overrides applied; with labels (how the
    user gave them, --set ...), an error names the override that made it."""
    return config_from_dict(cfg.model_dump(mode="python"), overrides, source="<overrides>", labels=labels)


def emulator_or_default(cfg: OmniConfig) -> EmulatorConfig:
    """cfg's emulator section, else the shipped default's: the nominal plant a config
    without one (a real unit's) is designed, identified and compared against."""
    return cfg.emulator if cfg.emulator is not None else load_config("default").require("emulator")
