"""The non-holonomic constraint (eq. 17-18) and its gate; the optional zero-velocity update.

A ground vehicle that is not manoeuvring has no lateral (camera X) velocity. Eq. 18:
``z = 0 - v_x_c = H x`` with H selecting dv_x (state 3, counting from 0; eq. 17 prints 11 columns,
note 3). The two-row form of eq. 17 adds ``0 - v_y_c`` (state 4). Applied only while the epoch's
VO yaw rate |omega_y| is below a threshold (section 3.3): in turns the chord of the interval and
the camera's lever arm from the rear axle give the camera a real lateral velocity (note 7).

Beyond the paper (off by default): with a lever arm l (camera -> rear-axle midpoint, camera frame)
the constrained velocity is the rear axle's, ``v_c + omega x l``; with ``mid_interval`` it is
expressed in the frame halfway through the epoch, ``v_c + (dt/2) omega x v_c`` to first order.

Also beyond the paper (off by default): a camera yawed by ``delta`` on its mount (note 8; delta > 0
= camera pointing left of the vehicle's forward axis) sees the vehicle's forward motion as
``v_x = v sin(delta)``, ``v_z = v cos(delta)``. NHC then constrains the VEHICLE's lateral velocity,
the constrained velocity projected on the vehicle's right axis expressed in the camera frame,
``e(delta) = (cos delta, 0, -sin delta)``: ``z = 0 - e(delta) . h``. With ``estimate_mount_yaw``
the error state carries ``d_delta`` (true minus estimated) as a 13th entry, index MOUNT.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stereovo.config import NHCConfig
from stereovo.ekf import DIM_X, H_VO, RATE, VEL, Measurement
from stereovo.geometry import skew


def nhc_gate(omega_ec_c: np.ndarray, cfg: NHCConfig, recent_yaw_rates: Sequence[float] | None = None) -> bool:
    """True when NHC may be applied: enabled and |omega_y| (yaw rate, rad/s) below the threshold.

    With ``recent_yaw_rates`` (the last ``cfg.gate_window`` VO yaw rates, this epoch's included)
    the gate uses their mean instead of this epoch's value alone.
    """
    w_y = float(np.mean(recent_yaw_rates)) if recent_yaw_rates else float(omega_ec_c[1])
    return bool(cfg.enabled) and abs(w_y) < cfg.yaw_rate_threshold


def constrained_velocity(v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float, cfg: NHCConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The velocity NHC says is zero along X (and Y), and its Jacobians w.r.t. dv_c and domega_ec_c.

    Plain eq. 17-18 (no lever arm, no mid-interval): v_c itself, with Jacobians I and 0.
    """
    v_c = np.asarray(v_c, dtype=float)
    omega = np.asarray(omega_ec_c, dtype=float)
    lever = np.asarray(cfg.lever_arm, dtype=float)
    h = v_c.copy()
    J_v = np.eye(3)
    J_w = np.zeros((3, 3))
    if cfg.mid_interval:
        h = h + 0.5 * dt * np.cross(omega, v_c)
        J_v = J_v + 0.5 * dt * skew(omega)
        J_w = J_w - 0.5 * dt * skew(v_c)
    if np.any(lever):
        h = h + np.cross(omega, lever)
        J_w = J_w - skew(lever)
    return h, J_v, J_w


def nhc_measurement(v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float, cfg: NHCConfig) -> Measurement:
    """Eq. 18 (or eq. 17 with ``cfg.vertical``): z = 0 - v_x (, 0 - v_y), H, R = sigma^2."""
    h, J_v, J_w = constrained_velocity(v_c, omega_ec_c, dt, cfg)
    rows = [0, 1] if cfg.vertical else [0]
    sigmas = [cfg.lateral_sigma, cfg.vertical_sigma][: len(rows)]
    H = np.zeros((len(rows), DIM_X))
    H[:, VEL] = J_v[rows]
    H[:, RATE] = J_w[rows]
    z = (0.0 - h[rows]).reshape(-1, 1)  # eq. 18: 0 - v_x_c
    return Measurement(z, H, np.diag(np.square(sigmas)))


#: Index of the mount-yaw error d_delta in the augmented error state (after the paper's 12).
MOUNT = DIM_X


def vehicle_lateral_axis(mount_yaw: float) -> np.ndarray:
    """The vehicle's right axis in camera coordinates for a mount yaw delta (rad, > 0 = camera left).

    The camera's z axis points delta to the left of the vehicle's forward axis, so the vehicle's
    forward axis is (sin delta, 0, cos delta) and its right axis (cos delta, 0, -sin delta) in the
    camera frame; the camera's y axis stays the vehicle's down axis.
    """
    return np.array([np.cos(mount_yaw), 0.0, -np.sin(mount_yaw)])


def vehicle_lateral_axis_derivative(mount_yaw: float) -> np.ndarray:
    """d e(delta) / d delta = (-sin delta, 0, -cos delta)."""
    return np.array([-np.sin(mount_yaw), 0.0, -np.cos(mount_yaw)])


def observes_mount_yaw(v_c: np.ndarray, cfg: NHCConfig) -> bool:
    """True when this epoch's NHC may update delta: estimation on and |v_c| >= mount_yaw_min_speed."""
    return bool(cfg.estimate_mount_yaw) and float(np.linalg.norm(v_c)) >= cfg.mount_yaw_min_speed


def mount_yaw_nhc_measurement(
    v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float, mount_yaw: float, cfg: NHCConfig
) -> Measurement:
    """NHC in the vehicle frame: ``z = 0 - e(delta) . h`` (and ``0 - h_y`` with ``cfg.vertical``).

    ``h`` and its Jacobians are :func:`constrained_velocity`'s (lever arm, mid-interval). With
    ``cfg.estimate_mount_yaw`` H has DIM_X + 1 columns, the last one ``de/d delta . h`` (zero where
    :func:`observes_mount_yaw` says no); otherwise DIM_X (a known, fixed mount yaw).
    """
    h, J_v, J_w = constrained_velocity(v_c, omega_ec_c, dt, cfg)
    e = vehicle_lateral_axis(mount_yaw)
    h_rows, Jv_rows, Jw_rows, sigmas = [e @ h], [e @ J_v], [e @ J_w], [cfg.lateral_sigma]
    if cfg.vertical:  # a mount yaw leaves the camera's y axis the vehicle's down axis
        h_rows.append(h[1])
        Jv_rows.append(J_v[1])
        Jw_rows.append(J_w[1])
        sigmas.append(cfg.vertical_sigma)
    H = np.zeros((len(h_rows), DIM_X + (1 if cfg.estimate_mount_yaw else 0)))
    H[:, VEL] = np.array(Jv_rows)
    H[:, RATE] = np.array(Jw_rows)
    if observes_mount_yaw(v_c, cfg):
        H[0, MOUNT] = float(vehicle_lateral_axis_derivative(mount_yaw) @ h)
    z = (0.0 - np.array(h_rows, dtype=float)).reshape(-1, 1)  # eq. 18, in the vehicle frame
    return Measurement(z, H, np.diag(np.square(sigmas)))


def zupt_gate(v_c: np.ndarray, R_v: np.ndarray, cfg: NHCConfig) -> bool:
    """True when the VO velocity is consistent with standing still (beyond the paper; off by default):
    below ``zupt_speed`` and within the chi-square(3) gate ``zupt_chi2`` of its covariance R_v."""
    v_c = np.asarray(v_c, dtype=float)
    if not cfg.zupt or float(np.linalg.norm(v_c)) >= cfg.zupt_speed:
        return False
    return float(v_c @ np.linalg.solve(R_v, v_c)) < cfg.zupt_chi2


def zupt_measurement(v_c: np.ndarray, omega_ec_c: np.ndarray, cfg: NHCConfig) -> Measurement:
    """Zero velocity and zero angular rate: z = 0 - (v_c, omega_ec_c), H of eq. 16."""
    z = -np.concatenate([v_c, omega_ec_c]).reshape(-1, 1)
    return Measurement(z, H_VO, np.eye(6) * cfg.zupt_sigma**2)
