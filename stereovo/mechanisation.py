"""Stereo-VO mechanisation in ECEF (paper eq. 5-9) and the Jacobian A of eq. 15.

Conventions (docs/filter.md has the derivations):

* ``Motion`` holds eq. 1: ``C_c = R_p_c @ C_p + T`` with ``R_p_c = Rx(alpha) Ry(beta) Rz(gamma)``.
* The camera displacement between the epochs, expressed in the CURRENT frame, is ``-T``; so the
  velocity of eq. 6 is ``v_c = -T / dt`` (docs/PAPER-NOTES.md note 1), not ``+T / dt`` as printed.
* ``omega_ec_c`` is eq. 9 exactly as printed (its signs agree with the SO(3) log of ``R_p_c.T``).
* The attitude update is the exact discrete form of eq. 5, ``R_c_e(k+1) = R_c_e(k) @ R_p_c.T``
  (note 5), times ``Exp(domega * dt)`` where ``domega`` is the filter's correction of the epoch's
  angular rate; the position update is ``r_e(k+1) = r_e(k) + R_c_e(k+1) @ v_c * dt``.
  With no correction both reproduce the plain accumulation of the VO motions bit for bit.
"""

from __future__ import annotations


import numpy as np
from scipy.spatial.transform import Rotation

from stereovo.geometry import R_to_euler, skew
from stereovo.geometry import euler_rotation  # noqa: F401  (re-exported: filter.py and tests/test_ekf.py import it from here)
from stereovo.types import PNP_PARAM_ORDER, Motion

#: Permutation taking ``R_pnp`` from PNP_PARAM_ORDER (alpha, beta, gamma, tx, ty, tz) to the
#: (tx, ty, tz, alpha, beta, gamma) order in which A = diag(dv/dT, domega/dangles) acts (note 2).
T_ANGLES_FROM_PNP: np.ndarray = np.array([PNP_PARAM_ORDER.index(n) for n in ("tx", "ty", "tz", "alpha", "beta", "gamma")])


def velocity_from_translation(T: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 6 with the sign of note 1: v_c = -T / dt (m/s, current camera frame)."""
    return -np.asarray(T, dtype=float) / dt


def omega_from_euler(angles: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 9: omega_ec_c (rad/s, current camera frame) from the Euler angles of eq. 1."""
    a, b, g = angles
    sb, cb, sg, cg = np.sin(b), np.cos(b), np.sin(g), np.cos(g)
    return np.array([
        -b * sg - a * cb * cg,
        -b * cg + a * cb * sg,
        -g - a * sb,
    ]) / dt  # fmt: skip


def rates_of_relative_pose(T_c_p: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(v_c, omega_ec_c) of eq. 6 (note 1's sign) and eq. 9 over ``dt`` for a relative pose T_c_p
    (previous -> current camera, :func:`stereovo.geometry.relative_motion`): what VO's motion of
    that interval gives when it is exact."""
    T_c_p = np.asarray(T_c_p, dtype=float)
    return velocity_from_translation(T_c_p[:3, 3], dt), omega_from_euler(R_to_euler(T_c_p[:3, :3]), dt)


def omega_jacobian_B(angles: np.ndarray, dt: float) -> np.ndarray:
    """B of eq. 15: d omega_ec_c / d (alpha, beta, gamma) of eq. 9 (the printed B is right, note 2)."""
    a, b, g = angles
    sb, cb, sg, cg = np.sin(b), np.cos(b), np.sin(g), np.cos(g)
    return np.array([
        [-cb * cg, -sg + a * sb * cg, -b * cg + a * cb * sg],
        [cb * sg, -cg - a * sb * sg, b * sg + a * cb * cg],
        [-sb, -a * cb, -1.0],
    ]) / dt  # fmt: skip


def jacobian_A(angles: np.ndarray, dt: float) -> np.ndarray:
    """A of eq. 15: d(v_c, omega_ec_c) / d(tx, ty, tz, alpha, beta, gamma).

    The velocity block is -I/dt (eq. 6 with note 1's sign), not the printed +I/dt: the sign of the
    v-omega cross block of A R_pnp A^T, which NHC exploits, depends on it.
    """
    A = np.zeros((6, 6))
    A[:3, :3] = -np.eye(3) / dt
    A[3:, 3:] = omega_jacobian_B(angles, dt)
    return A


def pnp_to_t_angles(R_pnp: np.ndarray) -> np.ndarray:
    """Reorder a 6x6 covariance from PNP_PARAM_ORDER to (tx, ty, tz, alpha, beta, gamma)."""
    i = T_ANGLES_FROM_PNP
    return np.asarray(R_pnp, dtype=float)[np.ix_(i, i)]


def vo_rate_covariance(angles: np.ndarray, dt: float, R_pnp: np.ndarray, correlated: bool = True) -> np.ndarray:
    """R = A R_pnp A^T of eq. 15: covariance of (v_c, omega_ec_c), 6x6.

    ``correlated=False`` drops the translation-rotation cross block of R_pnp first (the ablation:
    no v-omega correlation).
    """
    R_t_ang = pnp_to_t_angles(R_pnp)
    if not correlated:
        R_t_ang = R_t_ang.copy()
        R_t_ang[:3, 3:] = 0.0
        R_t_ang[3:, :3] = 0.0
    A = jacobian_A(angles, dt)
    R = A @ R_t_ang @ A.T
    return 0.5 * (R + R.T)


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (SO(3) exponential, Rodrigues).

    Written out rather than scipy's Rotation.from_rotvec: that one costs ~30 us per call, a tenth
    of the whole EKF epoch; tests check the two agree.
    """
    phi = np.asarray(phi, dtype=float)
    th2 = float(phi @ phi)
    K = skew(phi)
    if th2 < 1e-12:  # series to second order
        return np.eye(3) + K + 0.5 * (K @ K)
    th = np.sqrt(th2)
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th2) * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (SO(3) logarithm)."""
    return Rotation.from_matrix(R).as_rotvec()


def attitude_increment(R_p_c: np.ndarray, domega: np.ndarray | None = None, dt: float = 0.0) -> np.ndarray:
    """R_c(k+1)^c(k): the VO rotation R_p_c.T (note 5), corrected by Exp(domega * dt) on the right."""
    dR = np.asarray(R_p_c, dtype=float).T
    if domega is not None and np.any(domega):
        dR = dR @ so3_exp(np.asarray(domega) * dt)
    return dR


def mechanise(
    r_e: np.ndarray, R_c_e: np.ndarray, v_c: np.ndarray, dR: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One discrete step of eq. 5: attitude first, then position with the NEW attitude.

    ``dR`` is the attitude increment (:func:`attitude_increment`); ``v_c`` the velocity over the
    interval in the current (new) camera frame, so the displacement in ECEF is R_c_e(k+1) v_c dt.
    """
    R_next = R_c_e @ dR
    r_next = r_e + R_next @ (np.asarray(v_c) * dt)
    return r_next, R_next
