"""Rotation and rigid-transform helpers shared by the estimator, the reference and the evaluation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def euler_to_R(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R_p^c of eq. 1: Rx(alpha) @ Ry(beta) @ Rz(gamma) (intrinsic Z, Y', X'' by -gamma, -beta, -alpha)."""
    # scipy's intrinsic "XYZ" composes Rx(a) Ry(b) Rz(g), which is exactly eq. 1.
    return Rotation.from_euler("XYZ", [alpha, beta, gamma]).as_matrix()


def R_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_R`: (alpha, beta, gamma) with beta in (-pi/2, pi/2)."""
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
    R, t = M[:3, :3], M[:3, 3]
    return make_T(R.T, -R.T @ t)
