"""The one config factory of the tests, and the overrides for this shared machine's stalls."""

from __future__ import annotations

from omni_hil.config import OmniConfig, load_config, with_overrides

from . import CONFIGS


def make_config(base: OmniConfig | None = None, /, **dotted) -> OmniConfig:
    """``base`` (configs/default.yaml when None) with overrides given as keywords: a keyword
    ``section__field`` sets ``section.field`` (a dotted key, passed as ``**{"a.b": v}``,
    is taken as it is)."""
    if base is None:
        base = load_config(CONFIGS / "default.yaml")
    return with_overrides(base, {k.replace("__", "."): v for k, v in dotted.items()})


# This shared test machine stalls a vCPU for 10-40 ms about once a minute (measured with
# bare sleep loops; neither SCHED_FIFO nor mlockall helps). Tests whose subject is not
# staleness run with a threshold above such stalls; the stale test keeps the default.
# For tests whose subject is not timing: this VM's stalls (tens of ms) must not fault them,
# on either side: the daemon's staleness and miss count, and the device's watchdog (a stall
# makes the newest command answer a state older than watchdog_periods).
TOLERANT = {"daemon__stale_after_periods": 20.0, "daemon__max_consecutive_misses": 1000,
            "device__watchdog_periods": 20.0}
