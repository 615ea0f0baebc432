"""The recorded channels: topic names, JSON Schemas, and the encoders that turn one cycle
into messages. Used by the MCAP recorder and the live Foxglove server alike.

Every message is JSON with a JSON Schema (MCAP ``message_encoding: json``, schema encoding
``jsonschema``). Foxglove reads these natively, and recognises the ``foxglove.*`` schema
names (JointStates, FrameTransforms, Log) in its 3D, plot and log panels; any MCAP reader
can decode and validate them with nothing but a JSON parser. README and docs/logs.md "Recorded channels"
lists them.
"""

from __future__ import annotations

import base64
import json
import math

import orjson
from typing import Any, NamedTuple

from omni_hil.config import OmniConfig
from omni_hil.control.cycle import CycleState, Diagnostics
from omni_hil.types import Vec3

TOPIC_IO = "/omni/io"
TOPIC_CYCLE = "/omni/cycle"
TOPIC_JOINTS = "/omni/joint_states"
TOPIC_TF = "/omni/tf"
TOPIC_LOG = "/omni/log"
TOPIC_STATUS = "/omni/status"

_vec = lambda n: {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n, "maxItems": n}  # noqa: E731
_time = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
         "required": ["sec", "nsec"]}
_xyz = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
_xyzw = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}

IO_SCHEMA = {
    "title": "omni_hil.CycleIO",
    "description": ("One input of the daemon and what it decided: a device sample exactly as received and the "
                    "command sent for it (base64 of the wire bytes), or an operator request, the stale timer, the stop"),
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "rx_ns": {"type": "integer", "description": "receive time, monotonic clock of the daemon (device time in sim)"},
        "run": {"type": ["integer", "null"], "description": "index of the RUNNING period, null outside RUNNING"},
        "state": {"type": "string", "contentEncoding": "base64"},
        "command": {"type": ["string", "null"], "contentEncoding": "base64"},
        "rejected": {"type": ["string", "null"], "description": "why the sample was refused"},
        "input": {"enum": ["sample", "ctl", "timer", "stop"],
                  "description": "what this record is (absent in logs before 0.2: sample)"},
        "request": {"type": ["string", "null"], "description": "ctl: the request as received"},
        "compute_ns": {"type": ["integer", "null"], "description": "state received -> command sent [ns]"},
        "decisions": {"type": ["array", "null"], "items": {"type": "string"}, "description": (
            "the daemon's decisions on this input, in order: reject:REASON, miss:KIND:seq S: what, "
            "mode:OLD->NEW:reason (null: not recorded, as in sim logs and logs before 0.2)")},
    },
    "required": ["seq", "rx_ns", "run", "state", "command", "rejected"],
}

CYCLE_SCHEMA = {
    "title": "omni_hil.Cycle",
    "description": "One RUNNING control cycle: estimates, reference, errors, torques, estimates, controller state, timing",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"}, "run": {"type": "integer"}, "cycle": {"type": "integer"},
        "t_s": {"type": "number"}, "dt_s": {"type": "number"},
        "q_rad": _vec(3), "qd_rad_s": _vec(3), "x_m": _vec(3), "x_ref_m": _vec(3), "xd_ref_m_s": _vec(3),
        "e_m": _vec(3), "r": _vec(3), "torque_raw_nm": _vec(3), "torque_nm": _vec(3),
        "phi_hat_m": {"type": "array", "items": {"type": ["number", "null"]}, "description": (
            "the law's estimates φ̂, as many as the law has (none: empty; earlier logs wrote [null, null] "
            "for a law without), in the unit its estimate_spec says (robust_adaptive: l1, l2 [m])")},
        "saturated": {"type": "boolean"}, "condition": {"type": ["number", "null"]},
        "fault": {"type": ["string", "null"]},
        "state": {"type": "object", "description": "the controller's state after this cycle (omni_hil.control.cycle.CycleState)"},
        "timing": {"type": "object", "properties": {
            "rx_ns": {"type": "integer"}, "compute_ns": {"type": ["integer", "null"]},
            "latency_ns": {"type": ["integer", "null"]}}},
    },
    "required": ["seq", "run", "cycle", "t_s", "e_m", "torque_nm", "state"],
}

