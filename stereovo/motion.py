"""Frame-to-frame motion from stereo tracks: eq. 1 parametrisation, Gauss-Newton over the reprojection
error in BOTH current images (eq. 2-3), RANSAC with 3-point samples, and the covariance of eq. 4.

Unknowns ``p = [alpha, beta, gamma, tx, ty, tz]`` (``PNP_PARAM_ORDER``); the previous frame's
triangulated points ``C_p`` map to the current frame as ``C_c = R_p_c(alpha, beta, gamma) C_p + T``.

Observation rows (``MotionConfig.stereo_rows``). The paper's eq. 3 stacks (uL, vL, uR, vR) of each
point, with the prediction vR = vL (rectified pair), and triangulates the previous point from vL
alone. A real rectification leaves a residual vertical disparity (KITTI: -0.15 to -0.35 px, with a
slope along the rows on sequence 00); then every current vR residual carries it while the previous
frame's triangulation does not, and the fit explains half of it as a rotation each epoch: a pitch-rate
bias of -1.9 / -2.3 mrad/s on raw 0039 / 0005 and a roll-rate bias of +2.9 mrad/s on sequence 00
(``results/kitti/vo_bias.md``). "left" (default) observes (uL, vL, uR), the stereo observation of
ORB-SLAM: the right match is found from the measured left point, so its row is that row plus the
stereo match's own error and tells nothing more about the point. "separate" is the paper's four rows.

Written with numpy rather than cv2.solvePnPRansac: OpenCV's PnP fits one camera, has no Euler
parametrisation and returns no covariance, while eq. 3-4 need the joint left+right design matrix H.
The 50 RANSAC hypotheses are solved together as one batch of small Gauss-Newton problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stereovo import error_field
from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.geometry import euler_rotation
from stereovo.types import Motion, MotionStatus


#: rows of (uL, vL, uR, vR) each observation model keeps (see the module docstring)
STEREO_ROWS = {"left": [0, 1, 2], "separate": [0, 1, 2, 3]}


def predict(params: np.ndarray, X_p: np.ndarray, rig: StereoRig, jacobian: bool = True, rows: list[int] | None = None):
    """Predicted (uL, vL, uR, vR) of points X_p after the motion ``params`` (eq. 1-2), and d/dparams.

    params (..., 6); X_p (..., n, 3). Returns pred (..., n, r) and H (..., n, r, 6) (or None);
    ``rows`` selects r rows of (uL, vL, uR, vR) (``STEREO_ROWS``), all four by default.
    """
    rows = STEREO_ROWS["separate"] if rows is None else list(rows)
    R, dR = euler_rotation(params[..., :3], derivatives=True) if jacobian else (euler_rotation(params[..., :3]), None)
    Xc = X_p @ np.swapaxes(R, -1, -2) + params[..., None, 3:]
    iz = 1.0 / Xc[..., 2]
    fx_iz = rig.fx * iz
    uL = Xc[..., 0] * fx_iz + rig.u0
    columns = {0: uL, 1: rig.fy * Xc[..., 1] * iz + rig.v0, 2: uL - rig.baseline * fx_iz}
    columns[3] = columns[1]
    pred = np.stack([columns[k] for k in rows], axis=-1)
    if not jacobian:
        return pred, None
    dP = rig.projection_jacobian(Xc)  # d(pred)/d(Xc): rows uL, v, uR, v (eq. 2, left and right camera)
    dP = dP[..., : len(rows), :] if rows == list(range(len(rows))) else dP[..., rows, :]
    # d Xc / d angle_k = dR_k X_p: one product with dR laid out as (..., j, (k, i)), giving
    # (..., n, k, i); d Xc / d T = I, so those columns of H are dP itself
    dXc_da = (X_p @ np.moveaxis(dR, -1, -3).reshape(*dR.shape[:-3], 3, 9)).reshape(*Xc.shape, 3)
    H = np.empty(dP.shape[:-1] + (6,))
    H[..., :3] = dP @ np.swapaxes(dXc_da, -1, -2)
    H[..., 3:] = dP
    return pred, H


def gauss_newton(params, X_p, obs, rig: StereoRig, iterations: int, W: np.ndarray | None = None,
                 rows: list[int] | None = None, free: slice = slice(None),
                 field: tuple[np.ndarray, float] | None = None):  # fmt: skip
    """Eq. 3 iterated: dX = (H^T P H)^-1 H^T P L, batched over leading dims.

    P = I, or P = W^T W per point for whitening matrices W (n, r, r), r observation rows; ``free``
    the parameters solved for (all six by default; the others held). ``field = (B, share)``
    (unbatched fits only): the rows' errors share a smooth field over the image, basis B (n, r, K)
    (stereovo/error_field.py), and P = W^T M W. Returns the parameters, the whitened design matrix H
    (..., n*r, 6) and whitened residuals L (..., n*r), so that H^T H = H^T P H and L^T L = L^T P L.
    """
    params = params.copy()
    Q = None
    if field is not None:
        B, share = field
        Bw = B if W is None else W @ B
        Q = error_field.field_projector(Bw.reshape(-1, Bw.shape[-1]), share)

    def whitened(params):
        pred, H = predict(params, X_p, rig, rows=rows)
        L = obs - pred
        if W is not None:
            L = (W @ L[..., None])[..., 0]
            H = W @ H
        H, L = H.reshape(*H.shape[:-3], -1, 6), L.reshape(*L.shape[:-2], -1)
        if Q is not None:
            H, L = error_field.project(*Q, H), error_field.project(*Q, L)
        return H, L

    for _ in range(iterations):
        H, L = whitened(params)
        H = H[..., free]
        N = np.swapaxes(H, -1, -2) @ H
        # a whisker of damping keeps degenerate 3-point samples solvable; far below any real scale
        N = N + 1e-9 * np.trace(N, axis1=-2, axis2=-1)[..., None, None] * np.eye(N.shape[-1])
        dX = np.linalg.solve(N, (np.swapaxes(H, -1, -2) @ L[..., None]))[..., 0]
        params[..., free] += dX
        if np.all(np.abs(dX) < 1e-10):
            break
    H, L = whitened(params)
    return params, H, L


def tracking_chain(stereo_rows: str) -> tuple[np.ndarray, np.ndarray]:
    """The pixel-error covariances the tracker's passes make (stereovo/tracking.py; ``weighting =
    "tracking"``): S_prev over the previous (uL, vL, uR), S_cur over the current rows, unit variance.

    The previous left pixel is where the point is defined (the corner found there, or where the last
    temporal pass put it): no error of its own. The previous right pixel is the stereo match of that
    spot (error m_p); the current left pixel the temporal pass's answer (t, both axes); the current
    right pixel the stereo match of the spot at that answer, so it carries t as well as its own
    match error m_c: uR_c - uR = t_u + m_c,u, vR_c - vR = t_v + m_c,v. Each pass equally noisy:
    S_prev = diag(0, 0, 1), S_cur[uL, uR] = [[1, 1], [1, 2]]. The independent model (the default
    ``"triangulation"``) counts the temporal motion twice, once per image of the pair, where the
    tracker measures it once; the final fit's uL and uR residuals are correlated by +0.56 to +0.66
    on the real KITTI extracts, as this chain predicts for the same points (+0.60 to +0.68) and the
    independent model does not (+0.10 to +0.27, through the triangulation alone;
    results/kitti/pixel_noise.md).
    """
    S_prev = np.diag([0.0, 0.0, 1.0])
    full = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [1.0, 0.0, 2.0, 0.0], [0.0, 1.0, 0.0, 2.0]])
    rows = STEREO_ROWS[stereo_rows]
    return S_prev, full[np.ix_(rows, rows)]


def prediction_jacobian(params: np.ndarray, prev_obs: np.ndarray, rig: StereoRig, stereo_rows: str = "separate") -> np.ndarray:
    """G (n, r, 3) = d pred / d prev_obs = (d pi / d C_c) R (d C_p / d prev_obs): how the previous
    (uL, vL, uR) move the predicted current rows (``stereo_rows``) through the triangulated point."""
    uL, uR = prev_obs[:, 0], prev_obs[:, 2]
    b, fx, fy = rig.baseline, rig.fx, rig.fy
    d = uL - uR
    X_p = rig.triangulate(prev_obs[:, :2], uR)
    X, Y, Z = X_p[:, 0], X_p[:, 1], X_p[:, 2]
    J_tri = np.zeros((len(d), 3, 3))  # d(X, Y, Z) / d(uL, vL, uR)
    J_tri[:, 0, 0] = b / d - X / d
    J_tri[:, 0, 2] = X / d
    J_tri[:, 1, 0] = -Y / d
    J_tri[:, 1, 1] = b * fx / (fy * d)
    J_tri[:, 1, 2] = Y / d
    J_tri[:, 2, 0] = -Z / d
    J_tri[:, 2, 2] = Z / d
    R = euler_rotation(params[:3])
    dP = rig.projection_jacobian(X_p @ R.T + params[3:])
    return dP[:, STEREO_ROWS[stereo_rows]] @ R @ J_tri


def triangulation_whitening(params: np.ndarray, prev_obs: np.ndarray, rig: StereoRig, stereo_rows: str = "separate",
                            noise: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:  # fmt: skip
    """Whitening W (n, r, r) for current observations whose 3D points come from noisy stereo.

    The predicted current pixels carry the previous pair's triangulation error: Sigma = s^2 (S_cur
    + G S_prev G^T), G of :func:`prediction_jacobian`, S_prev the
    covariance of the previous (uL, vL, uR) and S_cur of the current rows (``stereo_rows``).
    ``noise = None``: every pixel independent and equally noisy (S_prev = S_cur = I); or ``noise =
    (S_prev, S_cur)``, e.g. :func:`tracking_chain`'s. P = Sigma^-1 = W^T W
    (up to s^2).
    """
    G = prediction_jacobian(params, prev_obs, rig, stereo_rows)
    if noise is None:
        Sigma = np.eye(G.shape[1]) + G @ np.swapaxes(G, 1, 2)
    else:
        S_prev, S_cur = noise
        Sigma = S_cur + G @ S_prev @ np.swapaxes(G, 1, 2)
    # W = L^-1 with Sigma = L L^T gives W^T W = Sigma^-1
    return np.linalg.inv(np.linalg.cholesky(Sigma))


def centre_sigmas(uL: np.ndarray, u0: float, floor: float) -> np.ndarray:
    """libviso2's reweighting (StereoScan, Geiger et al. 2011; ``VisualOdometryStereo``, weight
    1 / (|uL - cu| / cu + 0.05)) as each point's relative pixel sigma: |uL - u0| / u0 + floor, the
    same for all its rows. Points at the image's vertical centre line, far ahead on a road, weigh up to
    1 / floor times more than those at the left and right borders, where lens and rectification
    residuals and motion blur are largest."""
    return np.abs(np.asarray(uL, float) - u0) / u0 + floor


def centre_rotation(params, X_p, obs, W, rig: StereoRig, rows: list[int], s_rel: np.ndarray, iterations: int,
                    field: tuple[np.ndarray, float] | None = None):  # fmt: skip
    """Rotation from the centre-weighted fit, translation from the default-weighted one with that
    rotation held (``MotionConfig.rotation_from = "centre"``): the weights W (P = W^T W) times
    diag(s_rel)^-1 for the first, W alone for the second (each with the error ``field``, if given,
    as gauss_newton takes it). Returns the parameters and the whitened H and L (default weights) at them.

    R_pnp stays eq. 4 of these H and L: the two-step estimator's own covariance under the isotropic
    pixel noise of eq. 4 (sigma^2 M M^T, M its linear map from the errors) calls its rotation 1.8x
    less certain than the joint fit's, since under that model the centre weights are not optimal;
    on the real frames they are the better ones (VO's yaw-rate bias against the gyro goes to zero),
    and with that covariance NHC on raw 0039 ends at 1.27 of VO's RMS instead of 0.56.
    """
    D_inv = 1.0 / np.asarray(s_rel, float)
    W_c = D_inv[:, None, None] * (np.eye(len(rows)) if W is None else W)
    p_c, _, _ = gauss_newton(params, X_p, obs, rig, iterations, W_c, rows, field=field)
    held = params.copy()
    held[:3] = p_c[:3]
    return gauss_newton(held, X_p, obs, rig, iterations, W, rows, free=slice(3, 6), field=field)


def pnp_covariance(H: np.ndarray, sigma2: float) -> np.ndarray:
    """Eq. 4: R_pnp = sigma^2 (H^T P H)^-1 for the design matrix H (n*r, 6) of eq. 3, whitened so that
    H^T H = H^T P H (P = I or the triangulation weighting); ``sigma2`` the unit-weight variance."""
    return sigma2 * np.linalg.inv(H.T @ H)


def sandwich_covariance(H: np.ndarray, L: np.ndarray, r: int, truncation: float = 1.0) -> np.ndarray:
    """The motion's covariance without eq. 4's assumption that every point's pixels are equally
    noisy (``MotionConfig.covariance = "sandwich"``): White's heteroscedasticity-consistent
    estimator with the points as the independent units,
    (H^T H)^-1 [sum_i (H_i^T L_i)(H_i^T L_i)^T] (H^T H)^-1 * n / (n - 6),
    for the whitened H (n*r, 6) and L (n*r) of the final fit, r rows per point. ``truncation``
    undoes the inlier test's cut of the residuals' tails (as eq. 4's sigma^2 is undone). Where the
    points that decide the motion (large flow, near, at the borders) are the noisier ones, eq. 4
    calls the motion more certain than it is."""
    g = np.einsum("nrk,nr->nk", H.reshape(-1, r, 6), L.reshape(-1, r))
    B = np.linalg.inv(H.T @ H)
    n = len(g)
    return truncation * n / max(n - 6, 1) * B @ (g.T @ g) @ B


@dataclass
class MotionEstimate:
    params: np.ndarray
    R_pnp: np.ndarray
    inliers: np.ndarray  # boolean mask over the input points
    residual_rms: float  # of the whitened residuals


class MotionEstimator:
    """RANSAC + Gauss-Newton motion between two stereo frames (eq. 1-4)."""

    def __init__(self, rig: StereoRig, config: MotionConfig | None = None):
        self.rig = rig
        self.cfg = config or MotionConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        # the error field's grid over the image (stereovo/error_field.py), checked before the first frame
        self._field_grid = None
        if self.cfg.error_field_share > 0.0:
            size = (rig.width or 2.0 * rig.u0, rig.height or 2.0 * rig.v0)
            self._field_grid = (*size, error_field.grid_nodes(self.cfg.error_field_nodes))

    def _inlier_mask(self, pred: np.ndarray, obs: np.ndarray, threshold: float | None = None) -> np.ndarray:
        """Reprojection error within the threshold in the left (uL, v) and the right (uR, v) image."""
        d = obs - pred
        thr2 = (threshold or self.cfg.inlier_threshold) ** 2
        v_right = 3 if self.cfg.stereo_rows == "separate" else 1  # "left": the right image's row is vL
        return ((d[..., 0] ** 2 + d[..., 1] ** 2) < thr2) & ((d[..., 2] ** 2 + d[..., v_right] ** 2) < thr2)

    def estimate(
        self, X_p: np.ndarray, obs: np.ndarray, init: np.ndarray | None = None, prev_obs: np.ndarray | None = None,
        row_sigmas: np.ndarray | None = None,
    ) -> MotionEstimate | str:
        """Motion from previous-frame points X_p (n, 3) and current observations obs (n, 4) = uL, vL, uR, vR.

        ``prev_obs`` (n, 3) = previous uL, vL, uR, from which X_p was triangulated, enables the
        triangulation weighting (``MotionConfig.weighting``). ``row_sigmas`` (n, r): each point's
        relative pixel sigma per observation row (stereovo/regional_noise.py), which the final fit's
        weight takes as Sigma -> D Sigma D, D = diag(row_sigmas). Returns a MotionEstimate, or a
        string saying why no motion could be estimated.
        """
        c = self.cfg
        n = len(X_p)
        if c.stereo_rows not in STEREO_ROWS:
            raise ValueError(f"unknown motion.stereo_rows {c.stereo_rows!r} ({' or '.join(STEREO_ROWS)})")
        rows = STEREO_ROWS[c.stereo_rows]
        obs = obs[:, rows]
        if n < max(c.min_inliers, c.sample_size):
            return f"{n} usable stereo tracks (need {max(c.min_inliers, c.sample_size)})"
        init = np.zeros(6) if init is None else np.asarray(init, dtype=float)
        # RANSAC: all hypotheses as one batch (eq. 3 on 3-point samples)
        samples = np.argpartition(self.rng.random((c.ransac_iterations, n)), c.sample_size, axis=1)[:, : c.sample_size]
        hyp = np.broadcast_to(init, (c.ransac_iterations, 6))
        with np.errstate(all="ignore"):
            hyp, _, _ = gauss_newton(hyp, X_p[samples], obs[samples], self.rig, c.gn_sample_iterations, rows=rows)
            pred_all, _ = predict(hyp, X_p[None], self.rig, jacobian=False, rows=rows)
            masks = self._inlier_mask(pred_all, obs[None])
        masks &= np.isfinite(hyp).all(axis=1)[:, None]
        counts = masks.sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < c.min_inliers:
            return f"RANSAC found at most {counts[best]} inliers of {n} (need {c.min_inliers})"
        params, inl = hyp[best], masks[best]
        # final fit on all inliers, inliers re-selected with the refined motion. The threshold never
        # cuts into the noise itself: at least 3.03 robust sigmas (99 % of a 2-D Gaussian), or a
        # truncated residual distribution would make eq. 4's sigma^2, and so R_pnp, too small.
        threshold = c.inlier_threshold
        for _ in range(3):
            with np.errstate(all="ignore"):
                params, H, L = gauss_newton(params, X_p[inl], obs[inl], self.rig, c.gn_iterations, rows=rows)
                pred, _ = predict(params, X_p, self.rig, jacobian=False, rows=rows)
            if not np.all(np.isfinite(params)):
                return "Gauss-Newton diverged on the inlier set"
            sigma_robust = 1.4826 * float(np.median(np.abs(L)))
            threshold = max(c.inlier_threshold, 3.03 * sigma_robust)
            new = self._inlier_mask(pred, obs, threshold)
            if new.sum() < c.min_inliers:
                return f"only {new.sum()} inliers after the final fit (need {c.min_inliers})"
            if np.array_equal(new, inl):
                break
            inl = new
        W = None
        if c.weighting in ("triangulation", "tracking") and prev_obs is not None:
            noise = tracking_chain(c.stereo_rows) if c.weighting == "tracking" else None
            W = triangulation_whitening(params, prev_obs[inl], self.rig, c.stereo_rows, noise)
        elif c.weighting not in ("identity", "triangulation", "tracking"):
            raise ValueError(f"unknown motion.weighting {c.weighting!r} (identity, triangulation or tracking)")
        if row_sigmas is not None:  # W D^-1: (W D^-1)^T (W D^-1) = (D Sigma D)^-1
            D_inv = 1.0 / np.asarray(row_sigmas, float)[inl]
            W = D_inv[:, None, :] * (np.eye(len(rows)) if W is None else W)
        field = None
        if self._field_grid is not None:  # spatially correlated pixel errors (stereovo/error_field.py)
            field = (error_field.field_basis(obs[inl, :2], len(rows), *self._field_grid), c.error_field_share)
        params, H, L = gauss_newton(params, X_p[inl], obs[inl], self.rig, c.gn_iterations, W, rows, field=field)
        if c.rotation_from == "centre":
            s_rel = centre_sigmas(obs[inl, 0], self.rig.u0, c.centre_weight_floor)
            params, H, L = centre_rotation(params, X_p[inl], obs[inl], W, self.rig, rows, s_rel, c.gn_iterations, field)
        elif c.rotation_from != "joint":
            raise ValueError(f"unknown motion.rotation_from {c.rotation_from!r} (joint or centre)")
        dof = max(L.size - 6, 1)
        # residual variance (unit weight) scales eq. 4; the inlier test cut the residuals' tails off
        # at k = threshold / sigma (a radius in each image's 2-D error), so their mean square is
        # 1 - (k^2/2) e^(-k^2/2) / (1 - e^(-k^2/2)) of sigma^2 (truncated 2-D Gaussian): undone here
        h = 0.5 * (threshold / max(sigma_robust, 1e-12)) ** 2
        kept = 1.0 - h * np.exp(-h) / max(-np.expm1(-h), 1e-12)  # the truncated mean square's share
        if c.covariance == "eq4":
            R_pnp = pnp_covariance(H, float(L @ L) / dof / kept)
        elif c.covariance == "sandwich":
            R_pnp = sandwich_covariance(H, L, len(rows), 1.0 / kept)
        else:
            raise ValueError(f"unknown motion.covariance {c.covariance!r} (eq4 or sandwich)")
        return MotionEstimate(params, R_pnp, inl, float(np.sqrt(np.mean(L**2))))


def motion_from_estimate(index: int, t: float, dt: float, est: MotionEstimate | str, tracks: int) -> Motion:
    if isinstance(est, str):
        status = MotionStatus.FEW_FEATURES if "usable stereo tracks" in est else MotionStatus.RANSAC_FAILED
        return Motion(index, t, dt, tracks=tracks, status=status, message=est)
    return Motion(
        index, t, dt, angles=est.params[:3].copy(), T=est.params[3:].copy(), R_pnp=est.R_pnp,
        inliers=int(est.inliers.sum()), tracks=tracks, residual_rms=est.residual_rms,
    )  # fmt: skip
