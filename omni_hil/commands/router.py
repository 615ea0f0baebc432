"""``omni-hil router``: its command line; the router itself is omni_hil.tools.router."""

from __future__ import annotations

import argparse

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_OK, add_config_args

NAME = "router"
HELP = "the Zenoh router with users, passwords and access control (security.enabled)"
DESCRIPTION = (
    "The Zenoh router the daemon, the device side and ctl meet at when security.enabled: logins, "
    "access control by role (deny by default), optional TLS. Runs until SIGTERM; writes nothing. "
    "--print-config prints its Zenoh config (for zenohd -c) instead.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)
    p.add_argument("--print-config", action="store_true", help="print the router's Zenoh config (JSON, for zenohd -c) and exit")
    p.add_argument("--audit", action="store_true",
                   help="log every access-control decision, denied ones with the user (verbose: every message)")


def main(args: argparse.Namespace) -> int:
    from omni_hil.tools import router

    cfg = cli_args.config(args)
    if args.print_config:
        print(router.zenohd_config_text(cfg))
        return EXIT_OK
    return router.run(cfg, audit=args.audit)
