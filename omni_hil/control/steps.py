"""Which control cycle runs (``controller.step``): the Python one (``cycle.ControlStep``,
the reference) or the same cycle compiled (``compiled.CompiledStep``, bit-identical)."""

from __future__ import annotations

from omni_hil.config import OmniConfig
from omni_hil.control.compiled import CompiledStep
from omni_hil.control.cycle import ControlStep


def make_step(cfg: OmniConfig) -> ControlStep:
    """The control cycle ``controller.step`` names."""
    return CompiledStep(cfg) if cfg.controller.step == "compiled" else ControlStep(cfg)
