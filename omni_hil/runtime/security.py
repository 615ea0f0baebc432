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
(``omni-hil router --print-config``). ``login`` gives a process's own Zenoh login entries
(its password read from its file; with ``security.tls`` also its certificate: mutual TLS,
the traffic encrypted, and the ACL requires the certificate's common name to be the user).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from omni_hil.protocol import wire
from omni_hil.config import OmniConfig

ROLES = ("controller", "device", "operator")


class SecurityError(RuntimeError):
    """A password or users file that cannot be used. str() is one line."""


def resolve(path_text: str) -> Path:
    """A relative credentials path is looked up in $CREDENTIALS_DIRECTORY (systemd's
    LoadCredential=) when it is set, else in the working directory."""
    p = Path(path_text)
    base = os.environ.get("CREDENTIALS_DIRECTORY")
    return p if p.is_absolute() or not base else Path(base) / p


def _read_lines(field: str, path_text: str) -> tuple[Path, list[str]]:
    """A credentials file's absolute path and its lines; SecurityError naming the field
    when it cannot be read."""
    path = resolve(path_text).absolute()
    try:
        return path, path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SecurityError(f"{field}: cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None


def _read_password(field: str, path_text: str) -> str:
    path, lines = _read_lines(field, path_text)
    if not lines or not lines[0].strip():
        raise SecurityError(f"{field}: {path} is empty")
    return lines[0].strip()


def _existing(field: str, path_text: str) -> str:
    path = resolve(path_text)
    if not path.is_file():
        raise SecurityError(f"{field}: no such file: {path.absolute()}")
    return str(path.resolve())


def login(cfg: OmniConfig, role: str) -> dict[str, Any] | None:
    """The Zenoh config entries that log this process in as ``role`` (user and password,
    and with TLS its certificate), or None with security off. A file that is missing or
    empty raises SecurityError, before anything is opened."""
    if not cfg.security.enabled:
        return None
    sec = cfg.security
    ident = getattr(sec, role)
    entries: dict[str, Any] = {"transport/auth/usrpwd": {
        "user": ident.user, "password": _read_password(f"security.{role}.password_file", ident.password_file)}}
    if sec.tls:
        entries["transport/link/tls"] = {
            "root_ca_certificate": _existing("security.ca_file", sec.ca_file),
            "connect_certificate": _existing(f"security.{role}.cert_file", ident.cert_file),
            "connect_private_key": _existing(f"security.{role}.key_file", ident.key_file),
            "enable_mtls": True,       # present the certificate (Zenoh sends none without it)
        }
    return entries


def _users_file(cfg: OmniConfig) -> Path:
    path, lines = _read_lines("security.router.users_file", cfg.security.router.users_file)
    lines = [ln for ln in lines if ln.strip()]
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
        _rule("device_token", ["liveliness_token"], ["ingress"], [k.alive_device]),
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
    # with TLS a subject must match both: the login's user and the certificate's common name
    subjects = [{"id": r, "usernames": [getattr(sec, r).user]}
                | ({"cert_common_names": [getattr(sec, r).user]} if sec.tls else {}) for r in ROLES]
    policies = [
        {"id": "controller", "subjects": ["controller"], "rules": [
            "declare", "tokens_seen", "controller_token", "put_command", "put_status", "get_state",
            "serve_ctl", "answer_ctl"]},
        {"id": "device", "subjects": ["device"], "rules": [
            "declare", "tokens_seen", "device_token", "put_state", "get_command"]},
        {"id": "operator", "subjects": ["operator"], "rules": [
            "declare", "tokens_seen", "get_state", "get_command", "get_status", "ask_ctl", "hear_ctl"]},
    ]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(cfg: OmniConfig) -> dict[str, Any]:
    """The router's whole Zenoh config, as JSON for zenoh.Config or zenohd."""
    if not cfg.security.enabled:
        raise SecurityError("security.enabled is false: a router without authentication would let anyone in")
    sec = cfg.security
    transport: dict[str, Any] = {"auth": {"usrpwd": {"dictionary_file": str(_users_file(cfg))}}}
    if cfg.transport.low_latency:      # the router's links to both sides, as the sides' own (transport.low_latency)
        transport["unicast"] = {"lowlatency": True, "qos": {"enabled": False}}
    if sec.tls:
        transport["link"] = {"tls": {
            "root_ca_certificate": _existing("security.ca_file", sec.ca_file),
            "listen_certificate": _existing("security.router.cert_file", sec.router.cert_file),
            "listen_private_key": _existing("security.router.key_file", sec.router.key_file),
            "enable_mtls": True,       # a client without a certificate from ca_file gets no link
        }}
    return {
        "mode": "router",
        "listen": {"endpoints": list(sec.router.listen)},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
        "access_control": access_control(cfg),
    }
