"""``omni-hil conformance``: its command line, a line per clause and its exit codes; the
clauses are omni_hil.tools.conformance."""

from __future__ import annotations

import argparse
import sys

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, add_config_args

NAME = "conformance"
HELP = ("play the controller against a running device side (emulator or bridge, no daemon): "
        "one row per clause of the contract")
DESCRIPTION = (
    "Play the controller against a running device side (omni-emulator or omni-bridge; no daemon may "
    "serve it meanwhile), with zero torques only, and check it against the wire contract: one PASS or "
    "FAIL line per clause; exit 1 if any fails. Writes nothing. About 8 s at 100 Hz.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)


def main(args: argparse.Namespace) -> int:
    from omni_hil.tools import conformance
    from omni_hil.runtime.transport import TransportError

    cfg = cli_args.config(args)
    print(f"conformance of the device side {cfg.transport.device_id} at {cfg.loop.rate_hz:g} Hz "
          f"(zero torques only; no daemon may serve this device meanwhile)", flush=True)
    try:
        rows = conformance.run(cfg, lambda c: print(f"{'PASS' if c.ok else 'FAIL'}  {c.name} — {c.detail}", flush=True))
    except TransportError as exc:
        print(f"omni-hil conformance: {exc}", file=sys.stderr)
        return EXIT_FAIL
    failed = sum(not c.ok for c in rows)
    print(f"{len(rows) - failed} of {len(rows)} clauses pass" + (f"; {failed} FAIL" if failed else ""))
    return EXIT_OK if failed == 0 else EXIT_FAIL
