"""Each image region's own pixel noise as the weight of eq. 3-4 (stereovo/regional_noise.py).

The bands must measure what each row's residuals do there, follow a change within their memory,
and, in the estimator, take most of a noisy, outward-biased image border's pull off the motion (what
the real KITTI frames show: results/kitti/error_sources.md). The mutant weighs the border up
instead of down.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.motion import MotionEstimator
from stereovo.regional_noise import RegionalNoise

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)


def feed(noise: RegionalNoise, rng, epochs: int, border_sigma: float, sigma: float = 0.2) -> None:
    for _ in range(epochs):
        u = rng.uniform(0, RIG.width, 400)
        s_h = np.where(u > 0.9 * RIG.width, border_sigma, sigma)
        r = np.column_stack([rng.normal(0, s_h), rng.normal(0, sigma, len(u)), rng.normal(0, s_h)])
        noise.add(u, r)


def test_the_bands_measure_each_rows_own_noise():
    noise = RegionalNoise(10, 5.0, RIG.width)
    assert noise.row_sigmas(np.array([10.0])) is None  # nothing seen yet: no weights
    feed(noise, np.random.default_rng(1), 40, border_sigma=0.5)
    border, centre = noise.row_sigmas(np.array([0.95 * RIG.width, 0.5 * RIG.width]))
    np.testing.assert_allclose(border, [2.5, 1.0, 2.5], rtol=0.15)  # horizontal rows only
    np.testing.assert_allclose(centre, [1.0, 1.0, 1.0], rtol=0.15)


def test_the_weights_follow_a_change_of_noise_within_their_memory():
    rng = np.random.default_rng(2)
    noise = RegionalNoise(10, 5.0, RIG.width)
    feed(noise, rng, 40, border_sigma=0.5)
    feed(noise, rng, 20, border_sigma=0.2)  # four memories later
    border = noise.row_sigmas(np.array([0.95 * RIG.width]))[0]
    np.testing.assert_allclose(border, [1.0, 1.0, 1.0], rtol=0.15)


def observe(X_p: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact current (uL, vL, uR, vR) of X_p after the motion p (small angles: R ~ I + [a]x)."""
    from scipy.spatial.transform import Rotation

    C = X_p @ Rotation.from_euler("XYZ", p[:3]).as_matrix().T + p[3:]
    return np.column_stack([RIG.fx * C[:, 0] / C[:, 2] + RIG.u0, RIG.fy * C[:, 1] / C[:, 2] + RIG.v0,
                            RIG.fx * (C[:, 0] - RIG.baseline) / C[:, 2] + RIG.u0, RIG.fy * C[:, 1] / C[:, 2] + RIG.v0])  # fmt: skip


def trial(rng):
    """A street whose right side is near (parked cars, facades), a forward step, and pixels whose
    outer tenth on either side scatters 3x more; returns the noisy pixels and, apart, the 0.4 px
    outward shift of that border, so that a fit with and without it sees the same noise."""
    n = 400
    X = np.column_stack([rng.uniform(-6, 6, n), rng.uniform(-3, 1.5, n), rng.uniform(8, 50, n)])
    near_right = rng.random(n) < 0.5
    X[near_right] = np.column_stack([rng.uniform(3, 6, near_right.sum()), rng.uniform(-2, 1.5, near_right.sum()),
                                     rng.uniform(5, 15, near_right.sum())])  # fmt: skip
    p = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    prev = observe(X, np.zeros(6))[:, :3]
    cur = observe(X, p)
    ok = np.all((cur[:, [0, 2]] > 0) & (cur[:, [0, 2]] < RIG.width), axis=1) & np.all((prev[:, [0, 2]] > 0), axis=1)
    X, prev, cur = X[ok], prev[ok], cur[ok]
    prev = prev + rng.normal(0, 0.2, prev.shape)
    x = (cur[:, 0] - RIG.u0) / RIG.u0
    border = np.abs(x) > 0.8
    s_h = np.where(border, 0.6, 0.2)
    shift = np.zeros_like(cur)
    for col in (0, 2):
        cur[:, col] += rng.normal(0, s_h)
        shift[:, col] = np.where(border, 0.4 * np.sign(x), 0.0)
    cur[:, 1] += rng.normal(0, 0.2, len(cur))
    cur[:, 3] = cur[:, 1]
    return p, RIG.triangulate(prev[:, :2], prev[:, 2]), cur, shift, prev


def border_pull(weights: str) -> float:
    """Mean yaw the border's outward shift adds to the fit (rad per epoch): each epoch fitted with
    and without the shift on the same noise, the bands learning from the shifted data."""
    rng = np.random.default_rng(7)
    est = MotionEstimator(RIG, MotionConfig(inlier_threshold=3.0))
    noise = RegionalNoise(10, 5.0, RIG.width)
    pull = []
    for k in range(60):
        p, X_p, obs, shift, prev = trial(rng)
        sigmas = noise.row_sigmas(prev[:, 0]) if weights != "none" else None
        if sigmas is not None and weights == "inverted":
            sigmas = 1.0 / sigmas
        shifted, plain = (est.estimate(X_p, o, None, prev, sigmas) for o in (obs + shift, obs))
        noise.add_fit(shifted.params, X_p[shifted.inliers], (obs + shift)[shifted.inliers], prev[shifted.inliers, 0], RIG)
        if k >= 10:  # the bands have seen ten epochs
            pull.append(shifted.params[1] - plain.params[1])
    return float(np.mean(pull))


def test_weighting_by_region_takes_most_of_a_biased_borders_pull_off_the_yaw():
    plain, regional = border_pull("none"), border_pull("regional")
    assert abs(plain) > 5e-6  # rad per epoch: the biased border does pull (0.05 mrad/s at 10 Hz)
    assert abs(regional) < 0.5 * abs(plain), (plain, regional)


def test_mutation_weighing_the_border_up_pulls_harder():
    assert abs(border_pull("inverted")) > abs(border_pull("none"))


@pytest.mark.parametrize("key, value", [("regional_noise_bands", 0), ("regional_noise_memory", 0.0)])
def test_a_bad_value_names_its_key(key, value):
    from stereovo.config import Config
    from stereovo.errors import StereoVOError

    with pytest.raises(StereoVOError, match=rf"\[motion\] {key}"):
        Config.from_dict({"motion": {key: value}})
