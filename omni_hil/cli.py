"""The ``omni-hil`` command: the top-level parser with --version, the commands of the registry
(omni_hil.commands.COMMANDS: each command's options, messages and exit codes are in its own
module there) and the one error path: a bad config or a refused login is one line on stderr
and exit 2. ``main(argv) -> exit code``."""

from __future__ import annotations

import argparse
import sys

from omni_hil import __version__, commands
from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-hil", description="PHANToM Omni hardware-in-the-loop controller")
    parser.add_argument("--version", action="version", version=f"omni-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in commands.COMMANDS:
        command.add_arguments(sub.add_parser(command.NAME, help=command.HELP, description=command.DESCRIPTION))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from omni_hil.config import ConfigError
    from omni_hil.runtime.security import SecurityError

    try:
        return commands.by_name(args.command).main(args)
    except ConfigError as exc:   # cli_args.config, and past it: --set on a log (replay), bench, derived configs
        return cli_args.config_error(f"omni-hil {args.command}", exc)
    except SecurityError as exc:
        print(f"omni-hil {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
