"""Zenoh transport: the only module that imports zenoh.

A ``Link`` is one Zenoh session with what a side needs: publishers that never block
(congestion control DROP, express), subscribers whose callbacks hand raw bytes to the
caller (they must be quick: they run on Zenoh's threads), a queryable polled by the
caller's own loop, liveliness tokens and a liveliness watch. ``query`` is a one-shot
request for the command line.

Sessions are opened with multicast scouting as configured (off by default) and the
endpoints of the side that opens them; ``close`` undeclares everything.
"""

from __future__ import annotations

import json
import time
from typing import Any, Callable

import zenoh

from omni_hil.config import EndpointsConfig, TransportConfig

Side = str  # "daemon" | "device" (the emulator or the bridge)


Login = dict[str, Any]   # Zenoh config entries that log a process in (security.login): path -> value


def _zenoh_config(entries: dict[str, Any]) -> zenoh.Config:
    """A zenoh.Config from {path: value} entries (values as JSON)."""
    conf = zenoh.Config()
    for path, value in entries.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def low_latency(tcfg: TransportConfig) -> dict[str, Any]:
    """The Zenoh entries of ``transport.low_latency``: the low-latency transport needs QoS off."""
    return {"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False} if tcfg.low_latency else {}


def session_config(tcfg: TransportConfig, endpoints: EndpointsConfig, login: Login | None = None) -> zenoh.Config:
    return _zenoh_config({
        **(login or {}),
        **low_latency(tcfg),
        "mode": tcfg.mode,
        "scouting/multicast/enabled": tcfg.multicast_scouting,
        "connect/endpoints": list(endpoints.connect),
        "listen/endpoints": list(endpoints.listen),
        "connect/retry": {
            "period_init_ms": round(tcfg.reconnect_initial_s * 1000),
            "period_max_ms": round(tcfg.reconnect_max_s * 1000),
            "period_increase_factor": 2,
        },
    })


class TransportError(RuntimeError):
    """The session could not be opened (bad endpoint, port in use, ...)."""


class Link:
    def __init__(self, tcfg: TransportConfig, side: Side, endpoints: EndpointsConfig | None = None,
                 login: Login | None = None):
        self._tcfg = tcfg
        self._endpoints = endpoints or (tcfg.daemon if side == "daemon" else tcfg.device)
        self._login = login
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []

    def open(self) -> "Link":
        zenoh.init_log_from_env_or("error")
        try:
            self._session = zenoh.open(session_config(self._tcfg, self._endpoints, self._login))
        except zenoh.ZError as exc:
            raise TransportError(f"cannot open the Zenoh session ({self._endpoints}): {exc}") from None
        return self

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise TransportError("link is not open")
        return self._session

    def publisher(self, key: str, realtime: bool = True) -> Callable[[bytes], None]:
        pub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME if realtime else zenoh.Priority.DATA,
            express=realtime,
        )
        self._entities.append(pub)
        return pub.put

    def subscribe(self, key: str, on_bytes: Callable[[bytes], None]) -> None:
        """on_bytes(payload) runs on a Zenoh thread: hand the bytes off and return."""
        sub = self.session.declare_subscriber(key, lambda sample: on_bytes(sample.payload.to_bytes()))
        self._entities.append(sub)

    def queryable(self, key: str) -> Callable[[], tuple[bytes, Callable[[bytes], None]] | None]:
        """Returns poll(): the next pending query as (payload, reply), or None. The caller's
        loop polls it, so a request is handled between cycles, never inside one."""
        q = self.session.declare_queryable(key)
        self._entities.append(q)

        def poll() -> tuple[bytes, Callable[[bytes], None]] | None:
            query = q.try_recv()
            if query is None:
                return None
            payload = query.payload.to_bytes() if query.payload is not None else b""

            def reply(data: bytes, _query=query) -> None:
                _query.reply(key, data)
                _query.drop()

            return payload, reply

        return poll

    def token(self, key: str) -> None:
        self._entities.append(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, key: str, on_change: Callable[[bool], None]) -> None:
        """on_change(True) when a token on key appears (including one already there), False when it goes."""
        def cb(sample: zenoh.Sample) -> None:
            on_change(sample.kind == zenoh.SampleKind.PUT)

        self._entities.append(self.session.liveliness().declare_subscriber(key, cb, history=True))

    def close(self) -> None:
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:  # already gone with a closed session: nothing to undo
                pass
        self._entities.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> "Link":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaemonPort:
    """What the daemon needs of a transport (its seam; ``memory_port.MemoryPort`` is the
    in-process twin for tests): states in, with their receive time read here, on
    arrival; commands and status out; operator requests polled; the device side's
    liveliness. This one is Zenoh."""

    def __init__(self, tcfg: TransportConfig, keys, login: Login | None = None):
        self._link = Link(tcfg, "daemon", login=login)
        self._keys = keys
        self.put_command: Callable[[bytes], None] = lambda data: None
        self.put_status: Callable[[bytes], None] = lambda data: None
        self.poll_ctl: Callable[[], tuple[bytes, Callable[[bytes], None]] | None] = lambda: None

    def open(self, on_device: Callable[[bool], None]) -> "DaemonPort":
        link, k = self._link.open(), self._keys
        try:
            self.put_command = link.publisher(k.command)
            self.put_status = link.publisher(k.status, realtime=False)
            self.poll_ctl = link.queryable(k.ctl)
            link.watch_liveliness(k.alive_device, on_device)
            link.token(k.alive_controller)
        except Exception:
            link.close()
            raise
        return self

    def receive_states(self, on_state: Callable[[bytes, int], None]) -> None:
        """From here on on_state(payload, rx_ns) runs for each state, on Zenoh's thread."""
        clock = time.monotonic_ns
        self._link.subscribe(self._keys.state, lambda payload: on_state(payload, clock()))

    def close(self) -> None:
        self._link.close()


