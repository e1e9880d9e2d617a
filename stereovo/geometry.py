"""Rotation and rigid-transform helpers shared by the estimator, the reference and the evaluation.

Eq. 1's rotation has one implementation, :func:`euler_rotation` (hand-written, batched, with its
derivatives for the Gauss-Newton fit); scipy's Rotation is its inverse here (:func:`R_to_euler`)
and its oracle in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def euler_rotation(angles: np.ndarray, derivatives: bool = False):
    """R_p_c = Rx(alpha) @ Ry(beta) @ Rz(gamma) of eq. 1 for angles (..., 3), shape (..., 3, 3).

    With ``derivatives`` also dR/d[alpha, beta, gamma], shape (..., 3, 3, 3), the derivative index
    first (the Jacobian of eq. 3). Written out rather than scipy's ``from_euler("XYZ", ...)``
    (intrinsic X, Y', Z'', the same matrix): that costs ~40 us per call, batches no derivatives,
    and runs in every epoch of the filter and every RANSAC hypothesis; tests check the two agree.
    """
    angles = np.asarray(angles, dtype=float)
    shape = angles.shape[:-1]
    c, s = np.cos(angles), np.sin(angles)

    def axis_mats(k: int, i: int, j: int):
        """Rotation about axis k and its derivative; (i, j) the other two axes in right-hand order."""
        R = np.zeros(shape + (3, 3))
        R[..., k, k] = 1.0
        R[..., i, i] = R[..., j, j] = c[..., k]
        R[..., i, j], R[..., j, i] = -s[..., k], s[..., k]
        if not derivatives:
            return R, None
        dR = np.zeros(shape + (3, 3))
        dR[..., i, i] = dR[..., j, j] = -s[..., k]
        dR[..., i, j], dR[..., j, i] = -c[..., k], c[..., k]
        return R, dR

    Rx, dRx = axis_mats(0, 1, 2)
    Ry, dRy = axis_mats(1, 2, 0)
    Rz, dRz = axis_mats(2, 0, 1)
    R = Rx @ Ry @ Rz
    if not derivatives:
        return R
    RyRz = Ry @ Rz
    return R, np.stack([dRx @ RyRz, Rx @ dRy @ Rz, Rx @ Ry @ dRz], axis=-3)


def R_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_rotation`: (alpha, beta, gamma) with beta in (-pi/2, pi/2)."""
    # scipy's intrinsic "XYZ" composes Rx(a) Ry(b) Rz(g), which is exactly eq. 1.
    return Rotation.from_matrix(R).as_euler("XYZ")


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix [v]x with skew(a) @ b == cross(a, b)."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def inv_T(M: np.ndarray) -> np.ndarray:
    """The inverse of a rigid transform [R t; 0 1] in closed form, [R^T, -R^T t] (exact, unlike np.linalg.inv)."""
    R, t = M[:3, :3], M[:3, 3]
    return make_T(R.T, -R.T @ t)


def relative_motion(T_w_prev: np.ndarray, T_w_cur: np.ndarray) -> np.ndarray:
    """The motion of eq. 1 between two camera poses of one world frame: T_c_p = inv(T_w_c) @ T_w_p,
    which maps previous-frame coordinates to current-frame ones (``Motion.T_c_p``)."""
    return inv_T(T_w_cur) @ T_w_prev
