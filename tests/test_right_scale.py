"""The right image's column scale (``[motion] right_column_scale``, disparity_offset.scale_right_columns):
a rectified pair whose right image is magnified against the left biases the VO's yaw during forward
motion, and the matching scale takes the bias out whatever the magnification (property, with a
mutant that corrects the wrong way); the configuration refuses a scale no calibration could need."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from stereovo.camera import StereoRig
from stereovo.config import Config
from stereovo.disparity_offset import column_terms_over_epochs, epoch_pixels, scale_right_columns
from stereovo.errors import StereoVOError
from stereovo.odometry import StereoOdometry
from stereovo.right_scale import RESOLVED_SIGMA, zero_crossing
from stereovo.tracking import StereoTracks

RIG = StereoRig(fx=721.5377, fy=721.5377, u0=609.5593, v0=172.854, baseline=0.5372, width=1242, height=375)
SIGMA_PX = 0.15  # pixel noise of every tracked coordinate (the KITTI extracts' residual RMS: 0.15-0.18 px)


def _project(X: np.ndarray, magnification: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right (u, v) of camera-frame points by independent code (not the rig's), the right
    image's columns magnified about u0 by 1 + ``magnification``."""
    u = RIG.fx * X[:, 0] / X[:, 2] + RIG.u0
    v = RIG.fy * X[:, 1] / X[:, 2] + RIG.v0
    u_r = RIG.u0 + (1.0 + magnification) * (u - RIG.fx * RIG.baseline / X[:, 2] - RIG.u0)
    return np.column_stack([u, v]), np.column_stack([u_r, v])


def epoch_tracks(rng: np.random.Generator, magnification: float) -> tuple[StereoTracks, np.ndarray]:
    """One epoch of a street (points 4-60 m ahead, walls at both sides) before and after about 1 m
    forward with a small turn, with pixel noise; and the true motion (eq. 1's angles, then T; the
    yaw is the angle about the camera's y axis, index 1)."""
    n = 300
    X_p = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-4, 1.6, n), rng.uniform(4, 60, n)])
    angles = rng.normal(0, 0.01, 3)
    T = np.array([rng.normal(0, 0.05), rng.normal(0, 0.02), -rng.uniform(0.8, 1.2)])
    X_c = X_p @ Rotation.from_euler("XYZ", angles).as_matrix().T + T
    (pl, pr), (cl, cr) = _project(X_p, magnification), _project(X_c, magnification)
    ok = (X_c[:, 2] > 2) & np.all((cl > 0) & (cl < [RIG.width, RIG.height]), axis=1) & (cr[:, 0] > 0)
    noisy = [a[ok] + rng.normal(0, SIGMA_PX, a[ok].shape) for a in (pl, pr, cl, cr)]
    noisy[3][:, 1] = noisy[2][:, 1] + rng.normal(0, SIGMA_PX, ok.sum())  # the right match's row follows the left
    return StereoTracks(np.arange(ok.sum()), *(a.astype(np.float32) for a in noisy)), np.concatenate([angles, T])


def yaw_errors(magnification: float, scale: float, seed: int, epochs: int = 30) -> np.ndarray:
    """Each epoch's VO yaw minus the true one (rad), the odometry's motion step run with ``scale``."""
    cfg = Config()
    cfg.motion.right_column_scale = scale
    cfg.motion.estimate_disparity_offset = False  # the scale alone (the offset is tested on its own)
    vo = StereoOdometry(RIG, cfg, overlap=False)
    rng = np.random.default_rng(seed)
    vo.motion_from_tracks(epoch_tracks(rng, magnification)[0], 0, 0.0)
    errors = []
    for k in range(1, epochs + 1):
        tracks, truth = epoch_tracks(rng, magnification)
        vo._last_params = None  # each epoch a fresh scene: no motion prior from the last one
        m = vo.motion_from_tracks(tracks, k, 0.1 * k)
        assert m.ok, m.message
        errors.append(m.angles[1] - truth[1])
    return np.array(errors)


def bias_in_sigmas(errors: np.ndarray) -> float:
    return float(abs(errors.mean()) / (errors.std(ddof=1) / np.sqrt(len(errors))))