def _as_operator(tcfg: TransportConfig) -> tuple[TransportConfig, EndpointsConfig]:
    """How an operator's session reaches the daemon: a client of the one endpoint where the
    daemon listens (or, without a listener, where it connects: the router). A peer would
    also connect to every peer it hears of (gossip), and hang on a frozen device process.
    Never on the low-latency transport: there a put writes the socket and waits when it is
    full, so a suspended watcher would hold up the daemon's status; on the default one the
    daemon's puts to it are dropped instead (congestion control DROP)."""
    return (tcfg.model_copy(update={"mode": "client", "low_latency": False}),
            EndpointsConfig(connect=list(tcfg.daemon.listen or tcfg.daemon.connect), listen=[]))


def operator_link(tcfg: TransportConfig, login: Login | None = None) -> Link:
    """A Link (not yet open) for watching the daemon the way ``query`` asks it."""
    t, endpoints = _as_operator(tcfg)
    return Link(t, "daemon", endpoints, login)


def query(tcfg: TransportConfig, key: str, payload: bytes, timeout_s: float,
          login: Login | None = None) -> bytes | None:
    """One request to the daemon's queryable from a short-lived operator session. None when
    nobody answered in time."""
    conf = session_config(*_as_operator(tcfg), login)
    conf.insert_json5("connect/timeout_ms", json.dumps(round(timeout_s * 1000)))
    zenoh.init_log_from_env_or("error")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return None        # nobody listens there
    with session:
        for reply in session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
    return None


def open_router(config: dict[str, Any]) -> zenoh.Session:
    """A Zenoh router in this process, from a whole config (security.router_config)."""
    zenoh.init_log_from_env_or("warn,zenoh_transport::unicast::establishment=debug")
    try:
        return zenoh.open(_zenoh_config(config))
    except zenoh.ZError as exc:
        raise TransportError(f"cannot start the router ({config.get('listen')}): {exc}") from None
