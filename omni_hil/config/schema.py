"""The schema of the one configuration tree of omni-hil: every section and field, with its unit.

Every number that describes the device, the model or the controller lives here as a
field with its unit in the name and in the description, validated by pydantic. The
tree is frozen and rejects unknown keys. It has no numeric defaults: the values are in
the YAML files under ``configs/``, so a reader sees every number in one place.

Load it once (``load_config``) and pass it down; nothing else reads files or globals.

Its length (some 660 lines, over the 400 of the other modules) is the tree's: the one
config tree is whole in one file, so that a reader finds every section and every field
in one place; its loading is apart (``loading``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from omni_hil import plugins
from omni_hil.types import Vec3

Pos = Annotated[float, Field(gt=0.0)]
NonNeg = Annotated[float, Field(ge=0.0)]
PosVec3 = tuple[Pos, Pos, Pos]
NonNegVec3 = tuple[NonNeg, NonNeg, NonNeg]
PosVec2 = tuple[Pos, Pos]


class ConfigError(Exception):
    """A config that cannot be used. str() is one line: where, which field, why."""


class _Cfg(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class LawConfig(_Cfg):
    """The base of a control law's config class (``Law.Config``): frozen, unknown keys
    refused, no NaN or infinity, like every section of the tree."""


# --------------------------------------------------------------------------- device
class DeviceConfig(_Cfg):
    """Facts of the device that the controller and every device side (emulator, bridge) rely on."""

    counts_per_rev: Annotated[int, Field(gt=0, description="encoder counts per joint revolution [counts/rev]")]
    torque_limit_nm: PosVec3 = Field(description="device-side torque clamp per joint, as OpenHaptics clamps [N·m]")
    joint_min_rad: Vec3 = Field(description="lower joint limit (hard stop) in the paper's frame [rad]")
    joint_max_rad: Vec3 = Field(description="upper joint limit (hard stop) in the paper's frame [rad]")
    elbow_min_rad: float = Field(description="lower limit of θ3 − θ2, set by the parallel linkage [rad]")
    elbow_max_rad: float = Field(description="upper limit of θ3 − θ2, set by the parallel linkage [rad]")
    watchdog_periods: Annotated[float, Field(gt=0.0, description=(
        "device side (emulator and bridge): zero torque unless the newest command answers a state sent within this many periods [1]"))]

    @model_validator(mode="after")
    def _limits_ordered(self) -> "DeviceConfig":
        for i, (lo, hi) in enumerate(zip(self.joint_min_rad, self.joint_max_rad)):
            if not lo < hi:
                raise ValueError(f"joint {i + 1}: joint_min_rad ({lo}) must be below joint_max_rad ({hi})")
        if not self.elbow_min_rad < self.elbow_max_rad:
            raise ValueError("elbow_min_rad must be below elbow_max_rad")
        return self


# ----------------------------------------------------------------------- controller
class LoopConfig(_Cfg):
    rate_hz: Annotated[float, Field(gt=0.0, le=10_000.0, description="control rate, one step per device sample [Hz]")]
    error_window_s: Pos = Field(description=(
        "the summary's error metrics (sim, daemon, replay, analyze) cover the last this many seconds of the loop [s]"))

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)


class KinematicsConfig(_Cfg):
    """The controller's kinematic model, paper Eq. 40. The offsets are known; l1, l2 are the
    nominal lengths used for x = f(θ). The adaptive law estimates them for Ĵ."""

    l1_m: Pos = Field(description="upper-arm length used in forward kinematics [m]")
    l2_m: Pos = Field(description="forearm length used in forward kinematics [m]")
    ly_m: float = Field(description="operational-space offset along y [m]")
    lz_m: float = Field(description="operational-space offset along z [m]")
    max_condition_number: Annotated[float, Field(gt=1.0, description=(
        "singularity guard: fault when the Frobenius-norm condition number ‖Ĵ‖_F‖Ĵ⁻¹‖_F exceeds this [1]"))]


class VelocityEstimatorConfig(_Cfg):
    """θ̇ from encoder positions: backward difference, then a first-order low-pass."""

    cutoff_hz: Pos = Field(description="cutoff of each first-order low-pass stage on the differenced velocity [Hz]")
    stages: Literal[1, 2] = Field(description="number of cascaded first-order stages (2 at high rates, against quantisation noise)")


class ReferenceConfig(_Cfg):
    """The paper's desired trajectory, Eq. 42, and the blend from the start pose into it.

    x_d = [a (1 − e^(−k t)), c_y + ρ cos ωt, c_z + ρ sin ωt]."""

    x_amplitude_m: float = Field(description="a, final value of x_d along x [m]")
    x_rate_per_s: Pos = Field(description="k, rate of the exponential along x [1/s]")
    circle_center_yz_m: tuple[float, float] = Field(description="(c_y, c_z), centre of the y-z circle [m]")
    circle_radius_m: NonNeg = Field(description="ρ, radius of the y-z circle [m]")
    circle_rate_rad_s: float = Field(description="ω, angular rate on the circle [rad/s]")
    blend_s: NonNeg = Field(description="duration of the smooth blend from the pose at start into x_d [s]")


class RobustAdaptiveConfig(LawConfig):
    """Paper Eq. 9 and 19-22. Gains are diagonals. The law's output is multiplied by
    torque_unit_nm to give N·m: the paper does not state the unit behind its gains."""

    alpha_per_s: PosVec3 = Field(description="α, operational-space error gain (diagonal) [1/s]")
    beta: PosVec3 = Field(description="β, gain on ∫Sgn(r) (diagonal) [law torque unit / s]")
    gamma_per_s: PosVec3 = Field(description="γ, gain on ∫r (diagonal) [1/s]")
    k: PosVec3 = Field(description="K, feedback gain (diagonal); the law applies K + I [law torque unit · s/rad]")
    adaptation_gain: PosVec2 = Field(description="Γ_j, adaptation gain (diagonal) [1/s per m² of error·velocity]")
    torque_unit_nm: Pos = Field(description="N·m represented by one unit of the law's output [N·m/unit]")
    phi_hat0_m: PosVec2 = Field(description="φ̂_j(0), initial estimates of (l1, l2) [m]")
    phi_min_m: PosVec2 = Field(description="lower projection bounds of φ̂_j [m]")
    phi_max_m: PosVec2 = Field(description="upper projection bounds of φ̂_j [m]")

    @model_validator(mode="after")
    def _bounds(self) -> "RobustAdaptiveConfig":
        for i in range(2):
            lo, hi, v0 = self.phi_min_m[i], self.phi_max_m[i], self.phi_hat0_m[i]
            if not lo < hi:
                raise ValueError(f"phi_min_m[{i}] ({lo}) must be below phi_max_m[{i}] ({hi})")
            if not lo <= v0 <= hi:
                raise ValueError(f"phi_hat0_m[{i}] ({v0}) must lie within [{lo}, {hi}]")
        return self


class PdGravityConfig(LawConfig):
    """Classical baseline: τ = Jᵀ(Kp e + Kd (ẋ_d − J θ̇)) + Ĝ(θ), with a nominal gravity model
    Ĝ = [0, g2 cos θ2, g3 sin θ3]."""

    kp_n_per_m: NonNegVec3 = Field(description="operational-space stiffness (diagonal) [N/m]")
    kd_n_s_per_m: NonNegVec3 = Field(description="operational-space damping (diagonal) [N·s/m]")
    gravity_nm: tuple[float, float] = Field(description="nominal gravity coefficients (g2, g3) [N·m]")


LawName = str   # the name of an installed law (entry-point group omni_hil.laws); once a Literal of two


def installed_laws() -> list[str]:
    """The names of the installed control laws (entry points of the group omni_hil.laws)."""
    return plugins.names(plugins.LAWS)


_LAW_CLASSES: dict[str, Any] = {}


def law_class(name: str) -> Any:
    """The law class the entry point ``name`` of the group omni_hil.laws names (a subclass
    of omni_hil.control.laws.Law, its config class as ``Config``). A ValueError, one line,
    when no installed law has that name (it lists the installed ones) or it does not load."""
    cls = _LAW_CLASSES.get(name)
    if cls is not None:
        return cls
    ep = plugins.find(plugins.LAWS, name) if isinstance(name, str) else None
    if ep is None:
        raise ValueError(f"no control law named {name!r} is installed (installed: {', '.join(installed_laws()) or 'none'}; "
                         f"a law is a package with an entry point in the group {plugins.LAWS})")
    try:
        cls = ep.load()
    except Exception as exc:  # a broken plugin is a config error that names it, not a traceback
        raise ValueError(f"the law {name!r} ({ep.value}) is installed but does not load: "
                         f"{type(exc).__name__}: {exc}") from None
    config = getattr(cls, "Config", None)
    if not (isinstance(config, type) and issubclass(config, BaseModel)):
        raise ValueError(f"the law {name!r} ({ep.value}) has no config class: it needs a pydantic model as Config")
    _LAW_CLASSES[name] = cls
    return cls


def _line_errors(err: ValidationError, prefix: tuple) -> list[InitErrorDetails]:
    """A nested model's errors, as errors of this one at ``prefix``."""
    return [InitErrorDetails(type=PydanticCustomError(e["type"], e["msg"].replace("{", "{{").replace("}", "}}")),
                             loc=prefix + tuple(e["loc"]), input=e.get("input")) for e in err.errors()]


