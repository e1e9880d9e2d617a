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
(frame 0) changes nothing. Every motion spans [t - dt, t] and is applied from the state of the
epoch at t - dt: a flagged frame is never tracked, so the motion after it bridges the gap
(dt = t[k+1] - t[k-1]) and starts from the state before the coasted epoch, which was only a
prediction (otherwise the flagged frame's time would count twice).

Beyond the paper, ``[nhc] estimate_mount_yaw``: the filter carries the camera-to-vehicle mount yaw
as a 13th error state (:class:`MountYawEKF`), a twin with the configured mount runs beside it, and
each epoch reports the one the NHC innovations' evidence favours (docs/filter.md, "Mount yaw").
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
from filterpy.kalman import KalmanFilter

from stereovo.config import Config, FilterConfig, NHCConfig
from stereovo.ekf import (
    DIM_X, H_VO, ErrorStateEKF, Measurement, NominalState, initial_covariance, process_noise, transition_matrix, vo_measurement,
)  # fmt: skip
from stereovo.errors import StereoVOError
from stereovo.mechanisation import (
    attitude_increment,
    euler_rotation,
    mechanise,
    omega_from_euler,
    so3_exp,
    velocity_from_translation,
)
from stereovo.model_error import ModelErrorEstimate
from stereovo.nhc import MOUNT, mount_yaw_nhc_measurement, nhc_gate, nhc_measurement, zupt_gate, zupt_measurement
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
    # the mount yaw (beyond the paper; docs/filter.md "Mount yaw"): the estimate after this epoch
    # (or the configured value), its sigma (0 when not estimated), ln of the Bayes factor of "delta
    # estimated" against "delta = the configured mount_yaw" over the NHC innovations so far, and
    # whether this epoch's pose, v_c and omega come from the filter with the estimated mount
    mount_yaw: float = 0.0  # rad
    mount_yaw_sigma: float = 0.0  # rad
    mount_yaw_log_evidence: float = 0.0  # nats
    mount_yaw_selected: bool = False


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


def _check_mount_yaw_config(nhc: NHCConfig) -> None:
    """Refuse mount-yaw settings the filter cannot use, naming the key."""
    values = {"mount_yaw": nhc.mount_yaw, "mount_yaw_sigma": nhc.mount_yaw_sigma, "mount_yaw_q": nhc.mount_yaw_q,
              "mount_yaw_min_speed": nhc.mount_yaw_min_speed}  # fmt: skip
    for key, value in values.items():
        if not np.isfinite(value):
            raise StereoVOError(f"[nhc] {key} must be a finite number, got {value}")
    if nhc.estimate_mount_yaw and nhc.mount_yaw_sigma <= 0.0:
        raise StereoVOError(f"[nhc] mount_yaw_sigma must be positive to estimate the mount yaw, got {nhc.mount_yaw_sigma}")
    if nhc.mount_yaw_q < 0.0 or nhc.mount_yaw_min_speed < 0.0:
        raise StereoVOError("[nhc] mount_yaw_q and mount_yaw_min_speed must not be negative")


def _innovation_stats(y: np.ndarray, S: np.ndarray) -> tuple[float, float, int]:
    """(y^T S^-1 y, ln det S, len(y)): the pieces of ln N(y; 0, c S) for any scale c (kept apart so
    that the evidence below can rescale S; scipy's logpdf gives only the sum)."""
    S = np.atleast_2d(S)
    return float(y @ np.linalg.solve(S, y)), float(np.linalg.slogdet(S)[1]), len(y)


@dataclass
class _EvidenceSums:
    """Running sums for the log evidence of "mount yaw estimated" (model 1) against "fixed" (model 0)
    over the epochs where both applied NHC (the same epochs: both gate on the VO's omega_y).

    ln p(y | model) = -1/2 sum(y^T (c S)^-1 y + ln det(c S)) + const; with a common scale c the
    ln c and constant terms cancel, leaving ``(nis0 - nis1) / (2 c) - (logdet1 - logdet0) / 2``.
    c is model 1's mean NIS per row (its residuals hold no mount bias), floored at 1: R_pnp is often
    too small (3x in sigma on the simulated drives) and would otherwise make every systematic VO
    lateral error decisive evidence for a mount yaw.
    """

    d_nis: float = 0.0  # sum of nis0 - nis1
    d_logdet: float = 0.0  # sum of logdet1 - logdet0
    nis1: float = 0.0
    rows: int = 0

    def add(self, stats1: tuple[float, float, int], stats0: tuple[float, float, int]) -> None:
        self.d_nis += stats0[0] - stats1[0]
        self.d_logdet += stats1[1] - stats0[1]
        self.nis1 += stats1[0]
        self.rows += stats1[2]

    def log_evidence(self) -> float:
        if self.rows == 0:
            return 0.0
        c = max(1.0, self.nis1 / self.rows)
        return self.d_nis / (2.0 * c) - 0.5 * self.d_logdet


class MountYawEKF(ErrorStateEKF):
    """The 12-state error filter augmented with the mount-yaw error d_delta (index MOUNT = 12).

    delta is a constant with a tiny random walk (``mount_yaw_q``): Phi is the identity on it, the
    VO update does not see it, NHC does (:func:`stereovo.nhc.mount_yaw_nhc_measurement`). The
    nominal delta lives here, beside its error, since only the feedback changes it.
    """

    def __init__(self, cfg: FilterConfig, nhc: NHCConfig):
        self.cfg, self.nhc = cfg, nhc
        n = DIM_X + 1
        self.kf = KalmanFilter(dim_x=n, dim_z=6)
        self.kf.x = np.zeros((n, 1))
        P0 = np.zeros((n, n))
        P0[:DIM_X, :DIM_X] = initial_covariance(cfg)
        P0[MOUNT, MOUNT] = nhc.mount_yaw_sigma**2
        self.kf.P = P0
        self._zero_Q = np.zeros((n, n))
        self._I = np.eye(n)
        self.mount_yaw = float(nhc.mount_yaw)

    @property
    def mount_yaw_sigma(self) -> float:
        return float(np.sqrt(self.kf.P[MOUNT, MOUNT]))

    @staticmethod
    def _pad(M: np.ndarray, corner: float = 0.0) -> np.ndarray:
        """A 12-column (and 12-row if square) matrix of the paper's filter, padded for d_delta."""
        rows = M.shape[0] + (1 if M.shape[0] == DIM_X else 0)
        out = np.zeros((rows, DIM_X + 1))
        out[: M.shape[0], :DIM_X] = M
        if rows == DIM_X + 1:
            out[MOUNT, MOUNT] = corner
        return out

    def add_process_noise(self, dt: float) -> None:
        self.kf.predict(F=self._I, Q=self._pad(process_noise(self.cfg, dt), self.nhc.mount_yaw_q * dt))

    def propagate(self, Phi: np.ndarray) -> None:
        self.kf.predict(F=self._pad(Phi, 1.0), Q=self._zero_Q)

    def update(self, m: Measurement) -> np.ndarray:
        H = m.H if m.H.shape[1] == DIM_X + 1 else self._pad(m.H)
        return super().update(Measurement(m.z, H, m.R))

    def feedback(self, nominal: NominalState) -> NominalState:
        """As the paper's filter, plus delta += d_delta; x is then reset to zero (13 entries)."""
        self.mount_yaw += float(self.kf.x[MOUNT, 0])
        self.kf.x = self.kf.x[:DIM_X]  # the paper's feedback on the first 12 (it resets x to 12 zeros)
        corrected = super().feedback(nominal)
        self.kf.x = np.zeros((DIM_X + 1, 1))
        return corrected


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
        nhc = self.config.nhc
        _check_mount_yaw_config(nhc)
        self.ekf = MountYawEKF(self.config.filter, nhc) if nhc.estimate_mount_yaw else ErrorStateEKF(self.config.filter)
        # NHC in the vehicle frame (beyond the paper): with a configured or estimated mount yaw
        self._vehicle_frame_nhc = bool(nhc.estimate_mount_yaw) or nhc.mount_yaw != 0.0
        self.r_e = T0[:3, 3].copy()
        self.R_c_e = T0[:3, :3].copy()
        self.v_c = np.zeros(3) if v_c0 is None else np.asarray(v_c0, dtype=float).copy()
        self.omega_ec_c = np.zeros(3) if omega0 is None else np.asarray(omega0, dtype=float).copy()
        self.T_vo = T0.copy()
        if self.config.nhc.gate_window < 1:
            raise StereoVOError(f"[nhc] gate_window must be at least 1, got {self.config.nhc.gate_window}")
        self._recent_yaw_rates: deque[float] = deque(maxlen=self.config.nhc.gate_window)
        fc = self.config.filter
        self.model_error = ModelErrorEstimate(fc.model_error_window, fc.model_error_min_epochs) if fc.adaptive_model_error else None
        self._feeds_model_error = True
        # The state at the end of each epoch since the last OK one, keyed by the epoch's time: a
        # motion spans [t - dt, t] and starts from the state at t - dt. After a flagged frame (no
        # tracking, so the next motion bridges it) that is the state BEFORE the coasted epoch(s).
        self._snapshots: list[tuple[float, tuple]] = []
        # (y^T S^-1 y, ln det S, rows) of this epoch's NHC innovation, kept where models are compared
        self.nhc_innovation_stats: tuple[float, float, int] | None = None
        self._keep_innovation_stats = bool(nhc.estimate_mount_yaw)
        self._evidence = _EvidenceSums()
        # With the mount yaw estimated, the filter with the configured (fixed) mount runs beside it,
        # and each epoch reports the one the NHC innovations favour (two-model selection).
        self._fixed_mount: VONHCFilter | None = None
        self._selected = True
        if nhc.estimate_mount_yaw:
            fixed = copy.deepcopy(self.config)
            fixed.nhc.estimate_mount_yaw = False
            self._fixed_mount = type(self)(T0, fixed, v_c0, omega0)
            self._fixed_mount._keep_innovation_stats = True
            self._selected = False
            # both models weigh VO alike: the fixed-mount twin's model-error estimate (its NHC
            # innovations are the paper's) serves both, so the evidence compares the mounts alone
            self.model_error = self._fixed_mount.model_error
            self._feeds_model_error = False

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        """The filter's camera-0 pose (with the mount yaw estimated: that of the selected model)."""
        if self._fixed_mount is not None and not self._selected:
            return self._fixed_mount.T_ecef_cam0
        return self._own_pose()

    def _own_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_c_e
        T[:3, 3] = self.r_e
        return T

    # --- hooks (a subclass may override one, e.g. the mutation test flips the NHC innovation) ---
    def _nhc_measurement(self, v_c: np.ndarray, omega_ec_c: np.ndarray, dt: float) -> Measurement:
        if self._vehicle_frame_nhc:
            return mount_yaw_nhc_measurement(v_c, omega_ec_c, dt, self.mount_yaw, self.config.nhc)
        return nhc_measurement(v_c, omega_ec_c, dt, self.config.nhc)

    @property
    def mount_yaw(self) -> float:
        """The mount yaw NHC uses (rad; > 0 = camera left of the vehicle's forward axis)."""
        if isinstance(self.ekf, MountYawEKF):
            return self.ekf.mount_yaw
        return float(self.config.nhc.mount_yaw)

    @property
    def mount_yaw_sigma(self) -> float:
        """Standard deviation of the mount-yaw estimate (rad); 0 when it is not estimated."""
        return self.ekf.mount_yaw_sigma if isinstance(self.ekf, MountYawEKF) else 0.0

    @property
    def mount_yaw_log_evidence(self) -> float:
        """ln p(NHC innovations | delta estimated) - ln p(same | delta = configured mount_yaw) (nats),
        with the innovation covariances scaled by the estimated model's own mean NIS (at least 1)."""
        return self._evidence.log_evidence()

    # --- the epoch ---
    def step(self, motion: Motion) -> FilterEpoch:
        """Run one epoch (order in the module docstring) and return both poses.

        With ``estimate_mount_yaw`` both models step; the epoch reported is that of the filter
        with the estimated mount once the log evidence for it exceeds ``mount_yaw_min_log_evidence``
        (a model selection: the estimate costs NHC part of its gain, docs/filter.md), else that
        of the filter with the configured mount, carrying the estimate's fields all the same.
        """
        ep = self._step(motion)
        if self._fixed_mount is None:
            return ep
        ep_fixed = self._fixed_mount.step(motion)
        if self.nhc_innovation_stats is not None and self._fixed_mount.nhc_innovation_stats is not None:
            self._evidence.add(self.nhc_innovation_stats, self._fixed_mount.nhc_innovation_stats)
        evidence = self.mount_yaw_log_evidence
        self._selected = evidence > self.config.nhc.mount_yaw_min_log_evidence
        chosen = ep if self._selected else ep_fixed
        return replace(chosen, mount_yaw=ep.mount_yaw, mount_yaw_sigma=ep.mount_yaw_sigma,
                       mount_yaw_log_evidence=evidence, mount_yaw_selected=self._selected)

    def _step(self, motion: Motion) -> FilterEpoch:
        """One epoch of this filter alone."""
        self.nhc_innovation_stats = None
        if motion.status is MotionStatus.FIRST:
            self._snapshots = [(float(motion.t), self._snapshot())]
            return self._epoch(motion, np.zeros(3), np.zeros(3), False, False, None)
        if not np.isfinite(motion.dt) or motion.dt <= 0:
            raise StereoVOError(f"frame {motion.index} (t={motion.t}): motion dt={motion.dt} must be a positive number of seconds")
        dt = float(motion.dt)
        if not self._snapshots:  # no FIRST epoch given (the pipeline starts at motions[1]): the start state
            self._snapshots = [(float(motion.t) - dt, self._snapshot())]
        self._roll_back_to(float(motion.t) - dt)
        ep = self._step_from_start(motion, dt)
        if motion.status is MotionStatus.OK:
            self._snapshots.clear()
        self._snapshots.append((float(motion.t), self._snapshot()))
        return ep

    # --- the state at the start of a motion (a motion that bridges flagged frames) ---
    def _snapshot(self) -> tuple:
        mount = self.ekf.mount_yaw if isinstance(self.ekf, MountYawEKF) else None
        return (self.r_e.copy(), self.R_c_e.copy(), self.v_c.copy(), self.omega_ec_c.copy(),
                self.ekf.kf.x.copy(), self.ekf.kf.P.copy(), mount)  # fmt: skip

    def _roll_back_to(self, t_start: float) -> None:
        """Restore the state of the epoch at ``t_start`` if a later epoch has moved it since.

        A flagged frame (blank, corrupt) is never tracked, so the next motion carries
        dt = t[k+1] - t[k-1]; the coasted epoch was a prediction only, and applying the bridging
        motion from it would count the frame's time twice. Without a matching epoch (a motion
        stream whose t and dt do not line up) nothing changes.
        """
        tol = 1e-6 * max(1.0, abs(t_start))
        for i in range(len(self._snapshots) - 1, -1, -1):
            t_i, snap = self._snapshots[i]
            if abs(t_i - t_start) <= tol:
                if i < len(self._snapshots) - 1:
                    r_e, R_c_e, v_c, w, x, P, mount = snap
                    self.r_e, self.R_c_e, self.v_c, self.omega_ec_c = r_e.copy(), R_c_e.copy(), v_c.copy(), w.copy()
                    self.ekf.kf.x, self.ekf.kf.P = x.copy(), P.copy()
                    if mount is not None:
                        self.ekf.mount_yaw = mount
                # motions start no earlier than this one: older states are done, later ones superseded
                self._snapshots = [self._snapshots[i]]
                return

    def _step_from_start(self, motion: Motion, dt: float) -> FilterEpoch:
        """The epoch (OK or coasted) from the state at the start of its motion."""
        cfg = self.config
        zeros = np.zeros(3)
        nhc_applied = zupt_applied = False
        innovation = None
        v_vo = w_vo = zeros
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
        vo_pnp = vo_measurement(angles, dt, motion.R_pnp, cfg.filter.use_pnp_correlation)  # R_pnp as eq. 4 gives it
        floor = self.model_error.floor(dt) if self.model_error is not None else None
        vo = vo_pnp if floor is None or not floor.any() else vo_measurement(angles, dt, motion.R_pnp + floor, cfg.filter.use_pnp_correlation)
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
            nhc = self._nhc_measurement(v_vo, w_vo, dt)
            innovation = self.ekf.update(nhc)
            if self.model_error is not None and self._feeds_model_error:  # what R_pnp alone and sigma_nhc predict for y
                H0 = nhc.H[:1, :DIM_X] @ H_VO.T  # the innovation's dependence on (v_c, omega_ec_c)
                self.model_error.add(float(np.ravel(innovation)[0]), float((H0 @ vo_pnp.R @ H0.T)[0, 0] + nhc.R[0, 0]))
            if self._keep_innovation_stats:
                self.nhc_innovation_stats = _innovation_stats(innovation, self.ekf.kf.S)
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
            T_ecef_cam0=self._own_pose(),
            T_ecef_cam0_vo=self.T_vo.copy(),
            v_c=self.v_c.copy(),
            omega_ec_c=self.omega_ec_c.copy(),
            v_c_vo=np.array(v_vo, dtype=float),
            omega_vo=np.array(w_vo, dtype=float),
            nhc_applied=nhc_applied,
            zupt_applied=zupt_applied,
            status=motion.status,
            P=self.ekf.P[:DIM_X, :DIM_X].copy(),
            innovation=innovation,
            mount_yaw=self.mount_yaw,
            mount_yaw_sigma=self.mount_yaw_sigma,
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

    @property
    def mount_yaw(self) -> np.ndarray:
        """(N,) the mount-yaw estimate after each epoch (rad; the configured value when not estimated)."""
        return np.array([e.mount_yaw for e in self.epochs])

    @property
    def mount_yaw_sigma(self) -> np.ndarray:
        """(N,) its standard deviation (rad; 0 when not estimated)."""
        return np.array([e.mount_yaw_sigma for e in self.epochs])

    @property
    def mount_yaw_selected(self) -> np.ndarray:
        """(N,) bool: the epoch's pose is that of the filter with the estimated mount yaw."""
        return np.array([e.mount_yaw_selected for e in self.epochs])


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
