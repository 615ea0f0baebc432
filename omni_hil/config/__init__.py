"""The one configuration tree of omni-hil: the schema (``schema``: every section, its fields and
units) and its loading (``loading``: files, overrides, recorded configs, errors)."""

from omni_hil.config.schema import (  # noqa: F401
    ConfigError, Pos, NonNeg, Vec3, PosVec3, NonNegVec3, PosVec2, DeviceConfig, LoopConfig, KinematicsConfig,
    VelocityEstimatorConfig, ReferenceConfig, RobustAdaptiveConfig, PdGravityConfig, LawName,
    ControllerConfig, SafetyConfig, EndpointsConfig, TransportConfig, DaemonConfig, PlantConfig,
    FrictionConfig, HardStopConfig, NoiseConfig, MismatchConfig, EmulatorConfig, JointMapConfig,
    BridgeDeviceConfig, BridgeConfig, RealtimeConfig, IdentityConfig, RouterConfig, SecurityConfig,
    RecordingConfig, SimConfig, OmniConfig,
)
from omni_hil.config.loading import (  # noqa: F401
    format_validation_error, default_config_dir, default_config_path, config_names, config_path,
    parse_overrides, override_labels, field_paths, did_you_mean,
    config_from_dict, load_config, MOVED_FIELDS, moved_path, config_from_recorded, with_overrides,
    emulator_or_default,
)