JOINTS_SCHEMA = {
    "title": "foxglove.JointStates",
    "type": "object",
    "properties": {
        "timestamp": _time,
        "joints": {"type": "array", "items": {"type": "object", "properties": {
            "name": {"type": "string"}, "position": {"type": "number"}, "velocity": {"type": "number"},
            "effort": {"type": "number"}}, "required": ["name"]}},
    },
    "required": ["timestamp", "joints"],
}

TF_SCHEMA = {
    "title": "foxglove.FrameTransforms",
    "type": "object",
    "properties": {"transforms": {"type": "array", "items": {"type": "object", "properties": {
        "timestamp": _time, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _xyz, "rotation": _xyzw},
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]}}},
    "required": ["transforms"],
}

LOG_SCHEMA = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": _time,
        "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
        "line": {"type": "integer"},
    },
    "required": ["timestamp", "level", "message", "name"],
}

STATUS_SCHEMA = {
    "title": "omni_hil.Status",
    "description": "the daemon's status, as published on <prefix>/<id>/status",
    "type": "object",
}

CHANNELS: dict[str, dict] = {
    TOPIC_IO: IO_SCHEMA, TOPIC_CYCLE: CYCLE_SCHEMA, TOPIC_JOINTS: JOINTS_SCHEMA,
    TOPIC_TF: TF_SCHEMA, TOPIC_LOG: LOG_SCHEMA, TOPIC_STATUS: STATUS_SCHEMA,
}

LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5


def schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema, sort_keys=True).encode()


def _b64(data: bytes | None) -> str | None:
    return None if data is None else base64.b64encode(data).decode("ascii")


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def encode_io(seq: int, rx_ns: int, run: int | None, state: bytes, command: bytes | None,
              rejected: str | None = None, decisions: list[str] | None = None, compute_ns: int | None = None,
              input_kind: str = "sample", request: bytes | None = None) -> bytes:
    rec = {"seq": seq, "rx_ns": rx_ns, "run": run, "state": _b64(state), "command": _b64(command),
           "rejected": rejected}
    if decisions is not None:      # the daemon's records; sim's stay as they were
        rec.update({"input": input_kind, "decisions": decisions, "compute_ns": compute_ns,
                    "request": None if request is None else request.decode("utf-8", "replace")})
    return orjson.dumps(rec)


def decode_io(data: bytes) -> tuple[int, int, int | None, bytes, bytes | None, str | None]:
    m = orjson.loads(data)
    cmd = m["command"]
    return (m["seq"], m["rx_ns"], m["run"], base64.b64decode(m["state"]),
            None if cmd is None else base64.b64decode(cmd), m["rejected"])


def controller_state_dict(st: CycleState, law) -> dict[str, Any]:
    """The controller's state as JSON; ``law`` (omni_hil.control.laws) serialises its own part."""
    return {
        "cycle": st.cycle, "t0_ns": st.t0_ns, "t_prev_ns": st.t_prev_ns, "seq_prev": st.seq_prev, "x_start_m": list(st.x_start_m),
        "est": {"q_prev_rad": list(st.est.q_prev_rad), "qd_rad_s": list(st.est.qd_rad_s),
                "stage1_rad_s": list(st.est.stage1_rad_s)},
        "law": law.state_to_dict(st.law),
        "safety": {"fault": st.safety.fault, "fault_cycle": st.safety.fault_cycle, "last_nm": list(st.safety.last_nm)},
    }


def controller_state_from_dict(d: dict[str, Any], law) -> CycleState:
    from omni_hil.control import estimator, safety

    return CycleState(
        d["cycle"], d["t0_ns"], d["t_prev_ns"], d["seq_prev"], tuple(d["x_start_m"]),
        estimator.EstimatorState(tuple(d["est"]["q_prev_rad"]), tuple(d["est"]["qd_rad_s"]),
                                 tuple(d["est"]["stage1_rad_s"])),
        law.state_from_dict(d["law"]),
        safety.SafetyState(d["safety"]["fault"], d["safety"]["fault_cycle"], tuple(d["safety"]["last_nm"])),
    )  # type: ignore[arg-type]


