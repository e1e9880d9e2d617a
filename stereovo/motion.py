"""Frame-to-frame motion from stereo tracks: eq. 1 parametrisation, Gauss-Newton over the reprojection
error in BOTH current images (eq. 2-3), RANSAC with 3-point samples, and the covariance of eq. 4.

Unknowns ``p = [alpha, beta, gamma, tx, ty, tz]`` (``PNP_PARAM_ORDER``); the previous frame's
triangulated points ``C_p`` map to the current frame as ``C_c = R_p_c(alpha, beta, gamma) C_p + T``.

Written with numpy rather than cv2.solvePnPRansac: OpenCV's PnP fits one camera, has no Euler
parametrisation and returns no covariance, while eq. 3-4 need the joint left+right design matrix H.
The 50 RANSAC hypotheses are solved together as one batch of small Gauss-Newton problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.types import Motion, MotionStatus


def rotation_and_derivatives(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R = Rx(a) Ry(b) Rz(g) (eq. 1) and dR/d[a, b, g], for angles of shape (..., 3).

    Returns R (..., 3, 3) and dR (..., 3, 3, 3) with the derivative index first.
    """
    a, b, g = angles[..., 0], angles[..., 1], angles[..., 2]
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    z, o = np.zeros_like(a), np.ones_like(a)

    def mat(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    Rx = mat([[o, z, z], [z, ca, -sa], [z, sa, ca]])
    Ry = mat([[cb, z, sb], [z, o, z], [-sb, z, cb]])
    Rz = mat([[cg, -sg, z], [sg, cg, z], [z, z, o]])
    dRx = mat([[z, z, z], [z, -sa, -ca], [z, ca, -sa]])
    dRy = mat([[-sb, z, cb], [z, z, z], [-cb, z, -sb]])
    dRz = mat([[-sg, -cg, z], [cg, -sg, z], [z, z, z]])
    RyRz = Ry @ Rz
    R = Rx @ RyRz
    dR = np.stack([dRx @ RyRz, Rx @ dRy @ Rz, Rx @ Ry @ dRz], axis=-3)
    return R, dR


def predict(params: np.ndarray, X_p: np.ndarray, rig: StereoRig, jacobian: bool = True):
    """Predicted (uL, vL, uR, vR) of points X_p after the motion ``params`` (eq. 1-2), and d/dparams.

    params (..., 6); X_p (..., n, 3). Returns pred (..., n, 4) and H (..., n, 4, 6) (or None).
    """
    R, dR = rotation_and_derivatives(params[..., :3])
    Xc = np.einsum("...ij,...nj->...ni", R, X_p) + params[..., None, 3:]
    x, y, z = Xc[..., 0], Xc[..., 1], Xc[..., 2]
    iz = 1.0 / z
    fx, fy, b = rig.fx, rig.fy, rig.baseline
    uL = fx * x * iz + rig.u0
    v = fy * y * iz + rig.v0
    uR = uL - fx * b * iz
    pred = np.stack([uL, v, uR, v], axis=-1)
    if not jacobian:
        return pred, None
    # d(pred)/d(Xc): rows uL, v, uR, v (eq. 2, left and right camera)
    zero = np.zeros_like(z)
    iz2 = iz * iz
    dP = np.stack(
        [
            np.stack([fx * iz, zero, -fx * x * iz2], axis=-1),
            np.stack([zero, fy * iz, -fy * y * iz2], axis=-1),
            np.stack([fx * iz, zero, -fx * (x - b) * iz2], axis=-1),
            np.stack([zero, fy * iz, -fy * y * iz2], axis=-1),
        ],
        axis=-2,
    )  # (..., n, 4, 3)
    dXc_dang = np.einsum("...kij,...nj->...nik", dR, X_p)  # (..., n, 3, 3): d Xc_i / d angle_k
    dXc = np.concatenate([dXc_dang, np.broadcast_to(np.eye(3), dXc_dang.shape)], axis=-1)  # (..., n, 3, 6)
    return pred, dP @ dXc


def gauss_newton(params: np.ndarray, X_p: np.ndarray, obs: np.ndarray, rig: StereoRig, iterations: int):
    """Eq. 3 iterated: dX = (H^T P H)^-1 H^T P L with P = I, batched over leading dims.

    Returns the parameters, the last design matrix H (..., n*4, 6) and the residuals L (..., n*4).
    """
    params = params.copy()
    for _ in range(iterations):
        pred, H = predict(params, X_p, rig)
        L = (obs - pred).reshape(*pred.shape[:-2], -1)
        H = H.reshape(*H.shape[:-3], -1, 6)
        N = np.swapaxes(H, -1, -2) @ H
        # a whisker of damping keeps degenerate 3-point samples solvable; far below any real scale
        N = N + 1e-9 * np.trace(N, axis1=-2, axis2=-1)[..., None, None] * np.eye(6)
        dX = np.linalg.solve(N, (np.swapaxes(H, -1, -2) @ L[..., None]))[..., 0]
        params += dX
        if np.all(np.abs(dX) < 1e-10):
            break
    pred, H = predict(params, X_p, rig)
    L = (obs - pred).reshape(*pred.shape[:-2], -1)
    return params, H.reshape(*H.shape[:-3], -1, 6), L


@dataclass
class MotionEstimate:
    params: np.ndarray
    R_pnp: np.ndarray
    inliers: np.ndarray  # boolean mask over the input points
    residual_rms: float


class MotionEstimator:
    """RANSAC + Gauss-Newton motion between two stereo frames (eq. 1-4)."""

    def __init__(self, rig: StereoRig, config: MotionConfig | None = None):
        self.rig = rig
        self.cfg = config or MotionConfig()
        self.rng = np.random.default_rng(self.cfg.seed)

    def _inlier_mask(self, pred: np.ndarray, obs: np.ndarray) -> np.ndarray:
        d = obs - pred
        thr2 = self.cfg.inlier_threshold**2
        return ((d[..., 0] ** 2 + d[..., 1] ** 2) < thr2) & ((d[..., 2] ** 2 + d[..., 3] ** 2) < thr2)

    def estimate(self, X_p: np.ndarray, obs: np.ndarray, init: np.ndarray | None = None) -> MotionEstimate | str:
        """Motion from previous-frame points X_p (n, 3) and current observations obs (n, 4) = uL, vL, uR, vR.

        Returns a MotionEstimate, or a string saying why no motion could be estimated.
        """
        c = self.cfg
        n = len(X_p)
        if n < max(c.min_inliers, c.sample_size):
            return f"{n} usable stereo tracks (need {max(c.min_inliers, c.sample_size)})"
        init = np.zeros(6) if init is None else np.asarray(init, dtype=float)
        # RANSAC: all hypotheses as one batch (eq. 3 on 3-point samples)
        samples = np.argpartition(self.rng.random((c.ransac_iterations, n)), c.sample_size, axis=1)[:, : c.sample_size]
        hyp = np.broadcast_to(init, (c.ransac_iterations, 6))
        with np.errstate(all="ignore"):
            hyp, _, _ = gauss_newton(hyp, X_p[samples], obs[samples], self.rig, c.gn_sample_iterations)
            pred_all, _ = predict(hyp, X_p[None], self.rig, jacobian=False)
            masks = self._inlier_mask(pred_all, obs[None])
        masks &= np.isfinite(hyp).all(axis=1)[:, None]
        counts = masks.sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < c.min_inliers:
            return f"RANSAC found at most {counts[best]} inliers of {n} (need {c.min_inliers})"
        params, inl = hyp[best], masks[best]
        # final fit on all inliers, inliers re-selected once with the refined motion
        for _ in range(2):
            with np.errstate(all="ignore"):
                params, H, L = gauss_newton(params, X_p[inl], obs[inl], self.rig, c.gn_iterations)
                pred, _ = predict(params, X_p, self.rig, jacobian=False)
            if not np.all(np.isfinite(params)):
                return "Gauss-Newton diverged on the inlier set"
            new = self._inlier_mask(pred, obs)
            if new.sum() < c.min_inliers:
                return f"only {new.sum()} inliers after the final fit (need {c.min_inliers})"
            if np.array_equal(new, inl):
                break
            inl = new
        params, H, L = gauss_newton(params, X_p[inl], obs[inl], self.rig, c.gn_iterations)
        dof = max(L.size - 6, 1)
        sigma2 = float(L @ L) / dof  # residual variance (unit weight) scales eq. 4
        R_pnp = sigma2 * np.linalg.inv(H.T @ H)  # eq. 4 with P = I
        return MotionEstimate(params, R_pnp, inl, float(np.sqrt(np.mean(L**2))))


def motion_from_estimate(index: int, t: float, dt: float, est: MotionEstimate | str, tracks: int) -> Motion:
    if isinstance(est, str):
        status = MotionStatus.FEW_FEATURES if "usable stereo tracks" in est else MotionStatus.RANSAC_FAILED
        return Motion(index, t, dt, tracks=tracks, status=status, message=est)
    return Motion(
        index, t, dt, angles=est.params[:3].copy(), T=est.params[3:].copy(), R_pnp=est.R_pnp,
        inliers=int(est.inliers.sum()), tracks=tracks, residual_rms=est.residual_rms,
    )  # fmt: skip
