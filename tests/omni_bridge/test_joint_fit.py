"""The joint map fitted from a sweep of (HD angles, HD tip position): synthetic sweeps from
known maps, with encoder quantisation and position noise, give the map back, clearly ahead
of every other sign and elbow choice; sweeps that cannot determine it are refused."""

import math

import numpy as np
import pytest
import yaml

from omni_bridge.joint_fit import Fit, Geometry, _canonical, fit_joint_map, fit_to_yaml, pose_error_mm
from omni_bridge.joint_map import JointMap
from omni_hil.config.schema import JointMapConfig
from omni_hil.control.kinematics import forward

GEOMETRY = Geometry(l1_m=0.133, l2_m=0.133, ly_m=0.023, lz_m=0.168)   # configs/default.yaml
COUNT_RAD = 2.0 * math.pi / 15000                                       # device.counts_per_rev
POSITION_SIGMA_MM = 0.05

# (map, frame offset t [mm]): the default, flipped signs, offsets up to ±0.5 rad, relative elbows
CASES = [
    (JointMap((-1, 1, 1), (0.0, 0.0, 0.0), False), (0.0, 0.0, 0.0)),
    (JointMap((-1, 1, 1), (0.05, -0.26, 0.1), False), (12.0, -65.0, 88.0)),
    (JointMap((1, -1, 1), (0.5, -0.5, 0.3), False), (-21.0, -33.0, -36.0)),
    (JointMap((-1, 1, -1), (-0.4, 0.45, -0.5), True), (17.0, -54.0, 12.0)),
    (JointMap((1, 1, 1), (0.2, -0.3, 0.5), True), (40.0, 21.0, -53.0)),
]


def sweep(jm: JointMap, t_mm, n: int, rng: np.random.Generator, spread: float = 1.0):
    """n poses inside the device's joint limits (configs/default.yaml), as the HD library
    would report them: q quantised to whole counts, p = 1000 f(θ) + t with noise."""
    theta = np.empty((n, 3))
    theta[:, 0] = rng.uniform(-0.9, 0.9, n) * spread
    theta[:, 1] = 0.5 + rng.uniform(-1.0, 1.0, n) * spread
    theta[:, 2] = np.clip(theta[:, 1] + rng.uniform(-1.1, 0.8, n) * spread, -1.0, 1.3)
    q = np.array([jm.to_hd(tuple(th)) for th in theta])
    q = np.round(q / COUNT_RAD) * COUNT_RAD
    p = np.array([[1000.0 * v for v in forward(tuple(th), *GEOMETRY)] for th in theta])
    return q, p + np.asarray(t_mm) + rng.normal(0.0, POSITION_SIGMA_MM, p.shape)


def wrapped_diff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("seed, jm, t_mm", [(i + 10, *c) for i, c in enumerate(CASES)])
def test_a_sweep_gives_its_map_back(seed, jm, t_mm):
    rng = np.random.default_rng(seed)
    q, p = sweep(jm, t_mm, 200, rng)
    fit = fit_joint_map(q, p, GEOMETRY)
    assert fit.sign == jm.sign
    assert fit.hd_elbow == ("relative" if jm.elbow_relative else "absolute")
    assert wrapped_diff(fit.offset_rad, jm.offset_rad).max() < 1e-3
    assert np.abs(np.subtract(fit.frame_offset_mm, t_mm)).max() < 0.5
    assert fit.rms_mm < 0.2 and fit.max_mm < 0.6 and fit.n == 200
    assert fit.runner_up_rms_mm > 10 * fit.rms_mm and fit.runner_up_rms_mm > 5.0
    assert all(-math.pi < o <= math.pi for o in fit.offset_rad)
    # the vectorised fit agrees with the reference kinematics, sample by sample
    errs = [pose_error_mm(fit.joint_map(), GEOMETRY, fit.frame_offset_mm, qi, pi) for qi, pi in zip(q, p)]
    assert math.isclose(math.sqrt(np.mean(np.square(errs))), fit.rms_mm, rel_tol=1e-9)
    assert math.isclose(max(errs), fit.max_mm, rel_tol=1e-9)


def test_the_elbow_convention_matters_when_only_the_wrong_one_is_allowed():
    jm, t_mm = CASES[3]
    q, p = sweep(jm, t_mm, 100, np.random.default_rng(3))
    assert fit_joint_map(q, p, GEOMETRY, elbows=("absolute",)).rms_mm > 5.0
    assert fit_joint_map(q, p, GEOMETRY, elbows=("relative",)).rms_mm < 0.2


