"""``omni-hil router``: the Zenoh router between the bridge and the daemon when
``security.enabled``. It is the Zenoh router of the zenoh package, run in this process
with the config ``security.router_config`` builds: users and passwords from
``security.router.users_file``, access control that denies by default (security.py).

A lab that runs zenohd instead gives it ``omni-hil router --print-config``: the same
config, so both enforce the same rules.

Logins refused (unknown user, wrong password, no credentials) are logged with their
reason. Messages the ACL drops are logged only with ``--audit`` (Zenoh logs every
decision at trace level, allowed ones included: verbose, for an investigation).
"""

from __future__ import annotations

import json
import os

from omni_hil.runtime import security
from omni_hil.config import OmniConfig
from omni_hil.runtime.lifecycle import Process
from omni_hil.runtime.sdnotify import SdNotify
from omni_hil.runtime.transport import TransportError, open_router

AUDIT_LOG = ("warn,zenoh_transport::unicast::establishment=debug,"
             "zenoh::net::routing::interceptor::access_control=trace")


def zenohd_config_text(cfg: OmniConfig) -> str:
    return json.dumps(security.router_config(cfg), indent=2)


def run(cfg: OmniConfig, audit: bool = False) -> int:
    conf = security.router_config(cfg)     # a missing or bad users file fails here
    if audit:
        os.environ["RUST_LOG"] = AUDIT_LOG
    with Process("omni-hil router") as proc:
        proc.catch_signals()
        try:
            session = open_router(conf)
        except TransportError as exc:
            proc.say(str(exc))
            return 1
        proc.on_exit(session.close)
        notify = SdNotify()
        proc.on_exit(notify.stopping)
        users = ", ".join(f"{r}={getattr(cfg.security, r).user}" for r in security.ROLES)
        proc.say(f"listening on {', '.join(cfg.security.router.listen)}; {users}; "
                 f"access control: deny by default{'; audit on' if audit else ''}")
        notify.ready(status="routing")
        while not proc.stop.wait(1.0):
            notify.watchdog()
    return 0
