"""The tracking chain's pixel-error covariance (``[motion] weighting = "tracking"``,
stereovo/motion.py tracking_chain): the weight is the better one where the errors come as the
tracker makes them and the worse one where every pixel is independent (its mutant), R_pnp stays
consistent under it; the residual moments (stereovo/pixel_noise.py) recover the chain's variances
and show no chain where there is none."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy import stats

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.motion import MotionEstimator, predict, prediction_jacobian, tracking_chain
from stereovo.pixel_noise import ResidualMoments

RIG = StereoRig(fx=721.5377, fy=721.5377, u0=609.56, v0=172.85, baseline=0.5372, width=1242, height=375)
P_TRUE = np.array([0.002, 0.003, -0.001, 0.05, -0.01, -0.8])  # alpha, beta, gamma, tx, ty, tz: 0.8 m ahead
T, M = 0.18, 0.18  # px: the temporal pass's error and a stereo match's, each pass equally noisy


def street(rng: np.random.Generator, n: int = 250) -> np.ndarray:
    """Two facades 4-60 m ahead, 6 m either side of the camera (x right, y down, z forward)."""
    z = rng.uniform(4.0, 60.0, n)
    x = np.where(rng.random(n) < 0.5, -6.0, 6.0) + rng.normal(0.0, 0.3, n)
    return np.column_stack([x, rng.uniform(-3.0, 1.5, n), z])


def epoch(rng: np.random.Generator, chain: bool, A: float = 0.0):
    """One epoch's points X_p (triangulated from the noisy previous pair), current (uL, vL, uR, vR)
    and previous (uL, vL, uR). ``chain``: errors as the tracker makes them (current uL = t + a,
    uR = t + m_c, previous uR = m_p, previous uL exact; a of sigma A); otherwise every pixel
    independent."""
    X = street(rng)
    prev = predict(np.zeros(6), X, RIG, jacobian=False)[0].copy()
    cur = predict(P_TRUE, X, RIG, jacobian=False)[0].copy()
    n = len(X)
    if chain:
        t = rng.normal(0.0, T, (n, 2))
        prev[:, 2] += rng.normal(0.0, M, n)
        cur[:, :2] += t + rng.normal(0.0, A, (n, 2))
        cur[:, 2:] += t + rng.normal(0.0, M, (n, 2))
    else:
        prev += rng.normal(0.0, 0.15, prev.shape)
        cur += rng.normal(0.0, 0.15, cur.shape)
    return RIG.triangulate(prev[:, :2], prev[:, 2]), cur, prev[:, :3]


@functools.lru_cache(maxsize=None)
def run(weighting: str, chain: bool, trials: int = 150, seed: int = 3, A: float = 0.0):
    """Motion errors (trials, 6), NEES under R_pnp, and the residual moments of the fits."""
    rng = np.random.default_rng(seed)
    est = MotionEstimator(RIG, MotionConfig(weighting=weighting))
    moments = ResidualMoments()
    errors, nees = [], []
    for _ in range(trials):
        X_p, cur, prev = epoch(rng, chain, A)
        e = est.estimate(X_p, cur, prev_obs=prev)
        inl = e.inliers
        moments.add_fit(e.params, X_p[inl], cur[inl], prev[inl], RIG)
        d = e.params - P_TRUE
        errors.append(d)
        nees.append(float(d @ np.linalg.solve(e.R_pnp, d)))
    return np.array(errors), np.array(nees), moments


def test_the_moments_solve_for_the_chains_variances():
    """At the true motion (the algebra; a fit's residuals have lost the share of t that the motion
    absorbs, 15 % here)."""
    A = 0.08
    rng = np.random.default_rng(5)
    moments = ResidualMoments()
    for _ in range(100):
        X_p, cur, prev = epoch(rng, True, A)
        pred = predict(P_TRUE, X_p, RIG, jacobian=False)[0][:, :3]
        moments.add(cur[:, :3] - pred, prediction_jacobian(P_TRUE, prev, RIG, "left"))
    t2, a2, m2 = moments.variances()
    assert t2 == pytest.approx(T**2, rel=0.1)
    assert a2 == pytest.approx(A**2, rel=0.3)
    assert m2 == pytest.approx(M**2, rel=0.1)


def test_each_model_predicts_the_residual_correlation_of_its_own_errors():
    """Errors made by the chain: the residuals' uL / uR correlation and uR / uL variance ratio are
    the pure chain's prediction, not the independent model's; made independently (the mutant of the
    data): the other way round."""
    for chain, right, wrong in ((True, "pure_chain", "independent"), (False, "independent", "pure_chain")):
        _, _, m = run("triangulation", chain=chain, trials=60)
        measured = np.array(m.measured())
        assert np.abs(measured - getattr(m, right)()).max() < 0.1
        assert np.abs(measured - getattr(m, wrong)()).max() > 0.3


def rms(errors: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(errors**2, axis=0))


def test_the_chains_weight_is_the_better_one_where_the_tracker_makes_the_errors():
    e_chain, _, _ = run("tracking", chain=True)
    e_indep, _, _ = run("triangulation", chain=True)
    # yaw, lateral and forward translation (beta, tx, tz): where NHC and the distance act
    assert np.all(rms(e_chain)[[1, 3, 5]] < 0.95 * rms(e_indep)[[1, 3, 5]])


def test_mutant_the_chains_weight_is_the_worse_one_where_every_pixel_is_independent():
    e_chain, _, _ = run("tracking", chain=False)
    e_indep, _, _ = run("triangulation", chain=False)
    assert np.all(rms(e_indep)[[1, 3, 5]] < rms(e_chain)[[1, 3, 5]])


def test_R_pnp_is_consistent_under_the_chains_weight():
    """The mean NEES within the chi-square 99 % band of a mean of that many 6-dof NEES. (Not a
    property that tells the models apart: eq. 4's unit-weight variance from the residuals keeps the
    independent model's NEES in the band on these epochs too, 6.4; what differs is the accuracy.)"""
    _, nees, _ = run("tracking", chain=True)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 6 * len(nees)) / len(nees)
    assert lo < nees.mean() < hi


