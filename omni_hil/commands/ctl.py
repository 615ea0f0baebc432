"""``omni-hil ctl``: its command line and the daemon's answer printed; the request itself is
omni_hil.tools.ctl."""

from __future__ import annotations

import argparse
import json
import sys

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, add_config_args, positive_seconds

NAME = "ctl"
HELP = "ask a running daemon: status, enable, disable, reset"
DESCRIPTION = (
    "Ask a running daemon (omni-hil run) over Zenoh: status, enable (arm: it runs once the arm is "
    "still), disable, reset (after a fault). Prints the daemon's JSON answer; writes nothing. Exit 1 "
    "if refused or if no daemon answered within --timeout (default daemon.ctl_timeout_s).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("request", choices=["status", "enable", "disable", "reset"])
    add_config_args(p)
    p.add_argument("--timeout", type=positive_seconds, metavar="S", help="wait at most S seconds for the answer")


def main(args: argparse.Namespace) -> int:
    from omni_hil.tools import ctl

    cfg = cli_args.config(args)
    try:
        reply = ctl.request(cfg, args.request, args.timeout)
    except ctl.NoDaemon as exc:
        print(f"omni-hil ctl: {exc}", file=sys.stderr)
        return EXIT_FAIL
    print(json.dumps(reply, indent=2, sort_keys=True))
    return EXIT_OK if reply.get("ok") else EXIT_FAIL