def test_scaling_undoes_a_magnification_and_leaves_rows_alone():
    rng = np.random.default_rng(3)
    true = np.column_stack([rng.uniform(0, RIG.width, 50), rng.uniform(0, RIG.height, 50)])
    m = 8e-4
    seen = np.column_stack([RIG.u0 + (1 + m) * (true[:, 0] - RIG.u0), true[:, 1]])
    back = scale_right_columns(seen, RIG.u0, -m / (1 + m))
    np.testing.assert_allclose(back, true, atol=1e-9)
    np.testing.assert_array_equal(scale_right_columns(seen, RIG.u0, 0.0), seen)


def test_an_unknown_magnification_biases_the_yaw():
    """What the key is for: a right image 0.1 % magnified (0.6 px at the borders) and not corrected
    turns the VO by a steady amount each epoch, many standard errors from zero."""
    errors = yaw_errors(1e-3, 0.0, 5)
    assert bias_in_sigmas(errors) > 6, (errors.mean(), errors.std())


MAGNIFICATIONS = st.floats(-1e-3, 1e-3)
SEEDS = st.integers(0, 2**31 - 1)


@settings(max_examples=5, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(MAGNIFICATIONS, SEEDS)
def test_the_matching_scale_takes_the_yaw_bias_out(magnification, seed):
    """Whatever the magnification, VO run with scale -m / (1 + m) has no yaw bias: its mean error
    within 4 standard errors of zero."""
    errors = yaw_errors(magnification, -magnification / (1 + magnification), seed)
    assert bias_in_sigmas(errors) < 4, (magnification, errors.mean(), errors.std())


def test_the_property_catches_a_correction_the_wrong_way():
    """The mutant: the scale applied with the wrong sign (the magnification doubled, not undone)."""

    def broken(case) -> bool:
        magnification, seed = case
        return bias_in_sigmas(yaw_errors(magnification, magnification, seed)) >= 4

    found = find(st.tuples(MAGNIFICATIONS.filter(lambda m: abs(m) > 5e-4), SEEDS), broken,
                 settings=settings(max_examples=10, deadline=None, database=None, phases=[Phase.generate]))  # fmt: skip
    assert found is not None


def test_the_two_view_fit_finds_the_magnification_from_the_images_alone():
    """What bench.right_scale asks of the images: the two stereo pairs of each epoch, motion and points
    free, with the offset and the scale unknown; over 20 epochs the scale lands within 4 of its
    standard errors of the one that undoes the magnification, and many of them away from zero."""
    rng = np.random.default_rng(21)
    m = 8e-4
    epochs = []
    for _ in range(20):
        tracks, truth = epoch_tracks(rng, m)
        epochs.append((truth + rng.normal(0, 1e-3, 6), *epoch_pixels(tracks, np.arange(len(tracks))), 0.0))
    (delta, scale), cov = column_terms_over_epochs(epochs, RIG, ("scale",))
    sigma = np.sqrt(np.diag(cov))
    assert abs(scale + m / (1 + m)) < 4 * sigma[1], (scale, sigma)
    assert abs(scale) > 10 * sigma[1]
    assert abs(delta) < 4 * sigma[0], (delta, sigma)
    with pytest.raises(ValueError):
        column_terms_over_epochs([], RIG, ("scale",))


@pytest.mark.parametrize("value", [0.01, -0.02])
def test_a_scale_no_calibration_needs_is_refused_naming_the_key(value):
    with pytest.raises(StereoVOError, match=r"\[motion\] right_column_scale"):
        Config.from_dict({"motion": {"right_column_scale": value}}, "rig.toml")


def test_the_zero_crossing_is_where_the_line_through_the_biases_is_zero():
    scales = np.array([-9e-4, -6e-4, -3e-4, 0.0, 3e-4])
    means = -1.1 * (scales - (-6.5e-4))  # rad/s: -1.1 mrad/s per 1e-3, zero at -6.5e-4
    fit = zero_crossing(scales, means, np.full(5, 1.8e-4))
    assert fit.scale == pytest.approx(-6.5e-4, abs=1e-9)
    assert fit.sigma == pytest.approx(1.8e-4 / 1.1) and fit.resolved
    flat = zero_crossing(scales, 1e-3 * np.array([-0.22, -0.18, -0.2, -0.24, -0.24]), np.full(5, 1.1e-4))
    assert not flat.resolved and flat.sigma > RESOLVED_SIGMA  # raw 0039's yaw rate: 0.04 mrad/s per 1e-3