class ControllerConfig(_Cfg):
    """Which law runs, and its section: ``controller.NAME``, named like the law and validated
    by the law's own config class (``Config`` of the class its entry point in the group
    omni_hil.laws names; the built-in laws register theirs the same way). A config needs
    only the section of the law it names; a preset may carry sections of other installed
    laws (validated, unused). Any other key is refused."""

    model_config = ConfigDict(frozen=True, extra="allow", allow_inf_nan=False)   # the sections; checked below

    law: str = Field(description="which control law runs: the name of an installed law (entry-point group omni_hil.laws)")
    step: Literal["python", "compiled"] = Field(default="python", description=(
        "python: the control cycle in Python, the reference; compiled: the same cycle in C "
        "(omni_hil/control/_step.c), bit-identical, for robust_adaptive only (docs/timing.md)"))

    @field_validator("law")
    @classmethod
    def _installed(cls, name: str) -> str:
        law_class(name)
        return name

    @model_validator(mode="wrap")
    @classmethod
    def _sections(cls, data: Any, handler) -> "ControllerConfig":
        """Each section through its law's config class; unknown keys refused (extra="forbid"
        semantics, also for a law's class that does not forbid them itself)."""
        if not isinstance(data, dict):
            return handler(data)
        errors: list[InitErrorDetails] = []
        sections: dict[str, Any] = {}
        for key, value in data.items():
            if key in ("law", "step") or value is None:      # None: an absent section, as logs before plugins recorded it
                continue
            try:
                config = law_class(key).Config
            except ValueError:
                errors.append(InitErrorDetails(type=PydanticCustomError("extra_forbidden", (
                    "Extra inputs are not permitted (controller holds law and the sections of installed laws: "
                    + ", ".join(installed_laws()) + ")")), loc=(key,), input=value))
                continue
            if isinstance(value, config):
                sections[key] = value
                continue
            if isinstance(value, BaseModel):
                value = value.model_dump(mode="python")
            if isinstance(value, dict):
                known = set(config.model_fields) | {f.alias for f in config.model_fields.values() if f.alias}
                extra = [k for k in value if k not in known]
                if extra and config.model_config.get("extra") != "forbid":
                    errors += [InitErrorDetails(type="extra_forbidden", loc=(key, k), input=value[k]) for k in extra]
                    continue
            try:
                sections[key] = config.model_validate(value)
            except ValidationError as err:
                errors += _line_errors(err, (key,))
        try:
            model = handler({k: v for k, v in data.items() if k in ("law", "step")} | sections)
        except ValidationError as err:
            errors = _line_errors(err, ()) + errors
            model = None
        if errors or model is None:
            raise ValidationError.from_exception_data(cls.__name__, errors)
        return model

    @model_validator(mode="after")
    def _law_has_its_section(self) -> "ControllerConfig":
        if self.section() is None:
            raise ValueError(f"controller.law is {self.law}: it needs the section controller.{self.law}")
        if self.step == "compiled" and self.law != "robust_adaptive":
            raise ValueError(f"controller.step compiled exists for robust_adaptive only, not {self.law}: "
                             "set controller.step: python")
        return self

    def sections(self) -> dict[str, BaseModel]:
        """Every law section the config carries, by law name."""
        return dict(self.__pydantic_extra__ or {})

    def section(self, name: str | None = None) -> Any:
        """The section of the law ``name`` (default: the one that runs), None if absent."""
        return (self.__pydantic_extra__ or {}).get(self.law if name is None else name)

    def __getattr__(self, item: str) -> Any:
        # controller.NAME: the section (pydantic's extras); None for an installed law's absent one
        try:
            return super().__getattr__(item)  # type: ignore[misc]
        except AttributeError:
            if not item.startswith("_") and item in installed_laws():
                return None
            raise


