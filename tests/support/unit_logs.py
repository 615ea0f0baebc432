"""Logs of a unit the controller does not know: the sim on a plant of its own, recorded with
the controller's config, as a daemon logs a run on a real arm (identify's and twin's input)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from device_emulator.plant import Plant
from omni_hil.config import OmniConfig, with_overrides
from omni_hil.recording.recorder import Recorder
from omni_hil.tools import sim


def log_on_plant(config: OmniConfig, plant: dict[str, Any], duration_s: float, out: Path) -> Path:
    """A run of `config` on the plant `config` with `plant`'s overrides (emulator.* fields),
    recorded with `config` as the recorded config (it does not know the plant); the log's path."""
    out.mkdir(parents=True)
    rec = Recorder(config, out, "run", "sim")
    try:
        sim.run(config, duration_s, recorder=rec, plant=Plant(with_overrides(config, plant)))
    finally:
        rec.close()
    (path,) = out.glob("*.mcap")
    return path