def encode_cycle(seq: int, run: int, d: Diagnostics, st: CycleState, rx_ns: int,
                 compute_ns: int | None, latency_ns: int | None, law) -> bytes:
    return orjson.dumps({  # orjson writes a non-finite float as null
        "seq": seq, "run": run, "cycle": d.cycle, "t_s": d.t_s, "dt_s": d.dt_s,
        "q_rad": d.q_rad, "qd_rad_s": d.qd_rad_s, "x_m": d.x_m, "x_ref_m": d.x_ref_m, "xd_ref_m_s": d.xd_ref_m_s,
        "e_m": d.e_m, "r": d.r, "torque_raw_nm": d.torque_raw_nm, "torque_nm": d.torque_nm,
        "phi_hat_m": d.phi_hat_m, "saturated": d.saturated, "condition": d.condition,
        "fault": d.fault, "new_fault": d.new_fault, "state": controller_state_dict(st, law),
        "timing": {"rx_ns": rx_ns, "compute_ns": compute_ns, "latency_ns": latency_ns},
    })


def diagnostics_from_cycle(m: dict[str, Any]) -> Diagnostics:
    """The Diagnostics a recorded cycle was made from (for analysis from the log alone)."""
    nan = math.nan
    fix = lambda v: tuple(nan if x is None else x for x in v)  # noqa: E731
    return Diagnostics(m["cycle"], m["t_s"], m["dt_s"], tuple(m["q_rad"]), tuple(m["qd_rad_s"]), tuple(m["x_m"]),
                       tuple(m["x_ref_m"]), tuple(m["xd_ref_m_s"]), tuple(m["e_m"]), tuple(m["r"]),
                       fix(m["torque_raw_nm"]), tuple(m["torque_nm"]), fix(m["phi_hat_m"]), m["saturated"],
                       nan if m["condition"] is None else m["condition"], m["fault"], m.get("new_fault"))


JOINT_NAMES = ("turret", "shoulder", "elbow_abs")


def encode_joints(t_ns: int, d: Diagnostics) -> bytes:
    return orjson.dumps({"timestamp": _stamp(t_ns), "joints": [
        {"name": n, "position": d.q_rad[i], "velocity": d.qd_rad_s[i], "effort": d.torque_nm[i]}
        for i, n in enumerate(JOINT_NAMES)]})


class ArmGeometry(NamedTuple):
    l1_m: float
    l2_m: float
    ly_m: float
    lz_m: float


def _quat_axis(axis: Vec3, angle: float) -> dict[str, float]:
    s = math.sin(angle / 2)
    return {"x": axis[0] * s, "y": axis[1] * s, "z": axis[2] * s, "w": math.cos(angle / 2)}


def encode_tf(t_ns: int, geo: ArmGeometry, d: Diagnostics) -> bytes:
    """world → base → turret → upper_arm → forearm → tip, and world → target (x_ref).
    The frames follow Eq. 40: base at (0, ly, −lz) in world, y up; the turret turns about
    −y by θ1; the upper arm pitches about −x by θ2 from the horizontal (+z); the forearm is
    at l1 along the upper arm, pitched to θ3 − π/2 from it (θ3 is absolute)."""
    st = _stamp(t_ns)
    q1, q2, q3 = d.q_rad
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

    def tf(parent: str, child: str, tr: dict, rot: dict) -> dict:
        return {"timestamp": st, "parent_frame_id": parent, "child_frame_id": child, "translation": tr, "rotation": rot}

    xr = d.x_ref_m
    return orjson.dumps({"transforms": [
        tf("world", "base", {"x": 0.0, "y": geo.ly_m, "z": -geo.lz_m}, ident),
        tf("base", "turret", zero, _quat_axis((0.0, -1.0, 0.0), q1)),
        tf("turret", "upper_arm", zero, _quat_axis((-1.0, 0.0, 0.0), q2)),
        tf("upper_arm", "forearm", {"x": 0.0, "y": 0.0, "z": geo.l1_m}, _quat_axis((-1.0, 0.0, 0.0), q3 - math.pi / 2 - q2)),
        tf("forearm", "tip", {"x": 0.0, "y": 0.0, "z": geo.l2_m}, ident),
        tf("world", "target", {"x": xr[0], "y": xr[1], "z": xr[2]}, ident),
    ]})


def encode_log(t_ns: int, level: int, message: str, name: str = "omni_hil") -> bytes:
    return orjson.dumps({"timestamp": _stamp(t_ns), "level": level, "message": message, "name": name,
                         "file": "", "line": 0})


def geometry(cfg: OmniConfig) -> ArmGeometry:
    k = cfg.kinematics
    return ArmGeometry(k.l1_m, k.l2_m, k.ly_m, k.lz_m)