class SafetyConfig(_Cfg):
    """Applied last, in omni_hil.control.safety, before any torque leaves."""

    torque_limit_nm: PosVec3 = Field(description="per-joint saturation of the commanded torque [N·m]")
    slew_limit_nm_per_s: PosVec3 = Field(description="per-joint limit on the rate of change of the command [N·m/s]")
    max_joint_velocity_rad_s: Pos = Field(description="trip: fault when any estimated |θ̇| exceeds this [rad/s]")
    workspace_min_m: Vec3 = Field(description="trip: fault when the tip leaves this box, lower corner [m]")
    workspace_max_m: Vec3 = Field(description="trip: fault when the tip leaves this box, upper corner [m]")
    anti_windup: bool = Field(description=(
        "freeze a joint's integrals while its command is limited and the integrand pushes further into the limit"))
    device_time_tolerance_periods: Annotated[float, Field(gt=0.0, description=(
        "trip: fault when the device's time step differs from (sequence step x period) by more than this many periods: a clock jump [1]"))]

    @model_validator(mode="after")
    def _box(self) -> "SafetyConfig":
        if not all(lo < hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError("workspace_min_m must be below workspace_max_m on every axis")
        return self


# ------------------------------------------------------------------------ transport
class EndpointsConfig(_Cfg):
    connect: list[str] = Field(description="Zenoh endpoints to connect to, e.g. tcp/127.0.0.1:7447")
    listen: list[str] = Field(description="Zenoh endpoints to listen on")


class TransportConfig(_Cfg):
    """Zenoh session and key expressions. Keys are <key_prefix>/<device_id>/<name>."""

    key_prefix: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$",
                                     description="first chunk(s) of every key expression")]
    device_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,16}$",
                                    description="device id: one key chunk, at most 16 ASCII characters (it is on the wire)")]
    mode: Literal["peer", "client"] = Field(description="Zenoh mode: peer, or client through a router")
    multicast_scouting: bool = Field(description="Zenoh multicast scouting (off on a lab network you do not own)")
    low_latency: bool = Field(description=(
        "Zenoh's low-latency unicast transport: a put is written to the link on the caller's thread, with no "
        "transmission queue, and without Zenoh QoS (priorities), which it excludes. Used on a link only when both "
        "ends enable it; with one end off the link opens with the default transport, without QoS "
        "(docs/wire-protocol.md)"))
    reconnect_initial_s: Pos = Field(description="first retry period of a lost connect endpoint [s]")
    reconnect_max_s: Pos = Field(description="longest retry period of a lost connect endpoint [s]")
    daemon: EndpointsConfig
    device: EndpointsConfig = Field(description="the device side's endpoints (omni-emulator or omni-bridge)")


