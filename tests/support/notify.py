"""A stand-in for systemd's notify socket (sd_notify: READY=1, WATCHDOG=1, STOPPING=1)."""

from __future__ import annotations

import socket
import threading


class NotifyListener:
    """A stand-in for systemd's notify socket: reads every datagram as systemd does."""

    def __init__(self, path: str):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.1)
        self.messages: list[str] = []
        self._run = True
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while self._run:
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except socket.timeout:
                pass

    def text(self) -> str:
        return "\n".join(self.messages)

    def close(self) -> None:
        self._run = False
        self._thread.join()
        self.sock.close()
