"""The stereo pair's unknown disparity offset, estimated online from each epoch's two stereo pairs.

A rectified pair whose right camera is yawed by psi against its calibration shifts every right-image
column by about ``delta = fx * psi`` pixels (a constant disparity offset; a small baseline error acts
alike at one depth). Eq. 2 then triangulates every point at ``fx b / (d - delta)`` instead of
``fx b / d``: near points move little, far points a lot, and the motion that fits them best is off in
scale and, where near and far points are not spread alike to the left and right (a car drives beside
parked cars, the road opens on the other side), in yaw. On the KITTI extracts a shift of 0.15 px
moves VO's horizontal RMS by 10-15 % (``results/kitti/disparity_offset.md``).

The offset is observable without any reference: with the wrong delta no single rigid motion fits
near and far points at once. Each epoch fits its inliers' two stereo pairs by maximum likelihood,
the motion, delta and every point free (:func:`two_view_offset`), which gives that epoch's own
delta_k and its information I_k; the running estimate is their information-weighted mean with the
start value as a prior worth ``prior_epochs`` times the first epoch's information:

    delta = (sum_k I_k delta_k + n_prior I_1 delta_0) / (sum_k I_k + n_prior I_1),

applied once it is more than ``floor`` from delta_0: on the clean rendered drives of an exactly
calibrated rig the estimate ends -0.012 to +0.004 px, an effect of rendering and tracking that is no
offset (applying it doubled VO's 0.01-0.06 % errors there), where the KITTI extracts give +0.04 to
-0.25 px. Each epoch's motion is estimated with the running delta of the epochs before the previous
one (the previous epoch's fit runs while the next pair is tracked: stereovo/odometry.py). Hand-written: no
library estimates a stereo rig's disparity offset from a VO's own tracks.
"""

from __future__ import annotations

import numpy as np

from stereovo.camera import StereoRig
from stereovo.geometry import euler_rotation
from stereovo.motion import STEREO_ROWS


def scale_right_columns(right: np.ndarray, u0: float, scale: float) -> np.ndarray:
    """Right-image pixels (n, 2) with their columns scaled about the principal point's column,
    u_R -> u0 + (1 + scale) (u_R - u0) (``MotionConfig.right_column_scale``); rows unchanged. A rectified
    pair whose right image is magnified by m against the left (its focal length off by m) needs
    scale = -m / (1 + m). Unlike the offset, the scale leaves no trace in a fit's residuals: forward
    motion turns its disparity error, growing with the column, into a yaw-rate bias. Scale 0 returns
    ``right`` itself (the pixels as measured, their dtype kept)."""
    if scale == 0.0:
        return right
    out = np.array(right, dtype=float)
    out[:, 0] = u0 + (1.0 + scale) * (out[:, 0] - u0)
    return out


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


MAX_STEP = 2.0  # px: an epoch's own estimate this far from the running one is a failed fit
#: Gauss-Newton iterations of the front end's per-epoch fit, which starts at the epoch's fitted
#: motion: 3 move delta_k by under 0.01 px from 5 on the KITTI extracts, and VO's RMS there by under 1 %
ONLINE_ITERATIONS = 3


def _stereo_pixels(X: np.ndarray, rig: StereoRig) -> np.ndarray:
    """(uL, vL, uR) of points X (n, 3) in a left camera frame: eq. 2, the rig's projection."""
    return np.column_stack([rig.project(X), rig.project(X, right=True)[:, 0]])


def epoch_offset(params: np.ndarray, tracks, inliers: np.ndarray, rig: StereoRig, delta: float) -> tuple[float, float]:
    """:func:`two_view_offset` of one epoch's ``tracks`` (a StereoTracks) at the indices ``inliers``,
    from the motion ``params`` fitted at ``delta``."""
    return two_view_offset(params, *epoch_pixels(tracks, inliers), rig, delta, ONLINE_ITERATIONS)