class DaemonConfig(_Cfg):
    """Deadline monitoring and miss policy of omni-hil run."""

    stale_after_periods: Annotated[float, Field(gt=1.0, description="FAULT when RUNNING and no sample came for this many periods [1]")]
    reply_deadline_periods: Annotated[float, Field(gt=0.0, le=1.0, description=(
        "a cycle misses its deadline when the torque reaches the device (or leaves the daemon) later than this many periods after the state [1]"))]
    max_consecutive_misses: Annotated[int, Field(ge=1, description="this many missed deadlines in a row mean FAULT")]
    max_out_of_order_samples: Annotated[int, Field(ge=0, description=(
        "while RUNNING, more than this many samples not newer than the last (duplicated, reordered, a second publisher) mean FAULT [1]"))]
    start_at_rest_window_s: NonNeg = Field(description=(
        "ARMED → RUNNING only once every joint has moved at most start_at_rest_motion_rad over this long; 0: at the first healthy sample [s]"))
    start_at_rest_motion_rad: Pos = Field(description="the most a joint may move over start_at_rest_window_s for the arm to count as still [rad]")
    start_at_rest_timeout_s: Pos = Field(description=(
        "an arm not still this long after enable goes back to IDLE: it never starts later, unattended [s]"))
    ride_through_s: Pos = Field(description=(
        "while RUNNING, samples that stop for longer than stale_after_periods but resume within this (wall time) are a "
        "stall, ridden through: counted, logged, the torque resumes from zero within the slew limit; longer is FAULT "
        "stale_input. Not above the stale threshold: no ride-through [s]"))
    max_stalls: Annotated[int, Field(ge=0, description=(
        "more stalls the device's watchdog zeroed (the arm fell) than this within stall_window_s mean FAULT "
        "stalls; stalls with our torque held are counted, not limited [1]"))]
    stall_window_s: Pos = Field(description="the window max_stalls counts over [s]")
    status_rate_hz: Annotated[float, Field(gt=0.0, le=10.0, description="rate of the status publication [Hz]")]
    ctl_timeout_s: Pos = Field(description="how long omni-hil ctl waits for the daemon's answer [s]")

    @model_validator(mode="after")
    def _arming(self) -> "DaemonConfig":
        if self.start_at_rest_timeout_s <= self.start_at_rest_window_s:
            raise ValueError(f"start_at_rest_timeout_s ({self.start_at_rest_timeout_s}) must exceed "
                             f"start_at_rest_window_s ({self.start_at_rest_window_s}): the arm could never start")
        return self


# ------------------------------------------------------------------------- emulator
class PlantConfig(_Cfg):
    """Rigid-body parameters of the emulated arm (docs/emulator.md "The emulated arm"). Plausible
    assumptions, not identified values."""

    l1_m: Pos = Field(description="true upper-arm length [m]")
    l2_m: Pos = Field(description="true forearm length [m]")
    m2_kg: Pos = Field(description="upper-arm mass [kg]")
    lc2_m: NonNeg = Field(description="upper-arm centre of mass along link 2 [m]")
    i2p_kgm2: NonNeg = Field(description="upper-arm inertia about the pitch axis [kg·m²]")
    i2t_kgm2: NonNeg = Field(description="upper-arm inertia, in-plane transverse [kg·m²]")
    i2l_kgm2: NonNeg = Field(description="upper-arm inertia along the link [kg·m²]")
    m3_kg: Pos = Field(description="forearm mass, gimbal and stylus lumped [kg]")
    lc3_m: NonNeg = Field(description="forearm centre of mass along link 3 [m]")
    i3p_kgm2: NonNeg = Field(description="forearm inertia about the pitch axis [kg·m²]")
    i3t_kgm2: NonNeg = Field(description="forearm inertia, in-plane transverse [kg·m²]")
    i3l_kgm2: NonNeg = Field(description="forearm inertia along the link [kg·m²]")
    i1_kgm2: NonNeg = Field(description="turret inertia about the vertical axis [kg·m²]")
    rotor_inertia_kgm2: NonNegVec3 = Field(description="reflected rotor inertia per joint [kg·m²]")
    gravity_mps2: NonNeg = Field(description="gravitational acceleration, along −y [m/s²]")


