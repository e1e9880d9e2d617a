"""The epoch of the VO+NHC filter over a stream of ``Motion``: both outputs from one VO run.

Order of one OK epoch (PAPER-NOTES note 6: the correction must reach v_c and omega_ec_c BEFORE
they move position and attitude, or NHC does nothing):

1. v_c, omega_ec_c from the motion (eq. 6 with note 1's sign, eq. 9);
2. P += Q (the random walk of the rate errors over the interval, eq. 11-12);
3. VO update: Z = 0, H of eq. 16, R = A R_pnp A^T (eq. 15);
4. NHC update (eq. 18) if the gate passes (|omega_y| below the threshold);
5. feedback: the error state corrects r_e, R_c_e, v_c, omega_ec_c, then is reset;
6. mechanise with the corrected v_c, omega_ec_c (eq. 5-9, exact discrete form);
7. P = Phi P Phi^T with Phi of that step (eq. 14).

A motion that is not OK (no R_pnp; docs/filter.md): with ``coast_on_failure`` the filter
mechanises with the last corrected v_c and omega_ec_c, skips both updates and lets Q inflate P;
otherwise the pose holds (as VO alone does, where such a motion is the identity). A FIRST motion
(frame 0) changes nothing.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from stereovo.config import Config
from stereovo.ekf import ErrorStateEKF, Measurement, NominalState, transition_matrix, vo_measurement
from stereovo.errors import StereoVOError
from stereovo.mechanisation import (
    attitude_increment,
    euler_rotation,
    mechanise,
    omega_from_euler,
    so3_exp,
    velocity_from_translation,
)
from stereovo.nhc import nhc_gate, nhc_measurement, zupt_gate, zupt_measurement
from stereovo.types import Motion, MotionStatus


@dataclass
class FilterEpoch:
    """What one epoch of :class:`VONHCFilter` produces."""

    index: int
    t: float
    T_ecef_cam0: np.ndarray  # 4x4, VO+NHC (the filter's pose)
    T_ecef_cam0_vo: np.ndarray  # 4x4, VO alone (accumulated motion)
    v_c: np.ndarray  # corrected velocity over the epoch, current camera frame (m/s)
    omega_ec_c: np.ndarray  # corrected angular rate (rad/s)
    v_c_vo: np.ndarray  # the VO velocity of eq. 6 (zeros on a failed epoch)
    omega_vo: np.ndarray  # the VO angular rate of eq. 9
    nhc_applied: bool
    zupt_applied: bool
    status: MotionStatus
    P: np.ndarray  # 12x12 after the epoch: pose errors at this epoch, rate errors of its interval
    innovation: np.ndarray | None  # NHC innovation z - H x where NHC was applied


def _check_motion(m: Motion) -> None:
    """Reject a motion the filter cannot use, naming its frame."""
    where = f"frame {m.index} (t={m.t})"
    if not np.isfinite(m.dt) or m.dt <= 0:
        raise StereoVOError(f"{where}: motion dt={m.dt} must be a positive number of seconds")
    angles, T = np.asarray(m.angles, dtype=float), np.asarray(m.T, dtype=float)
    if angles.shape != (3,) or T.shape != (3,) or not (np.all(np.isfinite(angles)) and np.all(np.isfinite(T))):
        raise StereoVOError(f"{where}: motion angles {angles} / T {T} must be 3 finite numbers each")
    if m.R_pnp is None:
        raise StereoVOError(f"{where}: an OK motion must carry R_pnp (6x6)")
    R = np.asarray(m.R_pnp, dtype=float)
    if R.shape != (6, 6) or not np.all(np.isfinite(R)):
        raise StereoVOError(f"{where}: R_pnp must be a finite 6x6 matrix, got shape {R.shape}")
    if float(np.abs(R - R.T).max()) > 1e-9 * float(np.abs(R).max()) or float(np.diag(R).min()) <= 0.0:
        raise StereoVOError(f"{where}: R_pnp must be symmetric with a positive diagonal")


class VONHCFilter:
    """Stereo VO as the core of the error-state EKF in ECEF, with NHC (paper section 3).

    ``T_ecef_cam0`` is the camera-0 pose at the first epoch (known, as the paper assumes).
    ``v_c0``/``omega0`` are only used to coast through failed epochs before the first OK one.
    """

    def __init__(
        self,
        T_ecef_cam0: np.ndarray,
        config: Config | None = None,
        v_c0: np.ndarray | None = None,
        omega0: np.ndarray | None = None,
    ):
        self.config = config if config is not None else Config()
        if self.config.filter.order not in ("update_first", "mechanise_first"):
            raise StereoVOError(f"[filter] order must be 'update_first' or 'mechanise_first', got {self.config.filter.order!r}")
        T0 = np.asarray(T_ecef_cam0, dtype=float)
        if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
            raise StereoVOError(f"initial pose T_ecef_cam0 must be a finite 4x4 matrix, got shape {T0.shape}")
        self.ekf = ErrorStateEKF(self.config.filter)
        self.r_e = T0[:3, 3].copy()
        self.R_c_e = T0[:3, :3].copy()
        self.v_c = np.zeros(3) if v_c0 is None else np.asarray(v_c0, dtype=float).copy()
        self.omega_ec_c = np.zeros(3) if omega0 is None else np.asarray(omega0, dtype=float).copy()
        self.T_vo = T0.copy()
        if self.config.nhc.gate_window < 1:
            raise StereoVOError(f"[nhc] gate_window must be at least 1, got {self.config.nhc.gate_window}")
        self._recent_yaw_rates: deque[float] = deque(maxlen=self.config.nhc.gate_window)

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_c_e
        T[:3, 3] = self.r_e
        return T

    # --- hooks (a subclass may override one, e.g. the mutation test flips the NHC innovation) ---
    def _nhc_measurement(self, v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float) -> Measurement:
        return nhc_measurement(v_c, omega_ec_c, dt, self.config.nhc)

    # --- the epoch ---
    def step(self, motion: Motion) -> FilterEpoch:
        """Run one epoch (order in the module docstring) and return both poses."""
        cfg = self.config
        zeros = np.zeros(3)
        nhc_applied = zupt_applied = False
        innovation = None
        v_vo = w_vo = zeros
        if motion.status is MotionStatus.FIRST:
            return self._epoch(motion, v_vo, w_vo, False, False, None)
        if not np.isfinite(motion.dt) or motion.dt <= 0:
            raise StereoVOError(f"frame {motion.index} (t={motion.t}): motion dt={motion.dt} must be a positive number of seconds")
        dt = float(motion.dt)
        if motion.status is MotionStatus.OK:
            _check_motion(motion)
            angles = np.asarray(motion.angles, dtype=float)
            T = np.asarray(motion.T, dtype=float)
            v_vo = velocity_from_translation(T, dt)  # eq. 6, v_c = -T/dt (note 1)
            w_vo = omega_from_euler(angles, dt)  # eq. 9
            R_p_c = euler_rotation(angles)
            self.T_vo = self.T_vo @ _inv_T_c_p(R_p_c, T)
            if cfg.filter.order == "mechanise_first":
                return self._step_mechanise_first(motion, angles, R_p_c, v_vo, w_vo, dt)
            self.ekf.add_process_noise(dt)
            nhc_applied, zupt_applied, innovation = self._updates(motion, angles, v_vo, w_vo, dt)
            dR = attitude_increment(R_p_c, self.omega_ec_c - w_vo, dt)
        else:
            self.ekf.add_process_noise(dt)
            if not cfg.filter.coast_on_failure:
                self.v_c, self.omega_ec_c = zeros.copy(), zeros.copy()
            dR = so3_exp(self.omega_ec_c * dt)
        self.r_e, self.R_c_e = mechanise(self.r_e, self.R_c_e, self.v_c, dR, dt)
        self.ekf.propagate(transition_matrix(self.R_c_e, self.v_c, dt))
        return self._epoch(motion, v_vo, w_vo, nhc_applied, zupt_applied, innovation)

    def _updates(self, motion: Motion, angles: np.ndarray, v_vo: np.ndarray, w_vo: np.ndarray, dt: float):
        """VO update (Z = 0), then ZUPT or NHC, then feedback into the nominal states."""
        cfg = self.config
        nhc_applied = zupt_applied = False
        innovation = None
        vo = vo_measurement(angles, dt, motion.R_pnp, cfg.filter.use_pnp_correlation)
        self.ekf.update(vo)
        if not cfg.nhc.gate_previous:
            self._recent_yaw_rates.append(float(w_vo[1]))
        gate_rates = self._recent_yaw_rates if (cfg.nhc.gate_window > 1 or cfg.nhc.gate_previous) else None
        if cfg.nhc.gate_previous and not gate_rates:  # nothing seen yet: gate on this epoch
            gate_rates = [float(w_vo[1])]
        if zupt_gate(v_vo, vo.R[:3, :3], cfg.nhc):
            self.ekf.update(zupt_measurement(v_vo, w_vo, cfg.nhc))
            zupt_applied = True
        elif nhc_gate(w_vo, cfg.nhc, gate_rates):
            innovation = self.ekf.update(self._nhc_measurement(v_vo, w_vo, dt))
            nhc_applied = True
        if cfg.nhc.gate_previous:
            self._recent_yaw_rates.append(float(w_vo[1]))
        nominal = self.ekf.feedback(NominalState(self.r_e, self.R_c_e, v_vo, w_vo))
        self.r_e, self.R_c_e = nominal.r_e, nominal.R_c_e
        self.v_c, self.omega_ec_c = nominal.v_c, nominal.omega_ec_c
        return nhc_applied, zupt_applied, innovation

    def _step_mechanise_first(self, motion, angles, R_p_c, v_vo, w_vo, dt) -> FilterEpoch:
        """The literal order of eq. 14: mechanise with the raw VO, P = Phi P Phi^T + Q, then update.

        The updates' velocity and rate corrections then refer to rates that have already moved the
        pose, and Q has decorrelated them from it: NHC barely changes the pose (note 6).
        """
        self.r_e, self.R_c_e = mechanise(self.r_e, self.R_c_e, v_vo, R_p_c.T, dt)
        self.ekf.propagate(transition_matrix(self.R_c_e, v_vo, dt))
        self.ekf.add_process_noise(dt)
        nhc_applied, zupt_applied, innovation = self._updates(motion, angles, v_vo, w_vo, dt)
        return self._epoch(motion, v_vo, w_vo, nhc_applied, zupt_applied, innovation)

    def _epoch(self, motion, v_vo, w_vo, nhc_applied, zupt_applied, innovation) -> FilterEpoch:
        return FilterEpoch(
            index=motion.index,
            t=motion.t,
            T_ecef_cam0=self.T_ecef_cam0,
            T_ecef_cam0_vo=self.T_vo.copy(),
            v_c=self.v_c.copy(),
            omega_ec_c=self.omega_ec_c.copy(),
            v_c_vo=np.array(v_vo, dtype=float),
            omega_vo=np.array(w_vo, dtype=float),
            nhc_applied=nhc_applied,
            zupt_applied=zupt_applied,
            status=motion.status,
            P=self.ekf.P.copy(),
            innovation=innovation,
        )


def _inv_T_c_p(R_p_c: np.ndarray, T: np.ndarray) -> np.ndarray:
    """inv(Motion.T_c_p) in closed form: [R^T, -R^T T] (exact, cheaper than np.linalg.inv)."""
    M = np.eye(4)
    M[:3, :3] = R_p_c.T
    M[:3, 3] = -R_p_c.T @ T
    return M


@dataclass
class FilterRun:
    """A whole stream through the filter: one row per motion."""

    index: np.ndarray  # (N,)
    t: np.ndarray  # (N,)
    T_ecef_cam0_vo: np.ndarray  # (N, 4, 4) VO alone
    T_ecef_cam0_vo_nhc: np.ndarray  # (N, 4, 4) VO+NHC
    nhc_applied: np.ndarray  # (N,) bool
    P_diag: np.ndarray  # (N, 12)
    epochs: list[FilterEpoch]


def run_filter(T_ecef_cam0: np.ndarray, motions: Iterable[Motion], config: Config | None = None,
               filter_cls: type[VONHCFilter] = VONHCFilter) -> FilterRun:
    """Run ``motions`` through a fresh filter started at ``T_ecef_cam0``."""
    f = filter_cls(T_ecef_cam0, config)
    epochs = [f.step(m) for m in motions]
    if not epochs:
        raise StereoVOError("run_filter: no motions given")
    return FilterRun(
        index=np.array([e.index for e in epochs]),
        t=np.array([e.t for e in epochs]),
        T_ecef_cam0_vo=np.array([e.T_ecef_cam0_vo for e in epochs]),
        T_ecef_cam0_vo_nhc=np.array([e.T_ecef_cam0 for e in epochs]),
        nhc_applied=np.array([e.nhc_applied for e in epochs]),
        P_diag=np.array([np.diag(e.P) for e in epochs]),
        epochs=epochs,
    )
