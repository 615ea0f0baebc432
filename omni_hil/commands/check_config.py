"""``omni-hil check-config``: validate a config and print it as resolved (omni_hil.config)."""

from __future__ import annotations

import argparse

from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import EXIT_OK, add_config_args

NAME = "check-config"
HELP = "validate a config file and print it as resolved"
DESCRIPTION = (
    "Validate a config (the file, its extends and the --set overrides) and print the resolved tree as "
    "YAML; a bad one prints one line naming where the error came from and exits 2. Writes nothing.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_args(p)


def main(args: argparse.Namespace) -> int:
    import yaml

    cfg = cli_args.config(args)
    print(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), end="")
    return EXIT_OK
