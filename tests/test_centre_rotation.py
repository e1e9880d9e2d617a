"""Rotation from libviso2's centre-weighted fit, translation re-fit with it held
(``[motion] rotation_from = "centre"``; stereovo/motion.py, centre_rotation).

The two steps must be the joint fit where every point weighs the same, the held parameters must
stay held, and on a street whose image borders are noisy and biased outward (what the real KITTI
frames show: results/kitti/regional_noise.md) most of the border's pull must come off the yaw.
The mutant weighs the borders up instead of down. On a real drive VO's yaw-rate bias against the
gyro must shrink to within two standard errors of zero.
"""

from __future__ import annotations

import numpy as np
import pytest

import stereovo.motion as motion
from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.motion import MotionEstimator, centre_rotation, gauss_newton, triangulation_whitening

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)
ROWS = motion.STEREO_ROWS["left"]


def observe(X_p: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact current (uL, vL, uR, vR) of X_p after the motion p."""
    from scipy.spatial.transform import Rotation

    C = X_p @ Rotation.from_euler("XYZ", p[:3]).as_matrix().T + p[3:]
    return np.column_stack([RIG.fx * C[:, 0] / C[:, 2] + RIG.u0, RIG.fy * C[:, 1] / C[:, 2] + RIG.v0,
                            RIG.fx * (C[:, 0] - RIG.baseline) / C[:, 2] + RIG.u0, RIG.fy * C[:, 1] / C[:, 2] + RIG.v0])  # fmt: skip


def street(rng, n: int = 400):
    """A street whose right side is near (parked cars, facades), a forward step with a little yaw,
    and noisy pixels whose outer tenth on either side scatters 3x more; returns the motion, the
    triangulated previous points, the noisy current pixels, the previous ones, and apart the 0.4 px
    outward shift of the borders, so that a fit with and without it sees the same noise."""
    X = np.column_stack([rng.uniform(-6, 6, n), rng.uniform(-3, 1.5, n), rng.uniform(8, 50, n)])
    near_right = rng.random(n) < 0.5
    k = int(near_right.sum())
    X[near_right] = np.column_stack([rng.uniform(3, 6, k), rng.uniform(-2, 1.5, k), rng.uniform(5, 15, k)])
    p = np.array([0.0, 0.002, 0.0, 0.0, 0.0, -1.0])
    prev, cur = observe(X, np.zeros(6))[:, :3], observe(X, p)
    ok = np.all((cur[:, [0, 2]] > 0) & (cur[:, [0, 2]] < RIG.width), axis=1) & np.all(prev[:, [0, 2]] > 0, axis=1)
    X, prev, cur = X[ok], prev[ok], cur[ok]
    prev = prev + rng.normal(0, 0.2, prev.shape)
    x = (cur[:, 0] - RIG.u0) / RIG.u0
    border = np.abs(x) > 0.8
    shift = np.zeros_like(cur)
    for col in (0, 2):
        cur[:, col] += rng.normal(0, np.where(border, 0.6, 0.2))
        shift[:, col] = np.where(border, 0.4 * np.sign(x), 0.0)
    cur[:, 1] += rng.normal(0, 0.2, len(cur))
    cur[:, 3] = cur[:, 1]
    return p, RIG.triangulate(prev[:, :2], prev[:, 2]), cur, prev, shift


def border_pull(rotation_from: str) -> float:
    """Mean yaw the borders' outward shift adds to the fit (rad per epoch), each epoch fitted with
    and without the shift on the same noise."""
    rng = np.random.default_rng(7)
    est = MotionEstimator(RIG, MotionConfig(inlier_threshold=3.0, rotation_from=rotation_from))
    pull = []
    for _ in range(40):
        p, X_p, obs, prev, shift = street(rng)
        shifted, plain = (est.estimate(X_p, o, None, prev) for o in (obs + shift, obs))
        pull.append(shifted.params[1] - plain.params[1])
    return float(np.mean(pull))


def test_with_equal_weights_the_two_steps_are_the_joint_fit():
    rng = np.random.default_rng(3)
    p, X_p, obs, prev, _ = street(rng)
    start = np.zeros(6)
    W = triangulation_whitening(p, prev, RIG, "left")
    joint, H_j, L_j = gauss_newton(start, X_p, obs[:, ROWS], RIG, 10, W, ROWS)
    two, H_t, L_t = centre_rotation(start, X_p, obs[:, ROWS], W, RIG, ROWS, np.ones(len(X_p)), 10)
    np.testing.assert_allclose(two, joint, atol=1e-9)
    np.testing.assert_allclose(L_t, L_j, atol=1e-7)
    assert np.abs(two - p).max() < 0.05  # and it is the motion (a test of the street itself)


def test_gauss_newton_leaves_the_held_parameters_where_they_are():
    rng = np.random.default_rng(4)
    p, X_p, obs, prev, _ = street(rng)
    start = np.array([0.001, -0.003, 0.002, 0.0, 0.0, 0.0])
    out, _, _ = gauss_newton(start, X_p, obs[:, ROWS], RIG, 10, None, ROWS, free=slice(3, 6))
    np.testing.assert_array_equal(out[:3], start[:3])
    assert np.abs(out[3:] - start[3:]).max() > 0.5  # the free ones moved (about 1 m forward)


def test_rotation_from_the_centre_takes_most_of_a_biased_borders_pull_off_the_yaw():
    joint, centre = border_pull("joint"), border_pull("centre")
    assert abs(joint) > 5e-6  # rad per epoch: the biased borders do pull (0.05 mrad/s at 10 Hz)
    assert abs(centre) < 0.5 * abs(joint), (joint, centre)


def test_mutation_weighing_the_borders_up_pulls_harder(monkeypatch):
    joint = border_pull("joint")
    monkeypatch.setattr(motion, "centre_sigmas", lambda uL, u0, floor: 1.0 / (np.abs(uL - u0) / u0 + floor))
    assert abs(border_pull("centre")) > abs(joint)


def test_an_unknown_rotation_source_and_a_bad_floor_are_named():
    from stereovo.config import Config
    from stereovo.errors import StereoVOError

    with pytest.raises(StereoVOError, match=r"\[motion\] rotation_from"):
        Config.from_dict({"motion": {"rotation_from": "far"}})
    with pytest.raises(StereoVOError, match=r"\[motion\] centre_weight_floor"):
        Config.from_dict({"motion": {"centre_weight_floor": 0.0}})


def test_on_the_real_drive_the_yaw_rate_bias_against_the_gyro_goes(kitti_raw_drive):
    """VO's yaw-rate bias against the OXTS gyro (taken with the record's delay) on the shared raw
    drive: the default's lies more than two standard errors from zero, the centre rotation's within."""
    from bench.vo_real import oxts_rates
    from stereovo.config import Config
    from stereovo.datasets import open_dataset
    from stereovo.diagnostics import motion_error_statistics, motion_rates
    from stereovo.pipeline import run_vo

    ds = open_dataset(kitti_raw_drive)
    bias = {}
    for source in ("joint", "centre"):
        cfg = Config()
        cfg.motion.rotation_from = source
        motions, _ = run_vo(ds, cfg, progress=False)
        s = motion_error_statistics(motion_rates(motions)[0], oxts_rates(ds))["yaw_rate"]
        bias[source] = (s["mean"], s["sem"])
    (m_j, se_j), (m_c, se_c) = bias["joint"], bias["centre"]
    assert abs(m_j) > 2 * se_j, bias
    assert abs(m_c) < 2 * se_c, bias