def epoch_pixels(tracks, inliers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two stereo pairs' (uL, vL, uR) of one epoch's ``tracks`` at the indices ``inliers``,
    right columns as measured: the ``prev`` and ``cur`` of :func:`two_view_offset`."""
    prev = np.column_stack([tracks.prev_left[inliers], tracks.prev_right[inliers, 0]]).astype(float)
    cur = np.column_stack([tracks.cur_left[inliers], tracks.cur_right[inliers, 0]]).astype(float)
    return prev, cur


def two_view_offset(params: np.ndarray, prev: np.ndarray, cur: np.ndarray, rig: StereoRig, delta: float,
                    iterations: int = 5) -> tuple[float, float]:
    """One epoch's own estimate of delta and its information (1 / px^2), from its inliers.

    The maximum-likelihood fit of the two stereo pairs with equal pixel noise on all six (uL, vL, uR)
    of a point: unknowns the motion p (eq. 1), delta, and every point X_i (in the previous camera),
    so that neither pair's noise is carried into the other as points triangulated from the previous
    pair alone would (unbiased on synthetic tracks: tests/test_disparity_offset.py).
    Gauss-Newton with the points eliminated (Schur complement, 3x3 blocks batched): per point the
    residuals r = obs + delta (0, 0, 1) - pred, pred = (uL, vL, uR) of X_i in the previous pair and
    of R X_i + T in the current one. The information is the reduced normal matrix's, delta given p
    marginalised, over the residual variance (3 dof per point: 6 pixels, 3 unknowns; 7 global).

    ``prev``, ``cur`` (n, 3): the pixels (uL, vL, uR), right columns as measured; ``params`` the
    motion fitted at ``delta``, where Gauss-Newton starts. Returns (nan, 0) where the epoch cannot
    tell delta: the car standing (the two pairs then agree at any delta), a singular point block, or
    an estimate more than ``MAX_STEP`` px from ``delta`` (no calibration residual is that large).
    """
    try:
        with np.errstate(all="ignore"):
            theta, S, sigma2 = _two_view_fit(params, prev, cur, rig, delta, iterations)
            delta_k = float(theta[6])
            info = float((S[6, 6] - S[6, :6] @ np.linalg.solve(S[:6, :6], S[:6, 6])) / max(sigma2, 1e-12))
    except np.linalg.LinAlgError:
        return float("nan"), 0.0
    if not (np.isfinite(delta_k) and np.isfinite(info)) or abs(delta_k - delta) > MAX_STEP:
        return float("nan"), 0.0
    return delta_k, info


def two_view_motion(params: np.ndarray, prev: np.ndarray, cur: np.ndarray, rig: StereoRig, delta: float,
                    iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The same maximum-likelihood fit with delta held: the motion (eq. 1's six parameters) with
    every point free, and its covariance sigma^2 S^-1 (the points marginalised). Not the front
    end's estimate (RANSAC + Gauss-Newton on triangulated points, eq. 3-4): bench.two_view measures
    the two side by side."""
    with np.errstate(all="ignore"):
        theta, S, sigma2 = _two_view_fit(params, prev, cur, rig, delta, iterations, free_delta=False)
    return theta[:6], sigma2 * np.linalg.inv(S[:6, :6])


#: right-column terms beyond the offset that the two-view fit can take as unknowns, each a function of
#: the measured right column u_R: "scale" the right image's column scale about u0 (its coefficient is
#: ``MotionConfig.right_column_scale``), "quadratic" a disparity error growing as ((u_R - u0) / fx)^2
COLUMN_TERMS = {"scale": lambda u_r, rig: u_r - rig.u0, "quadratic": lambda u_r, rig: ((u_r - rig.u0) / rig.fx) ** 2}


def two_view_column_terms(params: np.ndarray, prev: np.ndarray, cur: np.ndarray, rig: StereoRig, delta: float,
                          terms: tuple[str, ...], iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`two_view_offset` with more of the right columns' calibration free: the offset and each of
    ``terms`` (:data:`COLUMN_TERMS`), the right column read as u_R + delta + sum_j c_j f_j(u_R).
    Returns (delta, c_1, ...) and their information matrix (the motion marginalised, over the
    residual variance). What bench.right_scale asks of the images alone; not the front end's."""
    with np.errstate(all="ignore"):
        theta, S, sigma2 = _two_view_fit(params, prev, cur, rig, delta, iterations, terms=terms)
        info = (S[6:, 6:] - S[6:, :6] @ np.linalg.solve(S[:6, :6], S[:6, 6:])) / max(sigma2, 1e-12)
    return theta[6:], info


def column_terms_over_epochs(epochs, rig: StereoRig, terms: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`two_view_column_terms` of every epoch in ``epochs`` ((params, prev, cur, delta) each, as
    the front end's offset fit takes them), information-weighted: (delta, c_1, ...) and their
    covariance. Epochs whose fit fails, or puts the scale beyond the configuration's limit, are left
    out; none left is a ValueError."""
    k = 1 + len(terms)
    info, weighted = np.zeros((k, k)), np.zeros(k)
    for params, prev, cur, delta in epochs:
        try:
            theta, I = two_view_column_terms(params, prev, cur, rig, delta, terms)
        except np.linalg.LinAlgError:
            continue
        scale_ok = "scale" not in terms or abs(theta[1 + terms.index("scale")]) < 0.01  # |s| < 0.01: the config's own limit
        if np.all(np.isfinite(theta)) and np.all(np.isfinite(I)) and scale_ok:
            info, weighted = info + I, weighted + I @ theta
    if not info.any():
        raise ValueError("no epoch's two-view fit could be used")
    return np.linalg.solve(info, weighted), np.linalg.inv(info)


def _two_view_fit(params, prev, cur, rig, delta, iterations, free_delta: bool = True, terms: tuple[str, ...] = ()):
    """:func:`two_view_offset`'s Gauss-Newton (delta held where not ``free_delta``; each of ``terms``,
    :data:`COLUMN_TERMS`, a further unknown after delta): returns the parameters (p, delta, terms), the
    reduced normal matrix S and the residual variance.

    Per point i the Jacobians J_X (6x3, d pred / d X_i) and J_t (6x7, d pred / d (p, delta)); the
    normal equations' blocks A_i = J_X^T J_X, B_i = J_X^T J_t, and the reduced (Schur) system over
    (p, delta):

        S = sum_i (J_t^T J_t - B_i^T A_i^-1 B_i),   g = sum_i (J_t^T r_i - B_i^T A_i^-1 J_X^T r_i).

    The sums over points are taken as one matrix product of the points' rows stacked (BLAS), not
    per point: the same sums, a fifth of the time."""
    rows = STEREO_ROWS["left"]
    n, k = len(prev), 7 + len(terms)
    theta = np.concatenate([params, [delta], np.zeros(len(terms))])
    X = rig.triangulate(prev[:, :2], prev[:, 2] + delta)
    J_t = np.zeros((n, 6, k))  # d pred / d (p, delta, terms); the previous pair's rows depend on delta alone
    J_t[:, [2, 5], 6] = -1.0
    f = np.zeros((n, 2, len(terms)))  # each term's function at the previous and current right columns
    for j, name in enumerate(terms):
        f[:, 0, j], f[:, 1, j] = COLUMN_TERMS[name](prev[:, 2], rig), COLUMN_TERMS[name](cur[:, 2], rig)
    J_t[:, [2, 5], 7:] = -f
    free = np.arange(k) if free_delta else np.r_[0:6, 7:k]  # the unknowns Gauss-Newton moves
    dXc = np.zeros((n, 3, 6))
    dXc[:, :, 3:] = np.eye(3)
    r = np.empty((n, 6))
    for it in range(iterations + 1):
        R, dR = euler_rotation(theta[:3], derivatives=True)
        Xc = X @ R.T + theta[3:6]
        r[:, :3] = prev - _stereo_pixels(X, rig)
        r[:, 3:] = cur - _stereo_pixels(Xc, rig)
        r[:, [2, 5]] += theta[6] + f @ theta[7:]  # obs + delta (0, 0, 1) + terms - pred
        dPc = rig.projection_jacobian(Xc)[:, rows]  # (n, 3, 3)
        J_X = np.concatenate([rig.projection_jacobian(X)[:, rows], dPc @ R], axis=1)  # (n, 6, 3)
        dXc[:, :, :3] = np.tensordot(X, dR, axes=([1], [2])).transpose(0, 2, 1)  # d Xc / d angle_k = (dR/d angle_k) X
        J_t[:, 3:, :6] = dPc @ dXc
        J_Xt = np.ascontiguousarray(np.swapaxes(J_X, 1, 2))
        A_inv = _inv3(J_Xt @ J_X)  # (n, 3, 3)
        B = J_Xt @ J_t  # (n, 3, k)
        C = A_inv @ B  # A_i^-1 B_i
        g_X = (J_Xt @ r[:, :, None])[:, :, 0]  # J_X^T r_i
        J_t2, B2, C2 = J_t.reshape(-1, k), B.reshape(-1, k), C.reshape(-1, k)
        S = J_t2.T @ J_t2 - B2.T @ C2
        g_t = J_t2.T @ r.reshape(-1) - C2.T @ g_X.reshape(-1)  # B^T A^-1 g_X = C^T g_X (A symmetric)
        if it == iterations:
            break
        d_t = np.zeros(k)
        S_f = S[np.ix_(free, free)]
        d_t[free] = np.linalg.solve(S_f + 1e-12 * np.trace(S_f) * np.eye(len(free)), g_t[free])
        theta = theta + d_t
        X = X + (A_inv @ g_X[:, :, None])[:, :, 0] - C @ d_t
    sigma2 = float(np.sum(r**2)) / max(3 * n - len(free), 1)
    return theta, S, sigma2


def _inv3(A: np.ndarray) -> np.ndarray:
    """Inverses of 3x3 matrices A (n, 3, 3) by their adjugate: numpy's batched inverse calls LAPACK
    once per matrix, seven times slower at this size. A singular block raises like np.linalg.inv."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    adj = np.empty_like(A)
    adj[:, 0, 0], adj[:, 0, 1], adj[:, 0, 2] = e * i - f * h, c * h - b * i, b * f - c * e
    adj[:, 1, 0], adj[:, 1, 1], adj[:, 1, 2] = f * g - d * i, a * i - c * g, c * d - a * f
    adj[:, 2, 0], adj[:, 2, 1], adj[:, 2, 2] = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * adj[:, 0, 0] + b * adj[:, 1, 0] + c * adj[:, 2, 0]
    if not np.all(np.isfinite(det)) or np.any(det == 0.0):
        raise np.linalg.LinAlgError("singular 3x3 point block")
    return adj / det[:, None, None]


class DisparityOffsetEstimate:
    """The running estimate of delta (px): the information-weighted mean of the epochs' own estimates
    (:func:`two_view_offset`) and the start value, which weighs ``prior_epochs`` times the first
    epoch's information; ``delta`` the value applied (beyond ``floor``, or the start value)."""

    def __init__(self, prior_epochs: float, initial: float = 0.0, floor: float = 0.0):
        self.prior_epochs = prior_epochs
        self.initial = initial
        self.floor = floor
        self.estimate = initial  # the running estimate
        self.delta = initial  # the offset applied: the estimate once it is beyond the floor
        self._info = 0.0  # sum of the epochs' information
        self._weighted = 0.0  # sum of information * estimate
        self._info_first: float | None = None
        self.epochs = 0

    def add(self, delta_k: float, info_k: float) -> None:
        """One epoch's own estimate and its information."""
        if not (np.isfinite(delta_k) and np.isfinite(info_k)) or info_k <= 0.0:
            return  # an epoch whose points cannot tell delta (no depth spread) says nothing
        if self._info_first is None:
            self._info_first = info_k
        self._info += info_k
        self._weighted += info_k * delta_k
        prior = self.prior_epochs * self._info_first
        self.estimate = (self._weighted + prior * self.initial) / (self._info + prior)
        self.delta = self.estimate if abs(self.estimate - self.initial) > self.floor else self.initial
        self.epochs += 1

    @property
    def sigma(self) -> float:
        """Standard error of delta (px), from the epochs' information."""
        return float(1.0 / np.sqrt(self._info)) if self._info > 0 else float("inf")
