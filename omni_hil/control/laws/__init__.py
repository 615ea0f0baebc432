"""The control laws, behind one interface (``base.Law``), found by name through the
entry-point group ``omni_hil.laws`` (omni_hil.plugins), the built-in ones too:

    [project.entry-points."omni_hil.laws"]
    robust_adaptive = "omni_hil.control.laws.robust_adaptive:RobustAdaptive"

``controller.law: NAME`` selects one; ``controller.NAME`` is its section, validated by the
class's ``Config``; ``make(cfg)`` binds it to that section and the nominal model. Adding a
law: a package of your own (examples/law_plugin), no change here; check it with
omni_hil.testing.check_law."""

from __future__ import annotations

from omni_hil.config import ConfigError, OmniConfig
from omni_hil.config.schema import LawConfig, installed_laws, law_class
from omni_hil.control.laws.base import (
    NO_ESTIMATES, EstimateSpec, Estimates, Law, LawInput, LawOutput, NominalModel,
)

__all__ = ["EstimateSpec", "Estimates", "Law", "LawConfig", "LawInput", "LawOutput", "NO_ESTIMATES", "NominalModel",
           "installed_laws", "law_class", "make"]


def make(cfg: OmniConfig) -> Law:
    """The configured law, bound to its section and the nominal model. A law that refuses
    its config or the model (a ValueError from its constructor) is a ConfigError."""
    name = cfg.controller.law
    try:
        return law_class(name)(cfg.controller.section(), NominalModel.from_config(cfg))
    except ValueError as exc:
        raise ConfigError(f"controller.{name}: {exc}") from None