class FrictionConfig(_Cfg):
    viscous_nm_s_per_rad: NonNegVec3 = Field(description="viscous friction b per joint [N·m·s/rad]")
    coulomb_nm: NonNegVec3 = Field(description="Coulomb friction f_c per joint [N·m]")
    tanh_velocity_rad_s: Pos = Field(description="v_s in f_c tanh(θ̇/v_s) [rad/s]")


class HardStopConfig(_Cfg):
    stiffness_nm_per_rad: NonNeg = Field(description="spring of the joint-limit stops [N·m/rad]")
    damping_nm_s_per_rad: NonNeg = Field(description="damper of the joint-limit stops, active while penetrating [N·m·s/rad]")


class NoiseConfig(_Cfg):
    encoder_sigma_counts: NonNeg = Field(description="std. dev. of Gaussian noise added before quantisation [counts]")
    seed: Annotated[int, Field(ge=0, description="seed of the emulator's noise generator")]


class MismatchConfig(_Cfg):
    """What the controller does not know: a point mass at the stylus tip."""

    payload_kg: NonNeg = Field(description="point mass at the forearm tip (distance l2 from the elbow) [kg]")


class EmulatorConfig(_Cfg):
    mode: Literal["realtime", "lockstep"] = Field(description=(
        "realtime: publish at the device rate on a monotonic clock; lockstep: advance a period only once its torque came"))
    spin_s: NonNeg = Field(description="realtime pacing: sleep until this long before a deadline, then spin [s]")
    lockstep_resend_s: Pos = Field(description="lockstep: resend the last state after this long without an answer [s]")
    docked_until_enabled: bool = Field(description=(
        "realtime: the arm rests at initial_q_rad (in its inkwell) until the first enabled command, then moves freely"))
    initial_q_rad: Vec3 = Field(description="joint angles at start, at rest [rad]")
    physics_dt_s: Pos = Field(description="RK4 step of the physics; must divide the control period [s]")
    plant: PlantConfig
    friction: FrictionConfig
    hard_stop: HardStopConfig
    noise: NoiseConfig
    mismatch: MismatchConfig


# --------------------------------------------------------------------------- bridge
class JointMapConfig(_Cfg):
    """HD joint angles q → the paper's θ: θ = S A q + offset, A adding the shoulder to a
    relative elbow; torques by the dual map τ_hd = (S A)ᵀ τ (omni_bridge/joint_map.py).
    Defaults follow the published conventions; check them on the unit (omni-bridge --check-pose)."""

    sign: tuple[Literal[-1, 1], Literal[-1, 1], Literal[-1, 1]] = Field(description="per joint, +1 or −1: θ's direction against the HD angle's [1]")
    offset_rad: Vec3 = Field(description="θ when the HD angles read zero (after the sign) [rad]")
    hd_elbow: Literal["absolute", "relative"] = Field(description=(
        "absolute: the HD elbow angle is measured like the paper's θ3; relative: it is measured from the upper arm (θ3 = q2 + q3)"))
    frame_offset_mm: Vec3 = Field(description=(
        "the device's position frame against the paper's: HD_CURRENT_POSITION = 1000 f(θ) + this "
        "(omni-bridge --fit-joint-map measures it) [mm]"))


class BridgeDeviceConfig(_Cfg):
    """One Omni served by omni-bridge."""

    device_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,16}$")] | None = Field(description=(
        "its device id on the wire and in the keys; null: transport.device_id"))
    hd_device_name: str | None = Field(description=(
        "the name hdInitDevice opens, as in the vendor's setup tool (e.g. 'Default Device'); null: HD_DEFAULT_DEVICE"))
    joint_map: JointMapConfig


