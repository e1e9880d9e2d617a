"""The stereo disparity offset, estimated online from the two stereo pairs of each epoch
(stereovo/disparity_offset.py): recovered on synthetic tracks whatever its value (property, with a
mutant), the scale bias it causes removed, the start value's prior acting as stated."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from stereovo.camera import StereoRig
from stereovo.config import Config
from stereovo.disparity_offset import DisparityOffsetEstimate
from stereovo.odometry import StereoOdometry
from stereovo.tracking import StereoTracks

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)
SIGMA_PX = 0.15  # pixel noise of every tracked coordinate (the KITTI extracts: residual RMS 0.15-0.18 px)


def _project(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left (u, v) and right (u, v) of camera-frame points, by independent code (not the rig's)."""
    u = RIG.fx * X[:, 0] / X[:, 2] + RIG.u0
    v = RIG.fy * X[:, 1] / X[:, 2] + RIG.v0
    return np.column_stack([u, v]), np.column_stack([u - RIG.fx * RIG.baseline / X[:, 2], v])


def epoch_tracks(rng: np.random.Generator, delta_true: float) -> tuple[StereoTracks, np.ndarray]:
    """One epoch of a street scene seen before and after a forward motion of about 1 m, with pixel
    noise, the right image's columns off by -delta_true (what ``delta`` undoes); and the true T."""
    n = 300
    X_p = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-4, 1.6, n), rng.uniform(4, 60, n)])
    angles = rng.normal(0, 0.01, 3)
    T = np.array([rng.normal(0, 0.05), rng.normal(0, 0.02), -rng.uniform(0.8, 1.2)])
    X_c = X_p @ Rotation.from_euler("XYZ", angles).as_matrix().T + T
    (pl, pr), (cl, cr) = _project(X_p), _project(X_c)
    ok = (X_c[:, 2] > 2) & np.all((cl > 0) & (cl < [RIG.width, RIG.height]), axis=1) & (cr[:, 0] > 0)
    noisy = [a[ok] + rng.normal(0, SIGMA_PX, a[ok].shape) for a in (pl, pr, cl, cr)]
    noisy[1][:, 0] -= delta_true
    noisy[3][:, 0] -= delta_true
    noisy[3][:, 1] = noisy[2][:, 1] + rng.normal(0, SIGMA_PX, ok.sum())  # the right match's row follows the left
    return StereoTracks(np.arange(ok.sum()), *(a.astype(np.float32) for a in noisy)), T


def run_epochs(delta_true: float, seed: int, epochs: int, config: Config, estimate_cls=None):
    """The odometry's motion step over synthetic epochs; returns it and the relative errors of |T|."""
    vo = StereoOdometry(RIG, config)
    if estimate_cls is not None:
        mc = config.motion
        vo.disparity_offset = estimate_cls(mc.disparity_offset_prior_epochs, mc.disparity_offset, mc.disparity_offset_floor)
    rng = np.random.default_rng(seed)
    tracks, _ = epoch_tracks(rng, delta_true)
    vo.motion_from_tracks(tracks, 0, 0.0)
    scale_errors = []
    for k in range(1, epochs + 1):
        tracks, T = epoch_tracks(rng, delta_true)
        vo._last_params = None  # each epoch a fresh scene: no motion prior from the last one
        m = vo.motion_from_tracks(tracks, k, 0.1 * k)
        assert m.ok, m.message
        scale_errors.append(np.linalg.norm(m.T) / np.linalg.norm(T) - 1.0)
    return vo, np.array(scale_errors)


def _config(prior_epochs: float = 0.0, estimate: bool = True, floor: float = 0.0) -> Config:
    cfg = Config()
    cfg.motion.estimate_disparity_offset = estimate
    cfg.motion.disparity_offset_prior_epochs = prior_epochs
    cfg.motion.disparity_offset_floor = floor
    return cfg


DELTAS = st.floats(-0.5, 0.5)

SEEDS = st.integers(0, 2**31 - 1)


