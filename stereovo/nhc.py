"""The non-holonomic constraint (eq. 17-18) and its gate; the optional zero-velocity update.

A ground vehicle that is not manoeuvring has no lateral (camera X) velocity. Eq. 18:
``z = 0 - v_x_c = H x`` with H selecting dv_x (state 3, counting from 0; eq. 17 prints 11 columns,
note 3). The two-row form of eq. 17 adds ``0 - v_y_c`` (state 4). Applied only while the epoch's
VO yaw rate |omega_y| is below a threshold (section 3.3): in turns the chord of the interval and
the camera's lever arm from the rear axle give the camera a real lateral velocity (note 7).

Beyond the paper (off by default): with a lever arm l (camera -> rear-axle midpoint, camera frame)
the constrained velocity is the rear axle's, ``v_c + omega x l``; with ``mid_interval`` it is
expressed in the frame halfway through the epoch, ``v_c + (dt/2) omega x v_c`` to first order.

Also beyond the paper (``[mount_yaw]``, off by default): a camera yawed by ``delta`` on its mount
(note 8; delta > 0 = camera pointing left of the vehicle's forward axis) sees the vehicle's forward
motion as ``v_x = v sin(delta)``, ``v_z = v cos(delta)``. NHC then constrains the VEHICLE's lateral
velocity, the constrained velocity projected on the vehicle's right axis expressed in the camera
frame, ``e(delta) = (cos delta, 0, -sin delta)``: ``z = 0 - e(delta) . h``, which for delta = 0 is
eq. 18 exactly (e = (1, 0, 0)). With ``[mount_yaw] estimate`` the error state carries ``d_delta``
(true minus estimated) as a 13th entry, index MOUNT (stereovo/mount_yaw.py).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from stereovo.config import MountYawConfig, NHCConfig
from stereovo.ekf import DIM_X, H_VO, RATE, VEL, Measurement, UpdateResult
from stereovo.geometry import skew
from stereovo.measurement import UpdateContext
from stereovo.model_error import ModelErrorEstimate
from stereovo.vo_update import VOUpdate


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


def nhc_measurement(v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float, cfg: NHCConfig, mount_yaw: float = 0.0,
                    estimated: MountYawConfig | None = None) -> Measurement:  # fmt: skip
    """Eq. 18 (eq. 17's two rows with ``cfg.vertical``): ``z = 0 - e(delta) . h`` (, ``0 - h_y``).

    ``h`` and its Jacobians are :func:`constrained_velocity`'s (lever arm, mid-interval); with
    delta = 0 the first row is the paper's ``0 - v_x_c``. With ``estimated`` (the mount yaw is a
    state) H has DIM_X + 1 columns, the last one ``de/d delta . h`` on epochs faster than
    ``estimated.min_speed`` (zero otherwise); else DIM_X (a known, fixed mount yaw).
    """
    h, J_v, J_w = constrained_velocity(v_c, omega_ec_c, dt, cfg)
    e = vehicle_lateral_axis(mount_yaw)
    h_rows, Jv_rows, Jw_rows, sigmas = [e @ h], [e @ J_v], [e @ J_w], [cfg.lateral_sigma]
    if cfg.vertical:  # a mount yaw leaves the camera's y axis the vehicle's down axis
        h_rows.append(h[1])
        Jv_rows.append(J_v[1])
        Jw_rows.append(J_w[1])
        sigmas.append(cfg.vertical_sigma)
    H = np.zeros((len(h_rows), DIM_X + (1 if estimated is not None else 0)))
    H[:, VEL] = np.array(Jv_rows)
    H[:, RATE] = np.array(Jw_rows)
    if estimated is not None and float(np.linalg.norm(v_c)) >= estimated.min_speed:
        H[0, MOUNT] = float(vehicle_lateral_axis_derivative(mount_yaw) @ h)
    z = (0.0 - np.array(h_rows, dtype=float)).reshape(-1, 1)  # eq. 18: 0 - v_x_c (vehicle frame)
    return Measurement(z, H, np.diag(np.square(sigmas)), "nhc")


class NHCUpdate:
    """NHC behind its gate (section 3.3), skipped on an epoch where ZUPT applied.

    ``model_error``: the estimate this update feeds (y against S_0 = what R_pnp alone and sigma_nhc
    predict for y); None where it feeds none (the mount-yaw twin shares its fixed twin's).
    ``estimated``: the mount yaw is a state of the filter (13 columns of H).
    """

    name = "nhc"
    stage = "rates"
    #: beyond the paper: the direction-bias estimate (stereovo/direction_bias.py) whose uncertainty
    #: widens the lateral row, v_z^2 var(b); set by the filter, None without ``[direction_bias]``
    direction_bias = None

    def __init__(self, cfg: NHCConfig, vo: VOUpdate, model_error: ModelErrorEstimate | None = None,
                 estimated: MountYawConfig | None = None):  # fmt: skip
        self.cfg, self.vo, self.model_error, self.estimated = cfg, vo, model_error, estimated
        self._recent_yaw_rates: deque[float] = deque(maxlen=cfg.gate_window)
        self._last: Measurement | None = None

    def gate(self, omega_vo: np.ndarray) -> bool:
        """The yaw-rate gate on this epoch's omega_y (or the mean of the last ``gate_window``;
        with ``gate_previous`` the epochs before this one); keeps the rates it needs."""
        cfg = self.cfg
        if not cfg.gate_previous:
            self._recent_yaw_rates.append(float(omega_vo[1]))
        rates = self._recent_yaw_rates if (cfg.gate_window > 1 or cfg.gate_previous) else None
        if cfg.gate_previous and not rates:  # nothing seen yet: gate on this epoch
            rates = [float(omega_vo[1])]
        open_ = nhc_gate(omega_vo, cfg, rates)
        if cfg.gate_previous:
            self._recent_yaw_rates.append(float(omega_vo[1]))
        return open_

    def measurement(self, ctx: UpdateContext) -> Measurement | None:
        if not self.gate(ctx.omega_vo) or "zupt" in ctx.applied:
            return None
        m = nhc_measurement(ctx.v_vo, ctx.omega_vo, ctx.dt, self.cfg, ctx.mount_yaw, self.estimated)
        if self.direction_bias is not None:
            R = m.R.copy()
            R[0, 0] += float(ctx.v_vo[2]) ** 2 * self.direction_bias.variance
            m = replace(m, R=R)
        self._last = m
        return m

    def after_update(self, ctx: UpdateContext, result: UpdateResult) -> None:
        if self.model_error is None or self.vo.R_pnp_rates is None or not result.accepted:
            return
        m = self._last
        H0 = m.H[:1, :DIM_X] @ H_VO.T  # the innovation's dependence on (v_c, omega_ec_c)
        R_nhc = float(m.R[0, 0])
        self.model_error.add(float(result.y[0]), float((H0 @ self.vo.R_pnp_rates @ H0.T)[0, 0]) + R_nhc, R_nhc)
