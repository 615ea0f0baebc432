"""A tiny sd_notify client: READY, STATUS, WATCHDOG and STOPPING to systemd.

It does nothing outside systemd (no NOTIFY_SOCKET), and never raises: a lost
notification must not stop the control loop."""

from __future__ import annotations

import os
import socket
import time


class SdNotify:
    def __init__(self, env: dict[str, str] | None = None):
        env = dict(os.environ) if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        self._addr = ("\0" + addr[1:]) if addr.startswith("@") else addr
        self._sock: socket.socket | None = None
        if self._addr:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._sock.setblocking(False)
            except OSError:
                self._sock = None
        usec = env.get("WATCHDOG_USEC", "")
        self.watchdog_interval_s = int(usec) / 1e6 if usec.isdigit() and int(usec) > 0 else 0.0
        self._last_ping = 0.0
        self._ready = False

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def _send(self, text: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto(text.encode("utf-8"), self._addr)
            return True
        except OSError:  # full socket queue or no listener: never block the loop
            return False

    def ready(self, status: str = "") -> None:
        """Say READY once; a send that failed (full queue) is tried again on the next call."""
        if not self._ready and self._sock is not None:
            self._ready = self._send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, text: str) -> None:
        self._send(f"STATUS={text}")

    def stopping(self) -> None:
        self._send("STOPPING=1")

    def watchdog(self, now_s: float | None = None) -> None:
        """Ping at most every quarter of WatchdogSec; the caller pings only when its loop is healthy."""
        if self._sock is None or self.watchdog_interval_s <= 0.0:
            return
        now_s = time.monotonic() if now_s is None else now_s
        if now_s - self._last_ping >= self.watchdog_interval_s / 4:
            self._last_ping = now_s
            self._send("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
