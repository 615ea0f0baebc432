"""A plant from an installed package: found by its omni_hil.plants entry point, with its
own config class validating sim.plant_config; the emulator stays the default. In-process:
the package is "installed" in a temporary directory on sys.path (tests/support/laws.py
does the same for laws)."""

from __future__ import annotations

import math
import sys
import textwrap

import pytest

from omni_hil.config import ConfigError
from tests.support.config import make_config

PLANT = '''
    import math
    from pydantic import BaseModel, ConfigDict, Field


    class PointArm:
        """Three independent joints: inertia and viscous damping, no gravity, no stops."""

        class Config(BaseModel):
            model_config = ConfigDict(frozen=True, extra="forbid")
            inertia_kgm2: float = Field(gt=0)
            damping_nm_s_per_rad: float = Field(ge=0)

        made = []

        def __init__(self, cfg, config):
            self.c, self.dt = config, cfg.require("emulator").physics_dt_s
            self.rad_per_count = 2 * math.pi / cfg.device.counts_per_rev
            self.q, self.qd, self.tau, self.t_ns = list(cfg.emulator.initial_q_rad), [0.0] * 3, (0.0,) * 3, 0
            PointArm.made.append(self)

        def read_counts(self):
            return tuple(math.floor(q / self.rad_per_count + 0.5) for q in self.q)

        def apply_torque(self, tau_nm):
            self.tau = tuple(tau_nm)
            return self.tau

        def advance(self, n_steps):
            for _ in range(n_steps):
                for i in range(3):
                    self.qd[i] += self.dt * (self.tau[i] - self.c.damping_nm_s_per_rad * self.qd[i]) / self.c.inertia_kgm2
                    self.q[i] += self.dt * self.qd[i]
                self.t_ns += round(self.dt * 1e9)
'''


@pytest.fixture
def point_arm(tmp_path, monkeypatch):
    root = tmp_path / "site"
    root.mkdir()
    (root / "point_arm_plant.py").write_text(textwrap.dedent(PLANT))
    info = root / "point_arm_plant-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: point-arm-plant\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[omni_hil.plants]\npoint_arm = point_arm_plant:PointArm\n")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.delitem(sys.modules, "point_arm_plant", raising=False)
    yield
    sys.modules.pop("point_arm_plant", None)


def test_sim_runs_an_installed_plant_with_its_own_config(point_arm):
    from omni_hil.tools import sim

    cfg = make_config(**{"sim.plant": "point_arm",
                         "sim.plant_config": {"inertia_kgm2": 1e-3, "damping_nm_s_per_rad": 0.01}})
    s = sim.run(cfg, 0.5)
    (arm,) = sys.modules["point_arm_plant"].PointArm.made
    assert arm.c.inertia_kgm2 == 1e-3 and arm.t_ns > 0
    assert s["cycles"] == 50 and all(math.isfinite(v) for v in arm.q)


def test_its_config_class_refuses_a_bad_key_naming_it(point_arm):
    from omni_hil.tools import sim

    cfg = make_config(**{"sim.plant": "point_arm", "sim.plant_config": {"inertia_kgm2": 1e-3, "dampng": 0.01}})
    with pytest.raises(ConfigError, match=r"sim.plant_config \(point_arm's Config\): .*dampng"):
        sim.make_plant(cfg)


def test_an_unknown_plant_lists_the_installed_ones(point_arm):
    from omni_hil.tools import sim

    with pytest.raises(ConfigError, match=r"sim.plant: .*'nope'.*installed: .*emulator.*point_arm"):
        sim.make_plant(make_config(**{"sim.plant": "nope"}))


def test_the_default_plant_is_the_emulator(cfg):
    from device_emulator.plant import Plant
    from omni_hil.tools import sim

    assert cfg.sim.plant == "emulator" and isinstance(sim.make_plant(cfg), Plant)
