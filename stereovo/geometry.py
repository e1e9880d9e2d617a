"""Rotation and rigid-transform helpers shared by the estimator, the reference and the evaluation.

Eq. 1's rotation has one implementation, :func:`euler_rotation` (hand-written, batched, with its
derivatives for the Gauss-Newton fit), read back by :func:`R_to_euler`; scipy's Rotation is the
oracle of both in the tests.
"""

from __future__ import annotations

import numpy as np


def euler_rotation(angles: np.ndarray, derivatives: bool = False):
    """R_p_c = Rx(alpha) @ Ry(beta) @ Rz(gamma) of eq. 1 for angles (..., 3), shape (..., 3, 3).

    With ``derivatives`` also dR/d[alpha, beta, gamma], shape (..., 3, 3, 3), the derivative index
    first (the Jacobian of eq. 3). Written out rather than scipy's ``from_euler("XYZ", ...)``
    (intrinsic X, Y', Z'', the same matrix): that costs ~40 us per call, batches no derivatives,
    and runs in every epoch of the filter and every Gauss-Newton step of every RANSAC hypothesis;
    the product is expanded entry by entry (a dozen array operations instead of building and
    multiplying three matrices); tests check it against scipy and finite differences.
    """
    angles = np.asarray(angles, dtype=float)
    shape = angles.shape[:-1]
    if shape:  # a batch: each entry an array
        (ca, cb, cg), (sa, sb, sg) = np.moveaxis(np.cos(angles), -1, 0), np.moveaxis(np.sin(angles), -1, 0)
        zero, assemble = np.zeros_like(ca), lambda entries: np.stack(entries, axis=-1)
    else:  # one rotation: Python floats, ten times cheaper than 0-d arrays
        (ca, cb, cg), (sa, sb, sg) = np.cos(angles).tolist(), np.sin(angles).tolist()
        zero, assemble = 0.0, np.array
    # Rx @ Ry @ Rz expanded: Ry @ Rz, whose last two rows Rx mixes
    cbcg, cbsg, sbcg, sbsg = cb * cg, cb * sg, sb * cg, sb * sg
    r = [cbcg, -cbsg, sb,
         ca * sg + sa * sbcg, ca * cg - sa * sbsg, -sa * cb,
         sa * sg - ca * sbcg, sa * cg + ca * sbsg, ca * cb]  # fmt: skip
    R = assemble(r).reshape(shape + (3, 3))
    if not derivatives:
        return R
    dR = assemble([
        # d/d alpha = E_x R (E_x the generator of rotations about x): rows 0, -R[2], R[1]
        zero, zero, zero, -r[6], -r[7], -r[8], r[3], r[4], r[5],
        # d/d beta = Rx (E_y Ry) Rz
        -sbcg, sbsg, cb, sa * cbcg, -sa * cbsg, sa * sb, -ca * cbcg, ca * cbsg, -ca * sb,
        # d/d gamma = R E_z: columns R[:, 1], -R[:, 0], 0
        r[1], -r[0], zero, r[4], -r[3], zero, r[7], -r[6], zero,
    ]).reshape(shape + (3, 3, 3))  # fmt: skip
    return R, dR


def R_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_rotation`: (alpha, beta, gamma) with beta in [-pi/2, pi/2].

    Read off the entries :func:`euler_rotation` writes: R[0, 2] = sin(beta), R[0, :2] = cos(beta)
    (cos gamma, -sin gamma), R[1:, 2] = cos(beta) (-sin alpha, cos alpha). The same angles as scipy's
    ``from_matrix(R).as_euler("XYZ")`` (intrinsic X, Y', Z'', eq. 1; tests/test_mechanisation.py
    compares them) at a tenth of its cost: it runs for every epoch of every synthetic drive and
    every reference increment. Away from beta = +-pi/2 (a relative motion is far from it)."""
    R = np.asarray(R, dtype=float)
    beta = np.arctan2(R[..., 0, 2], np.hypot(R[..., 0, 0], R[..., 0, 1]))
    alpha = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    gamma = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([alpha, beta, gamma], axis=-1)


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