class BridgeConfig(_Cfg):
    """omni-bridge: the device side on a real Omni through the OpenHaptics HD library."""

    library: str | None = Field(description="path of the HD library; null: libHD.so, found by name (omni-bridge runs on Linux only)")
    servo_rate_hz: Annotated[float, Field(ge=100.0, le=2000.0, description=(
        "HD scheduler rate, one servo callback per tick; a multiple of loop.rate_hz: a state every servo_rate/loop_rate ticks [Hz]"))]
    calibration_styles: list[Literal["auto", "inkwell", "encoder_reset"]] = Field(min_length=1, description=(
        "calibration styles in order of preference: the servo tick updates with the first of auto and inkwell the "
        "device supports; encoder_reset (listed: allowed) only at start, through omni-bridge --calibrate"))
    check_pose_rate_hz: Annotated[float, Field(gt=0.0, le=100.0, description="lines per second printed by omni-bridge --check-pose [Hz]")]
    inkwell_theta_rad: Vec3 = Field(description=(
        "θ in the paper's frame with the stylus in its inkwell, what --check-pose compares against (the paper's θ(0)) [rad]"))
    stop_zero_ticks: Annotated[int, Field(ge=1, description="on stop, servo ticks of zero torque before the scheduler stops [ticks]")]
    rated_force_lever_m: PosVec3 = Field(description=(
        "per joint, the lever at which the unit's nominal tip forces (HD_NOMINAL_MAX_FORCE, "
        "HD_NOMINAL_MAX_CONTINUOUS_FORCE) become its joint torque ratings [m]"))
    continuous_torque_nm: PosVec3 | None = Field(description=(
        "per joint, the clamp a joint may hold indefinitely; null: the unit's continuous rating at the lever. "
        "device.torque_limit_nm is the peak, allowed for peak_time_s [N·m]"))
    peak_time_s: Pos = Field(description=(
        "how long a joint may hold the peak (device.torque_limit_nm) from rest before its clamp falls to the "
        "continuous one: an i²t budget of (peak² − continuous²)·peak_time_s per joint [s]"))
    motor_warm_fraction: Annotated[float, Field(gt=0.0, le=1.0, description=(
        "normalised motor temperature (HD_MOTOR_TEMPERATURE, 0..1) at which the bridge sets the warm-motors "
        "fault bit, before the library's own HD_WARM_MOTORS [1]"))]
    motor_temperature_change_min: Pos = Field(description=(
        "a normalised motor temperature (HD_MOTOR_TEMPERATURE) whose spread over the run stays below this, on every "
        "motor, never changed: the unit does not model it, and the i²t budget is the only thermal guard [1]"))
    motor_temperature_flat_after_s: Pos = Field(description=(
        "how long a commanded torque must have been on, the temperature unchanged, before the bridge says it is "
        "flat (a line, systemd's status, the exit report) [s]"))
    pose_tolerance_mm: Pos = Field(description=(
        "the position interlock: the device's own tip position against 1000 f(θ) + frame_offset_mm of the joint "
        "map, checked at every state once calibrated; beyond this, torque is refused for the rest of the run [mm]"))
    disable_device_on_exit: Literal["auto", "always", "never"] = Field(description=(
        "hdDisableDevice at exit; auto: not on FireWire models (a model name with 'Omni'), where public drivers "
        "report that it crashes"))
    servo_cpus: list[Annotated[int, Field(ge=0, le=63)]] = Field(description=(
        "CPUs the HD servo thread is pinned to, from its first tick; empty: where the library put it. The "
        "bridge's other threads (main, publisher, Zenoh's) run on realtime.emulator_cpus, and only the servo "
        "thread gets realtime.sched_fifo_priority"))
    devices: list[BridgeDeviceConfig] = Field(min_length=1, description="every Omni this bridge serves (one HD scheduler for all)")


# ------------------------------------------------------------------------- realtime
class RealtimeConfig(_Cfg):
    """Operating-system measures for the daemon and emulator processes (omni_hil.runtime.realtime).
    Applied at start, before the Zenoh session, so that its threads inherit them. Where
    the system refuses one (no CAP_SYS_NICE, RLIMIT_MEMLOCK), the process says so and
    goes on without it."""

    sched_fifo_priority: Annotated[int, Field(ge=0, le=99, description="SCHED_FIFO at this priority; 0 keeps normal scheduling")]
    lock_memory: bool = Field(description="mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop")
    daemon_cpus: list[Annotated[int, Field(ge=0)]] = Field(description="CPUs the daemon may run on; empty: any")
    emulator_cpus: list[Annotated[int, Field(ge=0)]] = Field(description="CPUs the emulator may run on; empty: any")
    gil_switch_interval_s: Annotated[float, Field(gt=0.0, le=0.1, description=(
        "sys.setswitchinterval in every process of the loop: a thread that wants the GIL waits at most "
        "about this long for the thread holding it [s]"))] = 0.0005


# ------------------------------------------------------------------------- security
_USER = Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$", description="Zenoh user name")]


_CRED = "(relative: looked up in $CREDENTIALS_DIRECTORY when systemd set it, else in the working directory)"


