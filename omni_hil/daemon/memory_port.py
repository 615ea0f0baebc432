"""The daemon's transport seam in memory, for in-process tests (as python-can's virtual
bus): a test puts state payloads with the receive time it chooses, asks ctl requests,
flips the device side's liveliness, and reads back every command and status put."""

from __future__ import annotations

import json
from typing import Callable


class MemoryPort:
    def __init__(self) -> None:
        self.commands: list[bytes] = []
        self.statuses: list[dict] = []
        self._requests: list[tuple[bytes, Callable[[bytes], None]]] = []
        self._on_state: Callable[[bytes, int], None] | None = None
        self._on_device: Callable[[bool], None] = lambda alive: None
        self.closed = False

    # ------------------------------------------------------------ the daemon's side
    def open(self, on_device: Callable[[bool], None]) -> "MemoryPort":
        self._on_device = on_device
        return self

    def receive_states(self, on_state: Callable[[bytes, int], None]) -> None:
        self._on_state = on_state

    def put_command(self, data: bytes) -> None:
        self.commands.append(data)

    def put_status(self, data: bytes) -> None:
        self.statuses.append(json.loads(data))

    def poll_ctl(self) -> tuple[bytes, Callable[[bytes], None]] | None:
        return self._requests.pop(0) if self._requests else None

    def close(self) -> None:
        self.closed = True

    # ------------------------------------------------------------ the test's side
    def state(self, payload: bytes, rx_ns: int) -> None:
        """Deliver one state payload, received at rx_ns, as the transport's thread would."""
        assert self._on_state is not None, "the daemon does not receive states yet"
        self._on_state(payload, rx_ns)

    def request(self, cmd: str) -> list[dict]:
        """Queue an operator request; the reply lands in the returned list when served."""
        replies: list[dict] = []
        self._requests.append((json.dumps({"cmd": cmd}).encode(), lambda data: replies.append(json.loads(data))))
        return replies

    def bridge(self, alive: bool) -> None:
        self._on_device(alive)
