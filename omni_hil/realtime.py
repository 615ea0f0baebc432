"""Process-level measures for a steadier loop.

``prepare_loop`` runs once, after start-up and before the first cycle: everything
allocated so far (modules, config, sessions) is moved out of the garbage collector's
reach with ``gc.freeze()``, so a collection scans only what the loop itself creates.
The loop allocates only acyclic tuples, freed by reference counting; the cyclic
collector still runs, but its passes stay short. The GIL switch interval is shortened
so that the loop and Zenoh's callback threads hand over quickly."""

from __future__ import annotations

import gc
import sys

# A thread that wants the GIL waits up to this long for the holder to yield it. The
# default 5 ms lets Zenoh's callback threads and the loop delay each other by whole
# milliseconds; 0.5 ms keeps the hand-off well inside a 1 kHz period.
GIL_SWITCH_INTERVAL_S = 0.0005


def prepare_loop() -> None:
    gc.collect()
    gc.freeze()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
