"""The stereo pair's unknown disparity offset, estimated online from the reprojection residuals.

A rectified pair whose right camera is yawed by psi against its calibration shifts every right-image
column by about ``delta = fx * psi`` pixels (a constant disparity offset; a small baseline error acts
alike at one depth). Eq. 2 then triangulates every point at ``fx b / (d - delta)`` instead of
``fx b / d``: near points move little, far points a lot, and the motion that fits them best is off in
scale and, where near and far points are not spread alike to the left and right (a car drives beside
parked cars, the road opens on the other side), in yaw. On the KITTI extracts a shift of 0.15 px
moves VO's horizontal RMS by 10-15 % (``results/kitti/disparity_offset.md``).

The offset is observable without any reference: with the wrong delta, no single rigid motion fits
near and far points at once, so the inliers' whitened sum of squared residuals (SSR), with the
motion re-fitted, is smallest at the true delta. Each epoch contributes the curvature ``a`` and
slope ``b`` of its SSR (in units of its own residual variance) at the current estimate, measured by
central differences; the estimate is the minimiser of the sum of the epochs' quadratics

    delta = (sum_k a_k delta_k - b_k) / (sum_k a_k + n_prior a_1),

where delta_k is the estimate epoch k was evaluated at and the prior (delta = 0, worth ``n_prior``
times the first epoch's curvature) keeps the first epochs from jumping. Hand-written: no library
estimates a stereo rig's disparity offset from a VO's own residuals.
"""

from __future__ import annotations

import numpy as np

from stereovo.camera import StereoRig
from stereovo.motion import STEREO_ROWS, gauss_newton, triangulation_whitening


def stereo_observations(prev_left: np.ndarray, prev_right_u: np.ndarray, cur_left: np.ndarray,
                        cur_right: np.ndarray, rig: StereoRig, delta: float):
    """Eq. 2 inverted with the disparity offset undone (right columns + delta): previous points X_p,
    current observations (uL, vL, uR, vR) and previous (uL, vL, uR), for the motion estimate."""
    u_r_prev = np.asarray(prev_right_u, dtype=float) + delta
    X_p = rig.triangulate(prev_left, u_r_prev)
    cur_right = np.asarray(cur_right, dtype=float)
    obs = np.column_stack([np.asarray(cur_left, dtype=float), cur_right[:, 0] + delta, cur_right[:, 1]])
    prev = np.column_stack([np.asarray(prev_left, dtype=float), u_r_prev])
    return X_p, obs, prev


def ssr_slope_curvature(params: np.ndarray, prev_left, prev_right_u, cur_left, cur_right, rig: StereoRig,
                        delta: float, step: float, residual_rms: float, stereo_rows: str, weighting: str,
                        iterations: int = 4):
    """(b, a): slope and curvature in delta of one epoch's whitened SSR / sigma^2 over its inliers.

    ``params`` and ``residual_rms`` are the epoch's converged fit at ``delta`` (the estimator's final,
    Gauss-Newton, whitened with ``weighting`` as there), so SSR / sigma^2 there is the number of
    residuals; at delta -+ step the motion is re-fitted from ``params``.
    """
    rows = STEREO_ROWS[stereo_rows]
    sigma2 = max(residual_rms, 1e-6) ** 2
    f = {0.0: float(len(prev_left) * len(rows))}
    W = None
    if weighting == "triangulation":  # the weights of the fit at delta, held: only the residuals move
        prev = stereo_observations(prev_left, prev_right_u, cur_left, cur_right, rig, delta)[2]
        W = triangulation_whitening(params, prev, rig, stereo_rows)
    for h in (-step, step):
        X_p, obs, _ = stereo_observations(prev_left, prev_right_u, cur_left, cur_right, rig, delta + h)
        with np.errstate(all="ignore"):
            _, _, L = gauss_newton(params, X_p, obs[:, rows], rig, iterations, W, rows)
        f[h] = float(L @ L) / sigma2
    return (f[step] - f[-step]) / (2 * step), (f[step] + f[-step] - 2 * f[0.0]) / step**2


class DisparityOffsetEstimate:
    """The running estimate of delta (px): one quadratic per epoch, a prior at zero (module docstring)."""

    def __init__(self, prior_epochs: float, initial: float = 0.0):
        self.prior_epochs = prior_epochs
        self.initial = initial
        self.delta = initial
        self._A = 0.0  # sum of curvatures
        self._B = 0.0  # sum of a_k delta_k - b_k
        self._a_first: float | None = None
        self.epochs = 0

    def add(self, slope: float, curvature: float) -> None:
        """One epoch's SSR slope and curvature, evaluated at the current ``delta``."""
        if not (np.isfinite(slope) and np.isfinite(curvature)) or curvature <= 0.0:
            return  # a flat or ill-conditioned epoch says nothing about delta
        if self._a_first is None:
            self._a_first = curvature
        self._A += curvature
        self._B += curvature * self.delta - slope
        prior = self.prior_epochs * self._a_first
        self.delta = (self._B + prior * self.initial) / (self._A + prior)
        self.epochs += 1

    @property
    def sigma(self) -> float:
        """Standard error of delta (px) if the residuals are white at their own variance."""
        return float(np.sqrt(2.0 / self._A)) if self._A > 0 else float("inf")
