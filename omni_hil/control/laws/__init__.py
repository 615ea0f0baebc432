"""The control laws, one module each, behind one interface (``base.Law``).

``LAWS`` maps ``controller.law`` to its module; ``make(cfg)`` binds the configured one.
Adding a law: a module here with ``NAME`` and ``make(controller_cfg, kinematics_cfg)``,
its line in ``LAWS``, and its config class in config.py (one more optional section of
``ControllerConfig`` and its name in ``LawName``)."""

from __future__ import annotations

from omni_hil.config import OmniConfig
from omni_hil.control.laws import pd_gravity, robust_adaptive
from omni_hil.control.laws.base import Law, LawOutput

LAWS = {m.NAME: m for m in (robust_adaptive, pd_gravity)}

__all__ = ["LAWS", "Law", "LawOutput", "make"]


def make(cfg: OmniConfig) -> Law:
    return LAWS[cfg.controller.law].make(cfg.controller, cfg.kinematics)
