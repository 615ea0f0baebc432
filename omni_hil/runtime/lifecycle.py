"""One process lifecycle, written once for every process of the project (the daemon, the
emulator, the bridge, its pose check, the router): the login checked before anything opens,
SIGTERM and SIGINT turned into a stop request, the OS settings, the link, and what the
process leaves behind on its way out (its exit report), in the reverse order of set-up.

    with Process("omni-emulator") as proc:
        login = security.login(cfg, "device")       # a bad password fails here, nothing open
        proc.catch_signals(on_stop=emulator.request_stop)
        proc.os_settings(cfg, cfg.realtime.emulator_cpus)
        link = proc.link(cfg.transport, "device", login)
        proc.report(emulator.report)                # one JSON line on stdout, at exit
        emulator.serve(link)

Each ``proc.`` step registers its undoing; leaving the block undoes them last-in first-out
(link closed, signals restored), then prints the report, whatever the way out.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
from typing import Any, Callable

from omni_hil.config import EndpointsConfig, OmniConfig, TransportConfig
from omni_hil.runtime import realtime
from omni_hil.runtime.transport import Link, Side


class Process:
    def __init__(self, prog: str):
        self.prog = prog
        self.stop = threading.Event()        # set by SIGTERM/SIGINT once catch_signals ran
        self._undo = contextlib.ExitStack()
        self._report: Callable[[], dict[str, Any]] | None = None

    def __enter__(self) -> "Process":
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._undo.close()
        finally:
            if self._report is not None:
                print(json.dumps(self._report()), flush=True)

    def catch_signals(self, on_stop: Callable[[], None] | None = None, file_size_fails_writes: bool = False) -> None:
        """SIGTERM and SIGINT set ``stop`` (and call on_stop); with file_size_fails_writes a
        file-size limit (RLIMIT_FSIZE) fails the write instead of killing the process."""
        def handler(*_: object) -> None:
            self.stop.set()
            if on_stop is not None:
                on_stop()

        old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
        if file_size_fails_writes:
            old[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        self._undo.callback(lambda: [signal.signal(s, h) for s, h in old.items()])

    def os_settings(self, cfg: OmniConfig, cpus: list[int]) -> list[str]:
        """CPU placement, memory locking and SCHED_FIFO (``realtime``): one line per measure."""
        return realtime.apply_os_settings(cfg.realtime, cpus, self.prog)

    def link(self, tcfg: TransportConfig, side: Side, login: dict[str, Any] | None = None,
             endpoints: EndpointsConfig | None = None) -> Link:
        """An open Zenoh link, closed on the way out."""
        link = Link(tcfg, side, endpoints, login=login).open()
        self._undo.callback(link.close)
        return link

    def on_exit(self, undo: Callable[[], Any]) -> None:
        """Call ``undo`` on the way out (before what was set up earlier is undone)."""
        self._undo.callback(undo)

    def report(self, build: Callable[[], dict[str, Any]]) -> None:
        """At exit, whatever the way out: ``build()`` printed as one JSON line on stdout."""
        self._report = build

    def say(self, message: str) -> None:
        """One line on stderr, prefixed with the program's name."""
        print(f"{self.prog}: {message}", file=sys.stderr, flush=True)
