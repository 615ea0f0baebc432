"""Who may do what on the device's keys, and the router that enforces it.

With ``security.enabled`` every process is a Zenoh client of one router and logs in with a
user and password (Zenoh's usrpwd authentication: a challenge, the password never crosses
the wire). The router's access control denies by default and allows, on
``<key_prefix>/<device_id>/...``:

  controller  puts command and status; receives state; answers ctl; its liveliness token
  bridge      puts state; receives command; its liveliness token
  operator    asks ctl (status, enable, disable, reset); receives state, command, status

Declarations (subscribers, queryables, liveliness watches) are allowed to every known
user, so that routing works; data and requests only as above. Anyone else cannot log in.

``router_config`` builds the router's whole Zenoh config from the omni-hil config, for
``omni-hil router`` (a Zenoh router in this package) or for zenohd
(``omni-hil router --print-config``). ``credentials`` reads a process's own password.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from . import wire
from .config import OmniConfig

ROLES = ("controller", "bridge", "operator")


class SecurityError(RuntimeError):
    """A password or users file that cannot be used. str() is one line."""


def resolve(path_text: str) -> Path:
    """A relative credentials path is looked up in $CREDENTIALS_DIRECTORY (systemd's
    LoadCredential=) when it is set, else in the working directory."""
    p = Path(path_text)
    base = os.environ.get("CREDENTIALS_DIRECTORY")
    return p if p.is_absolute() or not base else Path(base) / p


def _read_password(field: str, path_text: str) -> str:
    path = resolve(path_text)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SecurityError(f"{field}: cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise SecurityError(f"{field}: {path} is empty")
    return lines[0].strip()


def credentials(cfg: OmniConfig, role: str) -> tuple[str, str] | None:
    """(user, password) for this process's role, or None with security off."""
    if not cfg.security.enabled:
        return None
    ident = getattr(cfg.security, role)
    return ident.user, _read_password(f"security.{role}.password_file", ident.password_file)


def _users_file(cfg: OmniConfig) -> Path:
    path = resolve(cfg.security.router.users_file)
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise SecurityError(f"security.router.users_file: cannot read {path}: "
                            f"{getattr(exc, 'strerror', None) or exc}") from None
    users = set()
    for i, ln in enumerate(lines, 1):
        user, sep, password = ln.partition(":")
        if not sep or not user or not password:
            raise SecurityError(f"security.router.users_file: {path} line {i}: expected user:password")
        users.add(user)
    missing = [getattr(cfg.security, r).user for r in ROLES if getattr(cfg.security, r).user not in users]
    if missing:
        raise SecurityError(f"security.router.users_file: {path} has no line for {', '.join(missing)}")
    return path.resolve()


def _rule(rid: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "messages": messages, "flows": flows, "key_exprs": key_exprs}


def access_control(cfg: OmniConfig) -> dict[str, Any]:
    """The router's ACL: deny by default, allow each role what it needs and nothing more.
    Ingress is what a client sends into the router; egress what the router delivers."""
    k = wire.keys(cfg.transport.key_prefix, cfg.transport.device_id)
    base = f"{cfg.transport.key_prefix}/{cfg.transport.device_id}"
    declarations = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber", "liveliness_query"]
    rules = [
        _rule("declare", declarations, ["ingress", "egress"], [f"{base}/**"]),
        _rule("tokens_seen", ["liveliness_token"], ["egress"], [f"{base}/alive/*"]),
        _rule("controller_token", ["liveliness_token"], ["ingress"], [k.alive_controller]),
        _rule("bridge_token", ["liveliness_token"], ["ingress"], [k.alive_bridge]),
        _rule("put_command", ["put"], ["ingress"], [k.command]),
        _rule("put_status", ["put"], ["ingress"], [k.status]),
        _rule("put_state", ["put"], ["ingress"], [k.state]),
        _rule("get_state", ["put"], ["egress"], [k.state]),
        _rule("get_command", ["put"], ["egress"], [k.command]),
        _rule("get_status", ["put"], ["egress"], [k.status]),
        _rule("ask_ctl", ["query"], ["ingress"], [k.ctl]),
        _rule("serve_ctl", ["query"], ["egress"], [k.ctl]),
        _rule("answer_ctl", ["reply"], ["ingress"], [k.ctl]),
        _rule("hear_ctl", ["reply"], ["egress"], [k.ctl]),
    ]
    sec = cfg.security
    subjects = [{"id": r, "usernames": [getattr(sec, r).user]} for r in ROLES]
    policies = [
        {"id": "controller", "subjects": ["controller"], "rules": [
            "declare", "tokens_seen", "controller_token", "put_command", "put_status", "get_state",
            "serve_ctl", "answer_ctl"]},
        {"id": "bridge", "subjects": ["bridge"], "rules": [
            "declare", "tokens_seen", "bridge_token", "put_state", "get_command"]},
        {"id": "operator", "subjects": ["operator"], "rules": [
            "declare", "tokens_seen", "get_state", "get_command", "get_status", "ask_ctl", "hear_ctl"]},
    ]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(cfg: OmniConfig) -> dict[str, Any]:
    """The router's whole Zenoh config, as JSON for zenoh.Config or zenohd."""
    if not cfg.security.enabled:
        raise SecurityError("security.enabled is false: a router without authentication would let anyone in")
    return {
        "mode": "router",
        "listen": {"endpoints": list(cfg.security.router.listen)},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(_users_file(cfg))}}},
        "access_control": access_control(cfg),
    }