@settings(max_examples=5, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(DELTAS, SEEDS)
def test_the_offset_is_recovered_whatever_its_value(delta_true, seed):
    """With no prior the estimate is the data's: within 4 of its own standard errors of the truth
    (over 24 seeds at delta 0 its mean was +0.0006 +- 0.0013 px: no bias to allow for)."""
    vo, _ = run_epochs(delta_true, seed, 40, _config())
    est = vo.disparity_offset
    assert abs(est.delta - delta_true) <= 4 * est.sigma, (est.delta, delta_true, est.sigma)


class WrongWay(DisparityOffsetEstimate):
    """The mutant: each epoch's estimate reflected about the running value (the offset's correction
    applied with the wrong sign, so every epoch pushes away from the truth)."""

    def add(self, delta_k: float, info_k: float) -> None:
        super().add(2 * self.delta - delta_k, info_k)


def test_the_recovery_property_catches_a_wrong_way_update():
    def broken(case) -> bool:
        delta_true, seed = case
        vo, _ = run_epochs(delta_true, seed, 40, _config(), WrongWay)
        return abs(vo.disparity_offset.delta - delta_true) > 4 * vo.disparity_offset.sigma

    found = find(st.tuples(DELTAS.filter(lambda d: abs(d) > 0.1), SEEDS), broken,
                 settings=settings(max_examples=10, deadline=None, database=None, phases=[Phase.generate]))  # fmt: skip
    assert found is not None


def test_estimating_the_offset_removes_the_scale_bias_it_causes():
    """An unknown 0.3 px offset (the pair sees more disparity than there is) puts every point nearer
    and makes the motions shorter, by about 1.3 % here; estimated, the later epochs keep a tenth of it
    at most."""
    _, off = run_epochs(0.3, 11, 60, _config(estimate=False))
    _, on = run_epochs(0.3, 11, 60, _config())
    assert off.mean() < -0.005
    assert abs(on[20:].mean()) < abs(off[20:].mean()) / 10, (on[20:].mean(), off[20:].mean())


def test_the_start_value_weighs_as_many_epochs_as_the_prior_says():
    """prior_epochs = N: after N epochs of data the estimate sits about half way from the start value
    (0) to the data's value; with far more data it reaches the data's."""
    few, _ = run_epochs(0.4, 3, 10, _config(prior_epochs=10.0))
    many, _ = run_epochs(0.4, 3, 80, _config(prior_epochs=10.0))
    assert 0.12 < few.disparity_offset.delta < 0.28
    assert many.disparity_offset.delta > 0.32


def test_a_fixed_offset_is_applied_and_not_estimated():
    cfg = _config(estimate=False)
    cfg.motion.disparity_offset = 0.3
    vo, errors = run_epochs(0.3, 5, 20, cfg)
    assert vo.disparity_offset.delta == 0.3 and vo.disparity_offset.epochs == 0
    _, unknown = run_epochs(0.3, 5, 20, _config(estimate=False))
    assert abs(errors.mean()) < abs(unknown.mean()) / 5


def test_the_estimate_is_applied_only_beyond_the_floor():
    """Below the floor the estimate runs but the offset applied stays at the start value."""
    small, _ = run_epochs(0.015, 7, 40, _config(floor=0.03))
    large, _ = run_epochs(0.1, 7, 40, _config(floor=0.03))
    assert small.disparity_offset.delta == 0.0 and 0.0 < small.disparity_offset.estimate < 0.03
    assert large.disparity_offset.delta == large.disparity_offset.estimate
    assert abs(large.disparity_offset.estimate - 0.1) < 4 * large.disparity_offset.sigma


@pytest.mark.parametrize("key, value", [("disparity_offset_prior_epochs", -1.0), ("disparity_offset", float("nan"))])
def test_bad_offset_settings_are_refused_by_name(key, value):
    from stereovo.errors import StereoVOError

    with pytest.raises(StereoVOError, match=rf"\[motion\] {key} must be"):
        Config.from_dict({"motion": {key: value}})


def test_point_block_inverse_matches_lapack_and_refuses_a_singular_block():
    """The fit inverts its 3x3 point blocks by their adjugate (faster than LAPACK per block)."""
    from stereovo.disparity_offset import _inv3

    rng = np.random.default_rng(3)
    J = rng.normal(size=(50, 6, 3))
    A = np.swapaxes(J, 1, 2) @ J
    np.testing.assert_allclose(_inv3(A), np.linalg.inv(A), rtol=1e-10, atol=1e-12)
    A[7] = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])  # rank one
    with pytest.raises(np.linalg.LinAlgError):
        _inv3(A)


def test_two_view_motion_recovers_the_motion_within_its_own_covariance():
    """``two_view_motion`` (the offset's fit with delta held; bench.two_view compares it with the
    front end's estimate): on synthetic epochs with the offset known, its translation errs by what
    its covariance says (the NEES summed over 40 epochs within chi-square's 99 % band for 120 dof);
    started from a guessed motion and left unrefined (mutant: 0 iterations) it does not."""
    from scipy.stats import chi2

    from stereovo.disparity_offset import epoch_pixels, two_view_motion

    rng = np.random.default_rng(21)
    nees = {5: 0.0, 0: 0.0}
    for _ in range(40):
        tracks, T = epoch_tracks(rng, 0.2)
        prev, cur = epoch_pixels(tracks, np.arange(len(tracks)))
        guess = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, -1.0]
        for iterations in nees:
            p, cov = two_view_motion(guess, prev, cur, RIG, 0.2, iterations=iterations)
            e = p[3:] - T
            nees[iterations] += float(e @ np.linalg.solve(cov[3:, 3:], e))
    low, high = chi2.ppf([0.005, 0.995], 3 * 40)
    assert low < nees[5] < high
    assert nees[0] > high
