"""Operator requests to a running daemon over Zenoh: status, enable, disable, reset."""

from __future__ import annotations

import json
from typing import Any

from omni_hil.runtime import security
from omni_hil.protocol import wire
from omni_hil.config import OmniConfig
from omni_hil.runtime.transport import query

COMMANDS = ("status", "enable", "disable", "reset")


class NoDaemon(RuntimeError):
    pass


def request(cfg: OmniConfig, cmd: str, timeout_s: float | None = None) -> dict[str, Any]:
    if cmd not in COMMANDS:
        raise ValueError(f"unknown ctl command {cmd!r}: expected one of {', '.join(COMMANDS)}")
    keys = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
    timeout_s = cfg.daemon.ctl_timeout_s if timeout_s is None else timeout_s
    raw = query(cfg.transport, keys.ctl, json.dumps({"cmd": cmd}).encode(), timeout_s,
                login=security.login(cfg, "operator"))
    if raw is None:
        hint = f" (or the router refused user {cfg.security.operator.user})" if cfg.security.enabled else ""
        raise NoDaemon(f"no daemon answered on {keys.ctl} within {timeout_s:g} s{hint}")
    return json.loads(raw)