def test_the_mirror_map_is_the_same_map_and_reported_with_the_small_turret_offset():
    """f(θ1 + π, π − θ2, −θ3) = f(θ): sign (s1, −s2, −s3) with (o1 + π, π − o2, −o3) is
    the same map; the fit names the one whose turret offset is within ±π/2."""
    jm = JointMap((-1, 1, 1), (0.1, -0.2, 0.3), False)
    mirror = JointMap((-1, -1, -1), (0.1 + math.pi, math.pi + 0.2, -0.3), False)
    for th in [(0.3, 0.3, 0.0), (-0.7, 1.2, 0.4), (0.0, -0.26, -0.5)]:
        q = jm.to_hd(th)
        p = [1000.0 * v for v in forward(th, *GEOMETRY)]
        assert pose_error_mm(mirror, GEOMETRY, (0.0, 0.0, 0.0), q, p) < 1e-9
    sign, offset = _canonical(mirror.sign, np.array(mirror.offset_rad))
    assert sign == jm.sign and wrapped_diff(offset, jm.offset_rad).max() < 1e-12
    q, p = sweep(jm, (5.0, 5.0, 5.0), 100, np.random.default_rng(4))
    fit = fit_joint_map(q, p, GEOMETRY)
    assert fit.sign == jm.sign and wrapped_diff(fit.offset_rad, jm.offset_rad).max() < 1e-3


def test_pose_error_is_zero_for_the_true_map_and_large_for_a_wrong_turret_sign():
    jm, t_mm = JointMap((-1, 1, 1), (0.05, -0.1, 0.2), False), (10.0, -20.0, 30.0)
    theta = (0.3, 0.3, 0.0)
    q = jm.to_hd(theta)
    p = tuple(1000.0 * v + t for v, t in zip(forward(theta, *GEOMETRY), t_mm))
    assert pose_error_mm(jm, GEOMETRY, t_mm, q, p) < 1e-9
    wrong = JointMap((1, 1, 1), jm.offset_rad, False)
    assert pose_error_mm(wrong, GEOMETRY, t_mm, q, p) > 20.0


def test_too_few_samples_are_refused():
    jm, t_mm = CASES[0]
    q, p = sweep(jm, t_mm, 19, np.random.default_rng(5))
    with pytest.raises(ValueError, match="19 samples"):
        fit_joint_map(q, p, GEOMETRY)


@pytest.mark.parametrize("joint, name", [(0, "turret"), (1, "shoulder"), (2, "elbow")])
def test_a_joint_that_did_not_move_is_refused_by_name(joint, name):
    jm, t_mm = CASES[0]
    q, p = sweep(jm, t_mm, 50, np.random.default_rng(6))
    q[:, joint] = q[0, joint] + np.linspace(0.0, 0.15, len(q))      # 0.15 rad: not enough
    with pytest.raises(ValueError, match=name) as err:
        fit_joint_map(q, p, GEOMETRY)
    assert "0.150 rad" in str(err.value)


def test_bad_input_is_refused():
    jm, t_mm = CASES[0]
    q, p = sweep(jm, t_mm, 50, np.random.default_rng(8))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        fit_joint_map(q, p[:-1], GEOMETRY)
    with pytest.raises(ValueError, match="elbows"):
        fit_joint_map(q, p, GEOMETRY, elbows=("sideways",))
    p[3, 1] = math.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_joint_map(q, p, GEOMETRY)


def test_the_yaml_block_reads_back_as_the_fit_and_as_a_joint_map_config():
    fit = Fit(sign=(-1, 1, -1), offset_rad=(0.0123456, -0.4999999, math.pi), hd_elbow="relative",
              frame_offset_mm=(12.3456, -65.0, 0.0004), rms_mm=0.0912, max_mm=0.21, n=200,
              runner_up_rms_mm=35.2)
    text = fit_to_yaml(fit)
    first = text.splitlines()[0]
    assert first.startswith("#") and "rms 0.091 mm" in first and "n = 200" in first
    block = yaml.safe_load(text)["joint_map"]
    assert block["sign"] == [-1, 1, -1] and block["hd_elbow"] == "relative"
    assert np.allclose(block["offset_rad"], fit.offset_rad, atol=1e-6)
    assert np.allclose(block["frame_offset_mm"], fit.frame_offset_mm, atol=1e-3)
    known = {k: v for k, v in block.items() if k in JointMapConfig.model_fields}
    JointMapConfig.model_validate(known)


def test_the_yaml_block_prints_no_negative_zero():
    """A fitted offset of -1e-9 rad or -0.0001 mm rounds to zero: 0.000, not -0.000."""
    fit = Fit(sign=(-1, 1, 1), offset_rad=(-1e-9, 0.25, -0.0), hd_elbow="absolute",
              frame_offset_mm=(-0.0001, 12.5, -3.25), rms_mm=0.05, max_mm=0.1, n=100, runner_up_rms_mm=30.0)
    block = fit_to_yaml(fit)
    assert "-0.0" not in block, block
    assert "offset_rad: [0.000000, 0.250000, 0.000000]" in block and "frame_offset_mm: [0.000, 12.500, -3.250]" in block


def test_the_fits_printed_line_shows_no_negative_zero():
    """--fit-joint-map's summary line printed frame_offset_mm [-0.0, -0.0, -0.0] for a fit of
    exactly zero (a rehearsal on the fake HD library)."""
    from omni_bridge.cli import _vec

    assert _vec([-0.0, -0.04, 1.26]) == "[+0.0, +0.0, +1.3]"
    assert _vec([-0.06]) == "[-0.1]"