def test_the_chain_shares_the_temporal_error_and_is_positive_definite():
    for rows, r in (("left", 3), ("separate", 4)):
        S_prev, S_cur = tracking_chain(rows)
        assert S_cur.shape == (r, r) and np.all(np.linalg.eigvalsh(S_cur) > 0)
        assert S_cur[0, 2] == 1.0 and S_cur[2, 2] == 2.0 and S_prev[2, 2] == 1.0 and S_prev[0, 0] == 0.0


def heteroscedastic_run(covariance: str, trials: int = 120, seed: int = 7) -> np.ndarray:
    """NEES of motions from points whose pixel noise grows toward the camera (0.05 px at 60 m, 0.28
    px at 4 m), where the near points are the ones that decide the translation."""
    rng = np.random.default_rng(seed)
    est = MotionEstimator(RIG, MotionConfig(weighting="triangulation", covariance=covariance))
    nees = []
    for _ in range(trials):
        X = street(rng)
        s = (0.03 + 1.0 / X[:, 2])[:, None]
        prev = predict(np.zeros(6), X, RIG, jacobian=False)[0] + s * rng.normal(size=(len(X), 4))
        cur = predict(P_TRUE, X, RIG, jacobian=False)[0] + s * rng.normal(size=(len(X), 4))
        e = est.estimate(RIG.triangulate(prev[:, :2], prev[:, 2]), cur, prev_obs=prev[:, :3])
        d = e.params - P_TRUE
        nees.append(float(d @ np.linalg.solve(e.R_pnp, d)))
    return np.array(nees)


def test_sandwich_covariance_takes_most_of_eq4s_overconfidence_where_the_decisive_points_are_noisy():
    """``[motion] covariance = "sandwich"``: eq. 4 (its mutant: one noise for every point) puts the
    mean NEES far above the chi-square 99 % band (23 here); the sandwich removes at least two thirds
    of that excess over 6. Neither is in the band: with equal noise on every point eq. 4 gives 7.1
    and the sandwich 8.2 on these streets (a known small-sample excess of the estimator)."""
    lo, hi = stats.chi2.ppf([0.005, 0.995], 6 * 120) / 120
    eq4, sandwich = heteroscedastic_run("eq4").mean(), heteroscedastic_run("sandwich").mean()
    assert eq4 > hi
    assert sandwich - 6.0 < (eq4 - 6.0) / 3.0