class IdentityConfig(_Cfg):
    """Who a process is to the router: a user name, its password, and with TLS its
    certificate, whose common name must be the user name."""

    user: _USER
    password_file: str = Field(min_length=1, description=f"file holding the password, first line {_CRED}")
    cert_file: str = Field(min_length=1, description=f"with security.tls: its certificate (PEM, CN = user) {_CRED}")
    key_file: str = Field(min_length=1, description=f"with security.tls: its private key (PEM) {_CRED}")


class RouterConfig(_Cfg):
    listen: list[str] = Field(min_length=1, description="endpoints the router listens on (the only way in)")
    users_file: str = Field(min_length=1, description=f"the router's user:password dictionary, one per line {_CRED}")
    cert_file: str = Field(min_length=1, description=f"with security.tls: the router's certificate (PEM) {_CRED}")
    key_file: str = Field(min_length=1, description=f"with security.tls: the router's private key (PEM) {_CRED}")


class SecurityConfig(_Cfg):
    """Authentication and access control at a Zenoh router (omni-hil router, or zenohd with
    the config ``omni-hil router --print-config`` gives). Only the controller may put
    torque commands and status, only the bridge device states, only operators ask ctl."""

    enabled: bool = Field(description="connect through the router with a user and password; ACL on every key")
    tls: bool = Field(description=(
        "also mutual TLS on every link (tls/ endpoints): traffic encrypted, and each side proves its identity "
        "with a certificate from ca_file, whose common name the ACL requires besides the user"))
    ca_file: str = Field(min_length=1, description=f"with tls: the CA that signs every certificate (PEM) {_CRED}")
    router: RouterConfig
    controller: IdentityConfig
    device: IdentityConfig = Field(description="the device side's identity (omni-emulator or omni-bridge)")
    operator: IdentityConfig

    @model_validator(mode="after")
    def _distinct(self) -> "SecurityConfig":
        users = [self.controller.user, self.device.user, self.operator.user]
        if len(set(users)) != len(users):
            raise ValueError(f"controller, bridge and operator need distinct users, got {users}")
        return self


# ------------------------------------------------------------------------ recording
class RecordingConfig(_Cfg):
    """The MCAP flight recorder (omni_hil.recording.recorder)."""

    enabled: bool = Field(description="record every cycle to MCAP")
    compression: Literal["zstd", "lz4", "none"] = Field(description="chunk compression")
    chunk_interval_s: Pos = Field(description="a chunk is closed at least this often: the most a kill -9 can lose [s]")
    queue_records: Annotated[int, Field(ge=16, description="bounded queue between the loop and the writer thread; overflow is dropped and counted [records]")]
    rotate_max_bytes: Annotated[int, Field(ge=1_000_000, description="start a new file past this size [bytes]")]
    rotate_max_s: Pos = Field(description="start a new file past this age [s]")
    viz_rate_hz: Pos = Field(description="rate of the Foxglove channels (joint states, transforms) [Hz]")
    on_write_error: Literal["continue", "stop"] = Field(description=(
        "a failing write (disk full, I/O error): continue the loop unrecorded and mark it, or stop the controller safely"))
    foxglove_port: Annotated[int, Field(ge=0, le=65535, description="port of the live Foxglove WebSocket server on 127.0.0.1 (0: any free port)")]
    writer_sched: Literal["idle", "normal"] = Field(description=(
        "the daemon's recorder process: idle = SCHED_IDLE, only CPU time the loop does not want (Linux); "
        "normal = niced by writer_nice"))
    writer_nice: Annotated[int, Field(ge=0, le=19, description=(
        "with writer_sched normal (or where SCHED_IDLE is refused), the recorder process runs this much "
        "nicer than the daemon [nice steps]"))]
    batch_records: Annotated[int, Field(ge=1, le=1000, description=(
        "the daemon hands its records to the recorder process this many at a time, in one pickle and one "
        "write: fewer wake-ups of that process and half the pickling at 1 kHz; a kill -9 of the daemon "
        "loses the records of an unfinished batch [records]"))] = 1


# ---------------------------------------------------------------------- sim / root
class SimConfig(_Cfg):
    """The lock-step sim's own choices (omni-hil sim, and what runs it: robustness, twin). The
    daemon and the bridge never read it, so a config may leave the section out: each field
    then takes the default below, the emulator's plant with no command delay."""

    plant: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$", description=(
        "the plant omni-hil sim runs, by its name in the omni_hil.plants entry points: emulator (the "
        "emulator's, configured by the emulator section), or one an installed package registers"))] = "emulator"
    plant_config: dict[str, Any] | None = Field(default=None, description=(
        "the section of a plant that brings its own config class (its Config), validated by that class; "
        "null for the emulator"))
    command_delay_periods: Annotated[float, Field(ge=0.0, le=1.0, description=(
        "lock-step sim: the command answering a state takes effect this many control periods after that state "
        "(0: at once; 1: at the device's next tick, as the bridge applies it at 1 kHz); the plant holds the "
        "previous command until then. A multiple of emulator.physics_dt_s. The emulator process has its real "
        "delay instead [periods]"))] = 0.0


