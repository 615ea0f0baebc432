"""Process-level measures for a steadier loop.

``prepare_loop`` runs once, after start-up and before the first cycle: everything
allocated so far (modules, config, sessions) is moved out of the garbage collector's
reach with ``gc.freeze()``, so a collection scans only what the loop itself creates.
The loop allocates only acyclic tuples, freed by reference counting; the cyclic
collector still runs, but its passes stay short. The GIL switch interval
(``realtime.gil_switch_interval_s``) is shortened so that the loop and Zenoh's callback
threads hand over quickly."""

from __future__ import annotations

import ctypes
import gc
import os
import sys

from omni_hil.config import RealtimeConfig


def prepare_loop(rcfg: RealtimeConfig) -> None:
    """A thread that wants the GIL waits up to ``gil_switch_interval_s`` for the holder to
    yield it: Python's 5 ms lets Zenoh's callback threads and the loop delay each other by
    whole milliseconds."""
    gc.collect()
    gc.freeze()
    sys.setswitchinterval(rcfg.gil_switch_interval_s)


MCL_CURRENT, MCL_FUTURE = 1, 2


def apply_os_settings(rcfg: RealtimeConfig, cpus: list[int], who: str) -> list[str]:
    """Affinity, memory locking and SCHED_FIFO, each only if configured. Returns one line
    per measure (applied, or refused and why); refusals are also printed to stderr."""
    notes: list[str] = []

    def refused(what: str, exc: BaseException, hint: str) -> None:
        msg = f"{who}: {what} refused ({exc.__class__.__name__}: {exc}); {hint}; going on without it"
        print(msg, file=sys.stderr, flush=True)
        notes.append(msg)

    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
            notes.append(f"{who}: pinned to CPUs {sorted(os.sched_getaffinity(0))}")
        except (OSError, ValueError) as exc:
            refused(f"CPU affinity {cpus}", exc, "check the CPU numbers against nproc")
    if rcfg.lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            refused("mlockall", OSError(err, os.strerror(err)), "raise RLIMIT_MEMLOCK (LimitMEMLOCK=infinity in the unit)")
        else:
            notes.append(f"{who}: memory locked")
    if rcfg.sched_fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rcfg.sched_fifo_priority))
            notes.append(f"{who}: SCHED_FIFO priority {rcfg.sched_fifo_priority}")
        except (OSError, PermissionError) as exc:
            refused(f"SCHED_FIFO priority {rcfg.sched_fifo_priority}", exc,
                    "needs CAP_SYS_NICE or LimitRTPRIO in the unit")
    return notes
