"""Motion estimation (eq. 1-4) on synthetic geometry: exactness, covariance consistency, outliers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.geometry import euler_rotation
from stereovo.motion import MotionEstimator, predict, triangulation_whitening
from stereovo.types import PNP_PARAM_ORDER


def scipy_R(angles) -> np.ndarray:
    """The oracle of eq. 1's rotation: scipy's intrinsic XYZ, Rx(alpha) Ry(beta) Rz(gamma)."""
    return Rotation.from_euler("XYZ", angles).as_matrix()

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)


def scene(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Points of a street-like scene in front of the previous camera (x right, y down, z forward)."""
    X = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-4, 1.6, n), rng.uniform(4, 60, n)])
    return X


def random_motion(rng: np.random.Generator) -> np.ndarray:
    """[alpha, beta, gamma, tx, ty, tz]: about 1 m forward (T_z < 0, docs/PAPER-NOTES.md note 1) and small rotations."""
    return np.concatenate([rng.normal(0, 0.01, 3), [rng.normal(0, 0.05), rng.normal(0, 0.02), -rng.uniform(0.5, 1.5)]])


def observe(X_p: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact current observations (uL, vL, uR, vR) by independent code (not motion.predict), inside both images."""
    C = X_p @ scipy_R(p[:3]).T + p[3:]
    obs = np.column_stack([
        RIG.fx * C[:, 0] / C[:, 2] + RIG.u0,
        RIG.fy * C[:, 1] / C[:, 2] + RIG.v0,
        RIG.fx * (C[:, 0] - RIG.baseline) / C[:, 2] + RIG.u0,
        RIG.fy * C[:, 1] / C[:, 2] + RIG.v0,
    ])  # fmt: skip
    inside = (C[:, 2] > 1) & np.all((obs[:, [0, 2]] > 0) & (obs[:, [0, 2]] < RIG.width), axis=1)
    inside &= (obs[:, 1] > 0) & (obs[:, 1] < RIG.height)
    return X_p[inside], obs[inside]


def test_rotation_derivatives_match_finite_differences():
    a = np.array([0.3, -0.2, 0.1])
    R, dR = euler_rotation(a, derivatives=True)
    np.testing.assert_allclose(R, scipy_R(a), atol=1e-15)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        num = (scipy_R(a + e) - scipy_R(a - e)) / 2e-6
        np.testing.assert_allclose(dR[k], num, atol=1e-8)


def test_batched_rotation_and_derivatives_equal_one_at_a_time():
    """euler_rotation expands its product one way for a batch (arrays) and another for one rotation
    (floats): both must give the same matrices and derivatives."""
    a = np.random.default_rng(3).uniform(-3, 3, (4, 5, 3))
    R, dR = euler_rotation(a, derivatives=True)
    assert R.shape == (4, 5, 3, 3) and dR.shape == (4, 5, 3, 3, 3)
    for idx in np.ndindex(4, 5):
        R1, dR1 = euler_rotation(a[idx], derivatives=True)
        np.testing.assert_allclose(R[idx], R1, atol=1e-15)
        np.testing.assert_allclose(dR[idx], dR1, atol=1e-15)
        np.testing.assert_allclose(R1, scipy_R(a[idx]), atol=1e-15)


def test_design_matrix_matches_finite_differences():
    rng = np.random.default_rng(1)
    X, p = scene(rng, 30), random_motion(rng)
    _, H = predict(p, X, RIG)
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1e-6
        num = (predict(p + e, X, RIG, False)[0] - predict(p - e, X, RIG, False)[0]) / 2e-6
        np.testing.assert_allclose(H[..., k], num, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("seed", range(5))
def test_exact_projections_recover_the_motion(seed):
    rng = np.random.default_rng(seed)
    p = random_motion(rng)
    X, obs = observe(scene(rng), p)
    est = MotionEstimator(RIG).estimate(X, obs)
    assert not isinstance(est, str), est
    np.testing.assert_allclose(est.params, p, atol=1e-6)
    assert est.inliers.all()


def test_covariance_is_consistent_with_the_error():
    """NEES of 0.5 px noise over many trials lies in the chi-square 95% band for 6 DoF (eq. 4)."""
    rng = np.random.default_rng(7)
    est = MotionEstimator(RIG)
    nees = []
    for _ in range(150):
        p = random_motion(rng)
        X, obs = observe(scene(rng, 300), p)
        e = est.estimate(X, obs + rng.normal(0, 0.5, obs.shape))
        assert not isinstance(e, str), e
        d = e.params - p
        nees.append(d @ np.linalg.solve(e.R_pnp, d))
    n = len(nees)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * n) / n
    assert lo < np.mean(nees) < hi, f"mean NEES {np.mean(nees):.2f} outside [{lo:.2f}, {hi:.2f}]"


def test_covariance_order_is_the_documented_one():
    """R_pnp rows follow PNP_PARAM_ORDER: translation along the optical axis is known worse than the
    lateral one and rotations are in radians (far smaller variances than metres)."""
    assert PNP_PARAM_ORDER == ("alpha", "beta", "gamma", "tx", "ty", "tz")
    rng = np.random.default_rng(3)
    p = random_motion(rng)
    X, obs = observe(scene(rng), p)
    e = MotionEstimator(RIG).estimate(X, obs + rng.normal(0, 0.5, obs.shape))
    var = np.diag(e.R_pnp)
    assert var[:3].max() < var[3:].min()
    assert var[5] > var[3]


@pytest.mark.parametrize("seed", range(4))
def test_ransac_rejects_40_percent_gross_outliers(seed):
    rng = np.random.default_rng(100 + seed)
    p = random_motion(rng)
    X, obs = observe(scene(rng, 500), p)
    bad = rng.random(len(X)) < 0.4
    offsets = rng.uniform(8, 60, (bad.sum(), 4)) * rng.choice([-1, 1], (bad.sum(), 4))
    obs = obs.copy()
    obs[bad] += offsets
    e = MotionEstimator(RIG).estimate(X, obs)
    assert not isinstance(e, str), e
    np.testing.assert_allclose(e.params, p, atol=1e-6)
    assert not e.inliers[bad].any()
    assert e.inliers[~bad].mean() > 0.99


def test_ransac_with_noise_and_outliers_stays_within_its_covariance():
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(20):
        p = random_motion(rng)
        X, obs = observe(scene(rng, 500), p)
        obs = obs + rng.normal(0, 0.5, obs.shape)
        bad = rng.random(len(X)) < 0.4
        obs[bad] += rng.uniform(8, 60, (bad.sum(), 4)) * rng.choice([-1, 1], (bad.sum(), 4))
        e = MotionEstimator(RIG).estimate(X, obs)
        d = e.params - p
        worst = max(worst, float(d @ np.linalg.solve(e.R_pnp, d)))
    assert worst < stats.chi2.ppf(0.999, 6)


def test_too_few_points_give_a_reason_not_a_crash():
    rng = np.random.default_rng(0)
    p = random_motion(rng)
    X, obs = observe(scene(rng, 8), p)
    out = MotionEstimator(RIG, MotionConfig(min_inliers=12)).estimate(X, obs)
    assert isinstance(out, str) and "usable stereo tracks" in out


def _noisy_stereo_trial(rng, sigma):
    """Points observed with noise in the previous stereo pair (so triangulated with error) and now."""
    p = random_motion(rng)
    X_true, obs = observe(scene(rng, 300), p)
    prev = np.column_stack([
        RIG.fx * X_true[:, 0] / X_true[:, 2] + RIG.u0,
        RIG.fy * X_true[:, 1] / X_true[:, 2] + RIG.v0,
        RIG.fx * (X_true[:, 0] - RIG.baseline) / X_true[:, 2] + RIG.u0,
    ]) + rng.normal(0, sigma, (len(X_true), 3))  # fmt: skip
    X_p = RIG.triangulate(prev[:, :2], prev[:, 2])
    return p, X_p, obs + rng.normal(0, sigma, obs.shape), prev


def test_triangulation_weighting_is_consistent_where_identity_is_not():
    """With noise in the previous pair too, eq. 4 with P = I understates the error; the
    triangulation weighting (P from the propagated stereo error) keeps NEES in its band."""
    rng = np.random.default_rng(21)
    results = {}
    for weighting in ("identity", "triangulation"):
        est = MotionEstimator(RIG, MotionConfig(weighting=weighting, inlier_threshold=3.0))
        r = np.random.default_rng(rng.integers(1 << 30))
        nees = []
        for _ in range(120):
            p, X_p, obs, prev = _noisy_stereo_trial(r, 0.3)
            e = est.estimate(X_p, obs, None, prev)
            d = e.params - p
            nees.append(d @ np.linalg.solve(e.R_pnp, d))
        results[weighting] = np.mean(nees)
    n = 120
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * n) / n
    assert results["identity"] > hi, results
    assert lo < results["triangulation"] < hi, results


def test_whitening_doubles_the_pixel_variance_for_a_standing_camera():
    """Sanity of the weighting: with no motion, the predicted pixels are the previous ones, so the
    covariance of each current pixel doubles (own noise + propagated noise): W = I / sqrt(2) on u, v."""
    X = np.array([[1.0, 0.5, 20.0], [-2.0, -1.0, 35.0]])
    prev = np.column_stack([RIG.project(X)[:, 0], RIG.project(X)[:, 1], RIG.project(X, right=True)[:, 0]])
    W = triangulation_whitening(np.zeros(6), prev, RIG)
    Sigma = np.linalg.inv(np.swapaxes(W, 1, 2) @ W)
    np.testing.assert_allclose(np.diagonal(Sigma, axis1=1, axis2=2), 2.0, rtol=1e-9)


def _tracks_with_vertical_disparity(rng, p, offset, slope=0.0):
    """Stereo tracks of a street scene whose right image sits ``offset + slope * (u - u0)`` px lower
    than the left (a rectification's residual vertical disparity), in both frames; no other error."""
    from stereovo.tracking import StereoTracks

    X_p = scene(rng, 300)
    X_p, _ = observe(X_p, p)
    X_c = X_p @ scipy_R(p[:3]).T + p[3:]

    def pair(X):
        left = RIG.project(X)
        right = RIG.project(X, right=True)
        right[:, 1] += offset + slope * (right[:, 0] - RIG.u0)
        return left.astype(np.float32), right.astype(np.float32)

    (pl, pr), (cl, cr) = pair(X_p), pair(X_c)
    return StereoTracks(np.arange(len(X_p)), pl, pr, cl, cr)


@pytest.mark.parametrize("offset, slope", [(-0.35, 0.0), (-0.15, -0.0005)])
def test_left_rows_are_immune_to_residual_vertical_disparity(offset, slope):
    """KITTI's rectified pairs keep a vertical disparity (-0.35 px on raw 0039, a slope along the
    rows on sequence 00). With the paper's four rows, each pixel weighted as independent
    ("triangulation"), every current vR residual carries it and the fit turns half of it into pitch
    (offset) or roll (slope) each epoch: that mutant must show the bias, while the default rows
    (uL, vL, uR) recover the motion. So do the four rows under the default tracking-chain weight,
    which takes vR as vL plus the stereo match's own error: a row offset between the images is then
    a match error, which no rotation (moving vL and vR alike) explains."""
    from stereovo.config import Config
    from stereovo.odometry import StereoOdometry

    rng = np.random.default_rng(5)
    p = random_motion(rng)
    tracks = _tracks_with_vertical_disparity(rng, p, offset, slope)
    errors = {}
    for rows, weighting in (("left", "tracking"), ("separate", "triangulation"), ("separate", "tracking")):
        cfg = Config()
        cfg.motion.stereo_rows, cfg.motion.weighting = rows, weighting
        vo = StereoOdometry(RIG, cfg)
        X_p, obs, prev, _ = vo.observations(tracks)
        est = vo.estimator.estimate(X_p, obs, None, prev)
        assert not isinstance(est, str), est
        errors[rows, weighting] = est.params[:3] - p[:3]
    # half the offset (or half the slope, as a roll) per epoch, within a factor of 2
    axis, expected = (0, abs(offset) / (2 * RIG.fy)) if slope == 0 else (2, abs(slope) / 2)
    assert 0.5 * expected < abs(errors["separate", "triangulation"][axis]) < 2 * expected, (errors, expected)
    np.testing.assert_allclose(errors["left", "tracking"], 0.0, atol=1e-6)  # pixels are float32, as the tracker's
    np.testing.assert_allclose(errors["separate", "tracking"], 0.0, atol=1e-6)


def test_projection_jacobian_matches_finite_differences_of_eq_2():
    """StereoRig.projection_jacobian, the one Jacobian of eq. 2 (VO's H, its weighting, the synthetic R_pnp)."""
    rig = StereoRig(718.0, 718.0, 607.0, 185.0, 0.54, 1242, 375)
    X = np.array([[1.5, -0.4, 12.0], [-3.0, 1.2, 30.0], [0.2, 0.9, 6.0]])
    J = rig.projection_jacobian(X)

    def pixels(P):
        return np.concatenate([rig.project(P), rig.project(P, right=True)], axis=-1)[..., [0, 1, 2, 3]]

    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-5
        num = (pixels(X + e) - pixels(X - e)) / 2e-5
        np.testing.assert_allclose(J[:, :, k], num, rtol=1e-6, atol=1e-6)
