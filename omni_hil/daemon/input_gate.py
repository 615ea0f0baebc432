"""Decides which state payloads reach the loop: decode, sequence order, gaps.

A payload that does not decode is rejected by its wire reason. While RUNNING, a state not
newer than the last (a duplicate, a reordered one, a second publisher) is rejected as
``old_seq`` and never answered; more than ``daemon.max_out_of_order_samples`` of them in
one run mean FAULT. Outside RUNNING a repeated or restarted sequence is just the device
talking. A state past a gap says how many never arrived. Time is passed in."""

from __future__ import annotations

from typing import NamedTuple

from omni_hil.protocol import wire


class Admitted(NamedTuple):
    msg: wire.StateMsg | None     # None: rejected
    reject: str | None            # the reason, when rejected
    gap: int                      # samples missing just before this one (counted while RUNNING)
    interval_ns: int | None       # since the previous admitted sample; None for the link's first
    out_of_order_fault: bool      # this rejection is one too many


class InputGate:
    def __init__(self, codec: wire.Codec, max_out_of_order: int):
        self.codec = codec
        self.max_out_of_order = max_out_of_order
        self.last_seq: int | None = None
        self.last_rx_ns = 0
        self.out_of_order = 0           # this run's

    def new_run(self) -> None:
        self.out_of_order = 0

    def link_up(self, now_ns: int, stale_ns: int) -> bool:
        return self.last_seq is not None and now_ns - self.last_rx_ns <= stale_ns

    def admit(self, payload: bytes, rx_ns: int, running: bool) -> Admitted:
        try:
            m = self.codec.decode_state(payload)
        except wire.WireError as exc:
            return Admitted(None, str(exc), 0, None, False)
        last = self.last_seq
        if last is not None and m.seq <= last and running:
            self.out_of_order += 1
            return Admitted(None, "old_seq", 0, None, self.out_of_order > self.max_out_of_order)
        gap = m.seq - last - 1 if last is not None and m.seq > last + 1 else 0
        interval = None if last is None else rx_ns - self.last_rx_ns
        self.last_seq, self.last_rx_ns = m.seq, rx_ns
        return Admitted(m, None, gap, interval, False)