class OmniConfig(_Cfg):
    """The root of the tree: one file configures the controller, the device facts, and the
    device side it runs with. ``emulator``, ``bridge`` and ``sim`` belong to their consumers
    (omni-emulator and sim; omni-bridge; the lock-step sim): a config for a real device needs
    no emulator and no sim section (configs/real-omni.yaml), and one for the emulator no
    bridge section. A
    consumer asks for its section with ``require``."""

    loop: LoopConfig
    device: DeviceConfig
    kinematics: KinematicsConfig
    estimator: VelocityEstimatorConfig
    reference: ReferenceConfig
    controller: ControllerConfig
    safety: SafetyConfig
    transport: TransportConfig
    security: SecurityConfig
    daemon: DaemonConfig
    realtime: RealtimeConfig
    recording: RecordingConfig
    emulator: EmulatorConfig | None = Field(default=None, description="the emulated device (omni-emulator, omni-hil sim, demo)")
    bridge: BridgeConfig | None = Field(default=None, description="the real device's bridge (omni-bridge)")
    sim: SimConfig = Field(default_factory=SimConfig, description=(
        "the lock-step sim (omni-hil sim, robustness, twin); optional: the daemon and the bridge never read it"))

    def require(self, section: str):
        """The section a consumer needs (emulator, bridge); a ConfigError naming it if absent."""
        value = getattr(self, section)
        if value is None:
            raise ConfigError(f"this config has no {section} section, and this command needs one "
                              f"(configs/default.yaml has one to extend)")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> "OmniConfig":
        period_s = 1.0 / self.loop.rate_hz
        if self.emulator is not None:
            ratio = period_s / self.emulator.physics_dt_s
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(
                    f"emulator.physics_dt_s ({self.emulator.physics_dt_s}) must divide the control period ({period_s} s)")
            steps = self.sim.command_delay_periods * ratio
            if abs(steps - round(steps)) > 1e-6:
                raise ValueError(f"sim.command_delay_periods ({self.sim.command_delay_periods}) must be a whole number "
                                 f"of emulator.physics_dt_s steps ({round(ratio)} to a period)")
        if self.estimator.cutoff_hz >= self.loop.rate_hz / 2:
            raise ValueError(
                f"estimator.cutoff_hz ({self.estimator.cutoff_hz}) must be below the Nyquist rate ({self.loop.rate_hz / 2} Hz)")
        if self.security.enabled:
            t = self.transport
            if t.mode != "client" or t.daemon.listen or t.device.listen or not (t.daemon.connect and t.device.connect):
                raise ValueError("security.enabled needs transport.mode: client, both sides connecting to the router "
                                 "and neither listening (a listener would let anyone in past the router)")
            if t.multicast_scouting:
                raise ValueError("security.enabled needs transport.multicast_scouting: false")
            if self.security.tls:
                eps = list(t.daemon.connect) + list(t.device.connect) + list(self.security.router.listen)
                plain = [e for e in eps if not e.startswith("tls/")]
                if plain:
                    raise ValueError(f"security.tls needs tls/ endpoints everywhere, not {plain}")
        if self.bridge is not None:
            ratio = self.bridge.servo_rate_hz / self.loop.rate_hz
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(f"bridge.servo_rate_hz ({self.bridge.servo_rate_hz}) must be a whole multiple of "
                                 f"loop.rate_hz ({self.loop.rate_hz}): the bridge publishes one state every that many ticks")
            ids = [d.device_id or self.transport.device_id for d in self.bridge.devices]
            if len(set(ids)) != len(ids):
                raise ValueError(f"bridge.devices: device ids must be distinct, got {ids}")
        for where, q0 in (("emulator.initial_q_rad", self.emulator.initial_q_rad if self.emulator else None),
                          ("bridge.inkwell_theta_rad", self.bridge.inkwell_theta_rad if self.bridge else None)):
            if q0 is None:
                continue
            inside = all(lo <= q <= hi for lo, hi, q in zip(self.device.joint_min_rad, self.device.joint_max_rad, q0))
            if not inside or not self.device.elbow_min_rad <= q0[2] - q0[1] <= self.device.elbow_max_rad:
                raise ValueError(f"{where} {q0} lies outside the joint limits")
        return self

    @property
    def watchdog_ns(self) -> int:
        """The device side's watchdog (device.watchdog_periods loop periods) [ns]."""
        return round(self.device.watchdog_periods * self.loop.period_ns)

    @property
    def servo_ticks_per_state(self) -> int:
        return round(self.bridge.servo_rate_hz / self.loop.rate_hz)

    @property
    def physics_substeps(self) -> int:
        return round(1.0 / (self.loop.rate_hz * self.require("emulator").physics_dt_s))
