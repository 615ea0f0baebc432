"""What every control law must satisfy, checked in one call (for a law's own tests, a plugin's
too): ``check_law(LawClass, config)``.

1. Its config class is a pydantic model, frozen, refusing unknown keys.
2. The same inputs give the same outputs, bit for bit: two instances, and one instance run
   twice, over the same cycles; and stepping a state again gives what it gave the first
   time (a law does not change the state it was given, nor itself).
3. Its state round-trips through JSON bit-exact: every state, through ``state_to_dict``,
   orjson (as the recorder writes it) and ``state_from_dict``, steps on exactly as the
   original does; ``state_from_dict(None)`` is the initial state.
4. It reads no clock: time.time, monotonic, perf_counter, process_time, thread_time (and
   their _ns forms), time.sleep and datetime.now raise while the law runs, and an attempt
   fails the check even if the law caught it. (A law that bound one of them at import,
   ``from time import monotonic``, is not seen: do not.)
5. Its outputs are finite on random plausible inputs: joint angles within the device's
   limits, velocities, errors and reference derivatives of plausible size: three finite
   torques and r, a float condition number, a fault None or a string, as many finite
   estimates as its estimate_spec names, within its bounds where it has them.

A failure raises LawCheckError (an AssertionError) saying which clause and where.

Without a config, ``check_law`` builds one that runs the law (``default_config``):
configs/default.yaml with ``controller.law`` the law's name and its section, the default's
own or its ``Config`` built from its defaults. The law need not be installed.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import random
import struct
import time
from importlib.metadata import entry_points
from typing import Any, Iterator, NamedTuple

import orjson
from pydantic import BaseModel, ValidationError

from omni_hil import plugins
from omni_hil.config import ConfigError, OmniConfig, config_from_dict, load_config
from omni_hil.control.laws.base import LawInput, LawOutput, NominalModel


class LawCheckError(AssertionError):
    """A law broke one of the rules every law must keep (omni_hil.testing)."""


class LawCheckReport(NamedTuple):
    name: str
    cycles: int           # cycles run per pass
    faults: int           # of them, cycles on which the law reported a fault
    estimates: int        # how many estimates the law has


_CLOCKS = ("time", "time_ns", "monotonic", "monotonic_ns", "perf_counter", "perf_counter_ns", "process_time",
           "process_time_ns", "thread_time", "thread_time_ns", "sleep")


@contextlib.contextmanager
def no_clock(refused: list[str]) -> Iterator[None]:
    """While inside, reading a clock raises (and is appended to ``refused``)."""
    def refuse(what: str):
        def f(*_a: Any, **_k: Any) -> Any:
            refused.append(what)
            raise LawCheckError(f"{what} called while a law ran: a law reads no clock (its time is inp.t_s)")
        return f

    saved = {n: getattr(time, n) for n in _CLOCKS if hasattr(time, n)}
    real_datetime = datetime.datetime

    class _DateTime(real_datetime):  # type: ignore[misc, valid-type]
        now = staticmethod(refuse("datetime.now()"))
        utcnow = staticmethod(refuse("datetime.utcnow()"))
        today = staticmethod(refuse("datetime.today()"))

    for n in saved:
        setattr(time, n, refuse(f"time.{n}()"))
    datetime.datetime = _DateTime  # type: ignore[misc]
    try:
        yield
    finally:
        for n, f in saved.items():
            setattr(time, n, f)
        datetime.datetime = real_datetime  # type: ignore[misc]


def _config_class(law_class: type) -> type[BaseModel]:
    cfg_class = getattr(law_class, "Config", None)
    if not (isinstance(cfg_class, type) and issubclass(cfg_class, BaseModel)):
        raise LawCheckError(f"{law_class.__name__}.Config must be a pydantic model (omni_hil.config.schema.LawConfig)")
    mc = cfg_class.model_config
    if mc.get("extra") != "forbid" or not mc.get("frozen"):
        raise LawCheckError(f"{law_class.__name__}.Config must be frozen and forbid unknown keys "
                            f"(subclass omni_hil.config.schema.LawConfig)")
    return cfg_class


def law_name(law_class: type) -> str | None:
    """The name controller.law gives the law: that of its entry point in omni_hil.laws
    (the one naming this class, not loaded to find it), else its ``name``; None if neither."""
    target = f"{law_class.__module__}:{law_class.__qualname__}"
    for ep in entry_points(group=plugins.LAWS):
        if ep.value.replace(" ", "") == target:
            return ep.name
    name = getattr(law_class, "name", None)
    return name if isinstance(name, str) and name else None


@contextlib.contextmanager
def _registered(name: str, law_class: type) -> Iterator[None]:
    """While inside, controller.law ``name`` is law_class, installed or not (the config
    schema's cache of law classes holds it); as it was afterwards."""
    from omni_hil.config import schema

    cache = schema._LAW_CLASSES
    had, before = name in cache, cache.get(name)
    cache[name] = law_class
    try:
        yield
    finally:
        if had:
            cache[name] = before
        else:
            cache.pop(name, None)


def _needs(cfg_class: type[BaseModel], err: ValidationError) -> str:
    """What a Config needs that its defaults do not give: a value for each field without a
    default (with its type), and the defaults it refuses."""
    def typed(field: str) -> str:
        ann = cfg_class.model_fields[field].annotation if field in cfg_class.model_fields else None
        return field if ann is None else f"{field} ({ann.__name__ if isinstance(ann, type) else ann})"

    missing = [typed(".".join(map(str, e["loc"]))) for e in err.errors() if e["type"] == "missing"]
    bad = [f"{'.'.join(map(str, e['loc'])) or 'the model'}: {e['msg']}" for e in err.errors() if e["type"] != "missing"]
    return "; ".join(([f"a value for {', '.join(missing)}"] if missing else [])
                     + ([f"other defaults than these: {'; '.join(bad)}"] if bad else []))


def default_config(law_class: type) -> OmniConfig:
    """The config ``check_law`` uses when given none: configs/default.yaml with
    ``controller.law`` set to the law (``law_name``) and its section ``controller.NAME``: the
    default's own if it has one of this law's Config, else ``law_class.Config()`` built from
    its defaults. The law need not be installed: it is registered while the tree is
    validated, so the tree is for checking the law, not for a run (a run finds its law by
    its entry point). LawCheckError when the law has no name, or its Config cannot be built
    from its defaults (it says what the Config needs)."""
    cfg_class = _config_class(law_class)
    name = law_name(law_class)
    if name is None:
        raise LawCheckError(f"{law_class.__name__} has no name (the class attribute name, what controller.law "
                            f"gives it) and no entry point in {plugins.LAWS}")
    base = load_config()
    section = base.controller.section(name)
    if not isinstance(section, cfg_class):
        try:
            section = cfg_class()
        except ValidationError as err:
            raise LawCheckError(
                f"check_law({law_class.__name__}) without a config: {cfg_class.__name__} needs "
                f"{_needs(cfg_class, err)}; pass config= a {cfg_class.__name__}, a dict of it, or an OmniConfig "
                f"with the section controller.{name}") from None
    data = base.model_dump(mode="python")
    data["controller"] = {**data["controller"], "law": name, "step": "python", name: section.model_dump(mode="python")}
    with _registered(name, law_class):
        try:
            return config_from_dict(data, source=f"check_law({law_class.__name__})")
        except ConfigError as exc:
            raise LawCheckError(f"check_law({law_class.__name__}) without a config: {exc}") from None


def _resolve(law_class: type, config: Any, model: NominalModel | None) -> tuple[Any, NominalModel, OmniConfig]:
    """(the law's config, the nominal model, the tree giving the device limits and the rate)."""
    cfg_class = _config_class(law_class)
    if config is None:
        config = default_config(law_class)
    tree = config if isinstance(config, OmniConfig) else load_config()
    if isinstance(config, OmniConfig):
        name = law_name(law_class)
        config = config.controller.section(name)
        if config is None:
            raise LawCheckError(f"the config has no section controller.{name or '?'} (config=None: check_law builds "
                                f"one from the defaults, omni_hil.testing.default_config)")
    if isinstance(config, dict):
        config = cfg_class.model_validate(config)
    if not isinstance(config, cfg_class):
        raise LawCheckError(f"config: expected {cfg_class.__name__}, a dict of it or an OmniConfig, "
                            f"got {type(config).__name__}")
    return config, model or NominalModel.from_config(tree), tree


def random_inputs(tree: OmniConfig, model: NominalModel, n: int, seed: int = 0) -> list[LawInput]:
    """n plausible cycles: θ within the joint and elbow limits, |θ̇| ≤ 2 rad/s, |e| ≤ 2 cm,
    |ẋ_ref| ≤ 0.2 m/s, |ẍ_ref| ≤ 2 m/s² per axis, one period apart."""
    rng = random.Random(seed)
    d, dt = tree.device, 1.0 / tree.loop.rate_hz
    u = rng.uniform
    out = []
    while len(out) < n:
        q = tuple(u(lo, hi) for lo, hi in zip(d.joint_min_rad, d.joint_max_rad))
        if not d.elbow_min_rad <= q[2] - q[1] <= d.elbow_max_rad:
            continue
        x = model.forward(q)  # type: ignore[arg-type]
        e = (u(-0.02, 0.02), u(-0.02, 0.02), u(-0.02, 0.02))
        x_ref = (x[0] + e[0], x[1] + e[1], x[2] + e[2])
        out.append(LawInput(len(out) * dt, dt, q, tuple(u(-2.0, 2.0) for _ in range(3)), x, x_ref,  # type: ignore
                            tuple(u(-0.2, 0.2) for _ in range(3)), tuple(u(-2.0, 2.0) for _ in range(3)), e))
    return out


def _fingerprint(out: LawOutput, est: tuple, state_json: bytes) -> bytes:
    return (struct.pack("<7d", *out.torque_nm, *out.r, out.condition) + repr(out.fault).encode()
            + struct.pack(f"<{len(est)}d", *est) + state_json)


def _state_json(law: Any, state: Any, where: str) -> bytes:
    try:
        return orjson.dumps(law.state_to_dict(state))
    except TypeError as exc:
        raise LawCheckError(f"{where}: state_to_dict gives what JSON cannot hold ({exc})") from None


def _finite3(v: Any) -> bool:
    return len(v) == 3 and all(isinstance(x, float) and math.isfinite(x) for x in v)


class _Checker:
    """One law instance, run the way omni_hil.control.cycle runs it, every output checked."""

    def __init__(self, name: str, law: Any, refused: list[str]):
        self.name, self.law, self.refused = name, law, refused
        self.spec = law.estimate_spec()
        self.n_est = 0 if self.spec is None else len(self.spec.names)
        if self.spec is not None:
            for what in ("lower", "upper", "plant_fields"):
                v = getattr(self.spec, what)
                if v is not None and len(v) != self.n_est:
                    raise LawCheckError(f"{name}: estimate_spec.{what} has {len(v)} entries for {self.n_est} names")

    def cycle(self, k: int, state: Any, inp: LawInput) -> tuple[Any, LawOutput, bytes]:
        """(the next state, the output, its fingerprint); on some cycles safety 'limits'
        the command to ±0.05 N·m, so that hold_integrals runs too."""
        where = f"{self.name}, cycle {k}"
        res = self.law.step(state, inp)
        if not (isinstance(res, tuple) and len(res) == 2 and isinstance(res[1], tuple) and len(res[1]) == 4):
            raise LawCheckError(f"{where}: step must return (state, LawOutput)")
        new, out = res
        for field in ("torque_nm", "r"):
            if not _finite3(getattr(out, field)):
                raise LawCheckError(f"{where}: {field} must be three finite floats, got {getattr(out, field)!r} "
                                    f"on {inp}")
        if not isinstance(out.condition, float):
            raise LawCheckError(f"{where}: condition must be a float (NaN: none), got {out.condition!r}")
        if out.fault is not None and not isinstance(out.fault, str):
            raise LawCheckError(f"{where}: fault must be None or a string, got {out.fault!r}")
        if out.fault is None and k % 3 == 0:
            cmd = tuple(max(-0.05, min(0.05, t)) for t in out.torque_nm)
            new = self.law.hold_integrals(state, new, out, cmd, tuple(c != t for c, t in zip(cmd, out.torque_nm)))
        est = tuple(self.law.estimates(new))
        if len(est) != self.n_est or not all(isinstance(x, float) and math.isfinite(x) for x in est):
            raise LawCheckError(f"{where}: estimates must be {self.n_est} finite floats (estimate_spec), got {est!r}")
        spec = self.spec
        if spec is not None and spec.lower is not None and spec.upper is not None:
            if not all(lo <= x <= hi for lo, x, hi in zip(spec.lower, est, spec.upper)):
                raise LawCheckError(f"{where}: estimates {est} outside their bounds {spec.lower}..{spec.upper}")
        return new, out, _fingerprint(out, est, _state_json(self.law, new, where))

    def run(self, inputs: list[LawInput]) -> tuple[list[Any], list[bytes], list[LawOutput], list[bytes]]:
        """(the state before each cycle and its JSON then, the outputs, the fingerprints), from init()."""
        states, texts, outs, prints = [], [], [], []
        with no_clock(self.refused):
            state = self.law.init()
            for k, inp in enumerate(inputs):
                states.append(state)
                texts.append(_state_json(self.law, state, f"{self.name}, cycle {k}"))
                state, out, fp = self.cycle(k, state, inp)
                outs.append(out)
                prints.append(fp)
        return states, texts, outs, prints


def check_law(law_class: type, config: Any = None, model: NominalModel | None = None, *,
              cycles: int = 300, seed: int = 0) -> LawCheckReport:
    """Check the rules every law must keep (this module's docstring) on ``cycles`` random
    plausible cycles. ``config``: the law's config (an instance of law_class.Config or a
    dict of it), or an OmniConfig carrying its section (None: ``default_config``, the
    default tree running this law with its Config's defaults); ``model``: the nominal model
    (default: the tree's). Raises LawCheckError."""
    name = getattr(law_class, "name", law_class.__name__)
    config, model, tree = _resolve(law_class, config, model)
    inputs = random_inputs(tree, model, cycles, seed)
    refused: list[str] = []

    law = law_class(config, model)
    checker = _Checker(name, law, refused)
    states, texts, outs, prints = checker.run(inputs)

    # the same inputs, the same outputs: another instance, and this one again
    for label, other in (("a second instance", _Checker(name, law_class(config.model_copy(deep=True), model), refused)),
                         ("a second run", checker)):
        for k, (a, b) in enumerate(zip(prints, other.run(inputs)[3])):
            if a != b:
                raise LawCheckError(f"{name}: {label} on the same inputs differs at cycle {k}")

    # the state through JSON, and stepping a state again
    with no_clock(refused):
        if _state_json(law, law.state_from_dict(None), "state_from_dict(None)") != _state_json(law, law.init(), "init"):
            raise LawCheckError(f"{name}: state_from_dict(None) is not the initial state")
        for k, (state, text) in enumerate(zip(states, texts)):
            if _state_json(law, state, f"cycle {k}") != text:
                raise LawCheckError(f"{name}, cycle {k}: the step changed the state it was given (a state is immutable)")
            back = law.state_from_dict(orjson.loads(text))
            if _state_json(law, back, f"cycle {k}") != text:
                raise LawCheckError(f"{name}, cycle {k}: the state does not round-trip through JSON ({text[:200]!r})")
            for why, s in (("the same state, stepped again, steps differently", state),
                           ("the state read back from JSON steps differently: it does not round-trip bit-exact", back)):
                if checker.cycle(k, s, inputs[k])[2] != prints[k]:
                    raise LawCheckError(f"{name}, cycle {k}: {why}")
    if refused:
        raise LawCheckError(f"{name} read a clock: {', '.join(sorted(set(refused)))}")
    return LawCheckReport(name, cycles, sum(o.fault is not None for o in outs), checker.n_est)
