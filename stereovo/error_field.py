"""Spatially correlated pixel errors: a smooth error field over the image in eq. 3's weight.

Eq. 4 takes every point's pixel errors as independent. On the real KITTI extracts they are not: the
final fit's uL residuals of two inliers less than 50 px apart correlate by +0.09 to +0.32, within
200 px by +0.02 to +0.13, where on the rendered twins they are +0.02 to +0.05 and 0.00
(``python -m bench.fidelity``, its ``residual_neighbour_corr_*`` rows). A patch of texture, a
blurred or resampled stretch of the rectified image, a region's calibration residual move its
points' pixels together. Then a dense cluster of corners (a near facade) counts as many
independent measurements where it is closer to one, and a smooth residual pattern (the real
borders' outward shift) turns into motion.

The model (a random-effects field, as in geostatistical regression): each observation row j of
point i (uL, vL, uR) errs by its own part plus ``f_j(u_i, v_i) = sum_k phi_k(u_i, v_i) b_jk``, the
field of that row: bilinear hat functions phi_k on a coarse grid of nodes over the image (a partition
of unity, so a field can be a constant shift), with independent coefficients b_jk of variance
``share / (1 - share)`` times the own part's. In whitened units (the triangulation weighting's W
applied to the basis as to the residuals) the covariance of the rows is s^2 (I + B B^T / lam),
lam = (1 - share) / share, and generalised least squares with it is eq. 3 with P = Sigma^-1 =
W^T M W, M = I - B (B^T B + lam I)^-1 B^T (Woodbury). With B = U S V^T (thin SVD), M = Q^2 for
Q = I - U diag(1 - sqrt(lam / (S^2 + lam))) U^T: the fit's whitened design matrix and residuals
are multiplied by Q, after which eq. 3, eq. 4 and the sandwich covariance read as before.

Written by hand: no library fits a nonlinear least-squares problem under a low-rank-plus-diagonal
covariance (scipy's least_squares takes residuals, not a weight matrix), and the factor Q is a few
lines of numpy on top of the estimator's own Gauss-Newton.
"""

from __future__ import annotations

import numpy as np


def grid_nodes(nodes) -> tuple[int, int]:
    """``MotionConfig.error_field_nodes`` as whole (columns, rows), refused below 2 x 2."""
    nc, nr = int(nodes[0]), int(nodes[1])
    if nc < 2 or nr < 2:
        raise ValueError(f"motion.error_field_nodes must be at least 2 x 2 (got {nc} x {nr})")
    return nc, nr


def hat_basis(u: np.ndarray, v: np.ndarray, width: float, height: float, nodes: tuple[int, int]) -> np.ndarray:
    """(n, k) bilinear hat functions of pixel positions (u, v) on a grid of ``nodes`` = (columns,
    rows) of nodes spanning [0, width] x [0, height]; k = columns * rows, each row sums to 1."""
    nc, nr = grid_nodes(nodes)
    x = np.clip(np.asarray(u, float) / width, 0.0, 1.0) * (nc - 1)
    y = np.clip(np.asarray(v, float) / height, 0.0, 1.0) * (nr - 1)
    i0 = np.minimum(np.floor(x).astype(int), nc - 2)
    j0 = np.minimum(np.floor(y).astype(int), nr - 2)
    fx, fy = x - i0, y - j0
    phi = np.zeros((len(x), nr, nc))
    n = np.arange(len(x))
    phi[n, j0, i0] = (1 - fx) * (1 - fy)
    phi[n, j0, i0 + 1] = fx * (1 - fy)
    phi[n, j0 + 1, i0] = (1 - fx) * fy
    phi[n, j0 + 1, i0 + 1] = fx * fy
    return phi.reshape(len(x), nr * nc)


def field_basis(uv: np.ndarray, r: int, width: float, height: float, nodes: tuple[int, int]) -> np.ndarray:
    """B (n, r, r * k): each of a point's r observation rows gets its own field (block j of the
    columns holds row j's hat functions at the point's position uv = (u, v))."""
    phi = hat_basis(uv[:, 0], uv[:, 1], width, height, nodes)
    n, k = phi.shape
    B = np.zeros((n, r, r * k))
    for j in range(r):
        B[:, j, j * k:(j + 1) * k] = phi
    return B


def field_projector(Bw: np.ndarray, share: float) -> tuple[np.ndarray, np.ndarray]:
    """(U, D) of Q = I - U diag(D) U^T, the square root of M = I - B (B^T B + lam I)^-1 B^T for the
    whitened basis Bw (N, K), lam = (1 - share) / share (module docstring). Multiplying the whitened
    design matrix and residuals by Q turns their least squares into the generalised one."""
    if not 0.0 < share < 1.0:
        raise ValueError(f"motion.error_field_share must lie in (0, 1) (got {share})")
    lam = (1.0 - share) / share
    # the thin SVD from the small K x K eigenproblem Bw^T Bw = V S^2 V^T (U = Bw V / S where S > 0;
    # nodes with no point nearby give S = 0 and no column of U)
    S2, V = np.linalg.eigh(Bw.T @ Bw)
    keep = S2 > 1e-12 * max(float(S2.max()), 1e-300)
    S2, V = S2[keep], V[:, keep]
    U = (Bw @ V) / np.sqrt(S2)
    return U, 1.0 - np.sqrt(lam / (S2 + lam))


def project(U: np.ndarray, D: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Q A for Q = I - U diag(D) U^T; A (N,) or (N, m)."""
    return A - U @ (D[:, None] * (U.T @ A)) if A.ndim == 2 else A - U @ (D * (U.T @ A))
