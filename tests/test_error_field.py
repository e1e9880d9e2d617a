"""A smooth error field shared by nearby points in eq. 3's weight (stereovo/error_field.py).

The basis must be a partition of unity that reproduces a linear field; the projector must be the
square root of the Woodbury weight; and in the estimator, on motions whose pixel errors carry such a
field, eq. 4's covariance must then match the motion's real error (NEES 6), where the estimator
that takes every pixel as independent (the mutant: the same data, ``error_field_share = 0``)
claims far less than its error.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereovo import error_field
from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.motion import MotionEstimator, predict

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)
NODES = (9, 3)


def test_the_hat_basis_is_a_partition_of_unity_and_reproduces_a_linear_field():
    rng = np.random.default_rng(3)
    u, v = rng.uniform(0, 1241, 500), rng.uniform(0, 376, 500)
    phi = error_field.hat_basis(u, v, 1241, 376, NODES)
    assert phi.shape == (500, 27) and np.all(phi >= 0)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0)
    nu, nv = np.meshgrid(np.linspace(0, 1241, 9), np.linspace(0, 376, 3))  # node positions, row-major
    f_nodes = (0.3 + 0.002 * nu - 0.004 * nv).ravel()
    np.testing.assert_allclose(phi @ f_nodes, 0.3 + 0.002 * u - 0.004 * v, atol=1e-12)
    with pytest.raises(ValueError, match="error_field_nodes"):
        error_field.hat_basis(u, v, 1241, 376, (1, 3))


def test_the_projector_is_the_square_root_of_the_woodbury_weight():
    rng = np.random.default_rng(4)
    B = rng.normal(size=(60, 12))
    B[:, 5] = 0.0  # a node with no point nearby
    share = 0.3
    lam = (1 - share) / share
    U, D = error_field.field_projector(B, share)
    Q = np.eye(60) - U @ np.diag(D) @ U.T
    M = np.eye(60) - B @ np.linalg.inv(B.T @ B + lam * np.eye(12)) @ B.T
    np.testing.assert_allclose(Q @ Q, M, atol=1e-10)
    np.testing.assert_allclose(error_field.project(U, D, B[:, :3]), Q @ B[:, :3], atol=1e-12)
    with pytest.raises(ValueError, match="error_field_share"):
        error_field.field_projector(B, 1.0)


def nees(share: float, trials: int = 120) -> float:
    """Mean NEES of the estimated motion under its R_pnp, over motions whose current pixels err by
    0.2 px of their own plus a field of share 0.3 on the estimator's grid (exact 3-D points)."""
    rng = np.random.default_rng(12)
    est = MotionEstimator(RIG, MotionConfig(error_field_share=share, inlier_threshold=3.0))
    p_true = np.array([0.002, -0.01, 0.001, 0.05, -0.02, 0.9])
    sigma, field_share = 0.2, 0.3
    out = []
    for _ in range(trials):
        n = 300
        X = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-3, 1.5, n), rng.uniform(5, 40, n)])
        obs = predict(p_true, X, RIG, jacobian=False)[0]
        inside = (obs[:, 0] > 0) & (obs[:, 0] < 1241) & (obs[:, 1] > 0) & (obs[:, 1] < 376) & (obs[:, 2] > 0)
        X, obs = X[inside], obs[inside]
        B = error_field.field_basis(obs[:, :2], 3, 1241, 376, NODES)
        b = rng.normal(0.0, sigma * np.sqrt(field_share / (1 - field_share)), B.shape[-1])
        noisy = obs.copy()
        noisy[:, :3] += rng.normal(0.0, sigma, (len(obs), 3)) + B @ b
        noisy[:, 3] = noisy[:, 1]
        e = est.estimate(X, noisy)
        assert not isinstance(e, str), e
        err = e.params - p_true
        out.append(err @ np.linalg.solve(e.R_pnp, err))
    return float(np.mean(out))


def test_with_the_field_in_the_weight_r_pnp_matches_the_error_and_without_it_does_not():
    # 120 draws of a chi-square with 6 dof: mean 6 with a standard error of 0.32
    assert 4.9 < nees(0.3) < 7.2
    assert nees(0.0) > 9.0  # the mutant: the same data fitted as independent pixels


def test_a_share_outside_zero_to_one_or_a_grid_too_small_is_refused_when_read():
    from stereovo.config import Config
    from stereovo.errors import StereoVOError

    for bad in (1.0, -0.1):
        with pytest.raises(StereoVOError, match=r"\[motion\] error_field_share"):
            Config.from_dict({"motion": {"error_field_share": bad}})
    with pytest.raises(StereoVOError, match=r"\[motion\] error_field_nodes"):
        Config.from_dict({"motion": {"error_field_nodes": [9]}})
    cfg = Config.from_dict({"motion": {"error_field_share": 0.3, "error_field_nodes": [9, 3]}})
    assert cfg.motion.error_field_share == 0.3 and cfg.motion.error_field_nodes == (9.0, 3.0)


def test_the_centre_rotation_fits_take_the_field_too():
    """With both options the two fits of rotation_from = "centre" run under the field's weight: a
    motion under the field's own errors is recovered, and differs from the same fit without it."""
    rng = np.random.default_rng(5)
    p_true = np.array([0.001, -0.02, 0.0, 0.02, 0.0, 0.8])
    X = np.column_stack([rng.uniform(-10, 10, 400), rng.uniform(-3, 1.5, 400), rng.uniform(5, 40, 400)])
    obs = predict(p_true, X, RIG, jacobian=False)[0]
    inside = (obs[:, 0] > 0) & (obs[:, 0] < 1241) & (obs[:, 1] > 0) & (obs[:, 1] < 376) & (obs[:, 2] > 0)
    X, obs = X[inside], obs[inside]
    B = error_field.field_basis(obs[:, :2], 3, 1241, 376, NODES)
    noisy = obs.copy()
    noisy[:, :3] += rng.normal(0.0, 0.2, (len(obs), 3)) + B @ rng.normal(0.0, 0.13, B.shape[-1])
    noisy[:, 3] = noisy[:, 1]
    fits = {s: MotionEstimator(RIG, MotionConfig(error_field_share=s, rotation_from="centre", inlier_threshold=3.0)).estimate(X, noisy)
            for s in (0.0, 0.3)}  # fmt: skip
    for e in fits.values():
        assert not isinstance(e, str)
        assert np.all(np.abs(e.params[:3] - p_true[:3]) < 2e-3) and np.all(np.abs(e.params[3:] - p_true[3:]) < 0.05)
    assert not np.allclose(fits[0.0].params, fits[0.3].params)
