"""The epoch of the VO+NHC filter over a stream of ``Motion`` (paper section 3).

Order of one OK epoch (docs/PAPER-NOTES.md note 6: the correction must reach v_c and omega_ec_c BEFORE
they move position and attitude, or NHC does nothing):

1. v_c, omega_ec_c from the motion (eq. 6 with note 1's sign, eq. 9); with ``[direction_bias]
   estimate`` v_c turned by VO's direction bias of the epochs before (stereovo/direction_bias.py),
   with ``[filter] estimate_vo_rate_bias`` omega_ec_c less VO's rate bias as estimated so far
   (stereovo/vo_rate_bias.py);
2. P += Q (the random walk of the rate errors over the interval, eq. 11-12);
3. the "rates" measurements in order (stereovo/measurement.py): VO (Z = 0, H of eq. 16,
   R = A R_pnp A^T, eq. 15), then ZUPT, or NHC (eq. 18) if its gate passes;
4. feedback: the error state corrects r_e, R_c_e, v_c, omega_ec_c, then is reset;
5. mechanise with the corrected v_c, omega_ec_c (eq. 5-9, exact discrete form);
6. P = Phi P Phi^T with Phi of that step (eq. 14);
7. the "pose" measurements at the epoch's end (GNSS), and their feedback.

A motion that is not OK (no R_pnp; docs/filter.md): with ``coast_on_failure`` the filter
mechanises with the last corrected v_c and omega_ec_c, skips the rates updates and lets Q inflate
P; otherwise the pose holds (as VO alone does). A FIRST motion (frame 0) changes nothing. Every
motion spans [t - dt, t] and is applied from the state of the epoch at t - dt: a flagged frame is
never tracked, so the motion after it bridges the gap (dt = t[k+1] - t[k-1]) and starts from the
state before the coasted epoch, which was only a prediction.

:func:`make_filter` builds the filter a configuration asks for: this one, or with ``[mount_yaw]
estimate`` the bank of stereovo/mount_yaw.py that runs it twice (mount estimated and fixed).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from stereovo.config import Config
from stereovo.direction_bias import DirectionBiasEstimate, turn_velocity
from stereovo.ekf import DIM_X, AugmentedErrorStateEKF, ErrorStateEKF, NominalState, UpdateResult, transition_matrix
from stereovo.errors import StereoVOError
from stereovo.measurement import MeasurementModel, Stage, UpdateContext, find
from stereovo.mechanisation import attitude_increment, euler_rotation, mechanise, omega_from_euler, so3_exp, velocity_from_translation
from stereovo.model_error import ModelErrorEstimate
from stereovo.nhc import NHCUpdate
from stereovo.odometry import accumulate
from stereovo.types import Motion, MotionStatus
from stereovo.vo_update import VOUpdate
from stereovo.zupt import ZUPTUpdate


@dataclass
class FilterEpoch:
    """What one epoch produces."""

    index: int
    t: float
    T_ecef_cam0: np.ndarray  # 4x4, VO+NHC (the filter's pose)
    v_c: np.ndarray  # corrected velocity over the epoch, current camera frame (m/s)
    omega_ec_c: np.ndarray  # corrected angular rate (rad/s)
    v_c_vo: np.ndarray  # the VO velocity of eq. 6 (zeros on a failed epoch)
    omega_vo: np.ndarray  # the VO angular rate of eq. 9
    status: MotionStatus
    P: np.ndarray  # 12x12 after the epoch: pose errors at this epoch, rate errors of its interval
    updates: tuple[UpdateResult, ...] = ()  # every update tried this epoch, in order
    # the mount yaw (beyond the paper; stereovo/mount_yaw.py): the estimate after this epoch (or the
    # configured value), its sigma (0 when not estimated), ln of the Bayes factor of "estimated"
    # against "fixed", and whether this epoch's pose and rates come from the estimated model
    mount_yaw: float = 0.0  # rad
    mount_yaw_sigma: float = 0.0  # rad
    mount_yaw_log_evidence: float = 0.0  # nats
    mount_yaw_selected: bool = False
    direction_bias: float = 0.0  # rad, VO's direction bias turned out of the next epoch's v_c (0 when off)
    vo_rate_bias: np.ndarray | None = None  # rad/s, VO's rate bias estimated after the epoch (None when off)

    nhc_applied = property(lambda self: find(self.updates, "nhc") is not None)
    zupt_applied = property(lambda self: find(self.updates, "zupt") is not None)

    @property
    def innovation(self) -> np.ndarray | None:
        """The NHC innovation z - H x where NHC was applied."""
        nhc = find(self.updates, "nhc")
        return None if nhc is None else nhc.y


class VONHCFilter:
    """Stereo VO as the core of the error-state EKF in ECEF, with NHC and any further measurements.

    ``T_ecef_cam0`` is the camera-0 pose at the first epoch (known, as the paper assumes).
    ``v_c0``/``omega0`` are only used to coast through failed epochs before the first OK one.
    ``extra_measurements`` (e.g. GNSS) are applied after the built-in VO, ZUPT and NHC.
    ``ekf`` / ``model_error`` / ``feeds_model_error``: for the mount-yaw bank (its 13-state filter
    and the estimate it shares with its fixed twin).
    """

    nhc_model = NHCUpdate  # a test's mutant swaps in a broken NHC here

    def __init__(self, T_ecef_cam0: np.ndarray, config: Config | None = None, v_c0: np.ndarray | None = None,
                 omega0: np.ndarray | None = None, extra_measurements: Sequence[MeasurementModel] = (),
                 ekf: ErrorStateEKF | None = None, model_error: ModelErrorEstimate | None = None,
                 feeds_model_error: bool = True):  # fmt: skip
        self.config = cfg = (config if config is not None else Config()).check()
        T0 = np.asarray(T_ecef_cam0, dtype=float)
        if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
            raise StereoVOError(f"initial pose T_ecef_cam0 must be a finite 4x4 matrix, got shape {T0.shape}")
        if cfg.filter.estimate_vo_rate_bias and (cfg.mount_yaw.estimate or cfg.filter.order == "mechanise_first"):
            raise StereoVOError("[filter] estimate_vo_rate_bias needs [filter] order = \"update_first\" and "
                                "[mount_yaw] estimate = false")  # fmt: skip
        blocks = [b for model in extra_measurements for b in getattr(model, "extra_states", ())]  # e.g. a receiver's error
        if ekf is not None and blocks:
            raise StereoVOError("[gnss] receiver_error adds states the mount-yaw bank's filters do not carry: "
                                "switch [mount_yaw] estimate or [gnss] receiver_error off")  # fmt: skip
        if ekf is None and cfg.filter.estimate_vo_rate_bias:
            from stereovo.vo_rate_bias import VORateBiasEKF

            ekf = VORateBiasEKF(cfg.filter, blocks)
        elif ekf is None and blocks:
            ekf = AugmentedErrorStateEKF(cfg.filter, blocks)
        self.ekf = ekf if ekf is not None else ErrorStateEKF(cfg.filter)
        self.r_e, self.R_c_e = T0[:3, 3].copy(), T0[:3, :3].copy()
        self.v_c = np.zeros(3) if v_c0 is None else np.asarray(v_c0, dtype=float).copy()
        self.omega_ec_c = np.zeros(3) if omega0 is None else np.asarray(omega0, dtype=float).copy()
        fc = cfg.filter
        if model_error is None and fc.adaptive_model_error:
            model_error = ModelErrorEstimate(fc.model_error_window, fc.model_error_min_epochs, fc.model_error_scale_cap)
        self.model_error = model_error
        vo = VOUpdate(fc, model_error)
        estimated = cfg.mount_yaw if self.ekf.mount_yaw is not None else None
        nhc = self.nhc_model(cfg.nhc, vo, model_error if feeds_model_error else None, estimated)
        zupt = [ZUPTUpdate(cfg.zupt, vo)] if cfg.zupt.enabled else []
        self.measurements: list[MeasurementModel] = [vo, *zupt, nhc, *extra_measurements]
        if cfg.direction_bias.estimate and cfg.mount_yaw.estimate:
            raise StereoVOError("[direction_bias] estimate and [mount_yaw] estimate explain the same lateral velocity "
                                "in opposite ways: switch one of them off")  # fmt: skip
        self.direction_bias = (DirectionBiasEstimate(cfg.direction_bias, cfg.nhc)
                               if cfg.direction_bias.estimate else None)  # fmt: skip
        nhc.direction_bias = self.direction_bias  # NHC widens its noise by what b does not yet know
        # The state at the end of each epoch since the last OK one, keyed by the epoch's time: a
        # motion spans [t - dt, t] and starts from the state at t - dt (after a flagged frame, the
        # state BEFORE the coasted epoch(s)).
        self._snapshots: list[tuple[float, tuple]] = []

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R_c_e, self.r_e
        return T

    @property
    def mount_yaw(self) -> float:
        """The mount yaw NHC uses (rad; > 0 = camera left of the vehicle's forward axis)."""
        return self.ekf.mount_yaw if self.ekf.mount_yaw is not None else float(self.config.mount_yaw.value)

    @property
    def mount_yaw_sigma(self) -> float:
        """Standard deviation of the mount-yaw estimate (rad); 0 when it is not estimated."""
        return self.ekf.mount_yaw_sigma

    # --- the epoch ---
    def step(self, motion: Motion) -> FilterEpoch:
        """Run one epoch (order in the module docstring) from the state at the start of its motion."""
        if motion.status is MotionStatus.FIRST:
            self._snapshots = [(float(motion.t), self._snapshot())]
            return self._epoch(motion, np.zeros(3), np.zeros(3), [])
        if not np.isfinite(motion.dt) or motion.dt <= 0:
            raise StereoVOError(f"frame {motion.index} (t={motion.t}): motion dt={motion.dt} must be a positive number of seconds")
        dt = float(motion.dt)
        if not self._snapshots:  # no FIRST epoch given (the stream starts at motions[1]): the start state
            self._snapshots = [(float(motion.t) - dt, self._snapshot())]
        self._roll_back_to(float(motion.t) - dt)
        ep = self._step_from_start(motion, dt)
        if motion.status is MotionStatus.OK:
            self._snapshots.clear()
        self._snapshots.append((float(motion.t), self._snapshot()))
        return ep

    def _step_from_start(self, motion: Motion, dt: float) -> FilterEpoch:
        zeros = np.zeros(3)
        v_vo = w_vo = zeros
        results: list[UpdateResult] = []
        if motion.status is MotionStatus.OK:
            angles = np.asarray(motion.angles, dtype=float)
            v_vo = velocity_from_translation(np.asarray(motion.T, dtype=float), dt)  # eq. 6, v_c = -T/dt (note 1)
            w_measured = w_vo = omega_from_euler(angles, dt)  # eq. 9
            if self.ekf.vo_rate_bias is not None:  # beyond the paper: VO measures omega + b
                w_vo = w_measured - self.ekf.vo_rate_bias
            v_measured = v_vo
            if self.direction_bias is not None:  # beyond the paper: turned by the bias of the epochs before
                v_vo = turn_velocity(v_vo, self.direction_bias.value)
            R_p_c = euler_rotation(angles)
            if self.config.filter.order == "mechanise_first":  # the literal eq. 14; NHC cannot reach the pose (note 6)
                self._mechanise(v_vo, R_p_c.T, dt)
                self.ekf.add_process_noise(dt)
                self._apply("rates", motion, float(motion.t), dt, v_vo, w_vo, results)
                self._count_direction(v_measured, w_vo, dt)
                return self._epoch(motion, v_vo, w_vo, results)
            self.ekf.add_process_noise(dt)
            self._apply("rates", motion, float(motion.t) - dt, dt, v_vo, w_vo, results)
            self._count_direction(v_measured, w_vo, dt)
            dR = attitude_increment(R_p_c, self.omega_ec_c - w_measured, dt)  # VO's rotation, corrected
        else:
            self.ekf.add_process_noise(dt)
            if not self.config.filter.coast_on_failure:
                self.v_c, self.omega_ec_c = zeros.copy(), zeros.copy()
            dR = so3_exp(self.omega_ec_c * dt)
        self._mechanise(self.v_c, dR, dt)
        self._apply("pose", motion, float(motion.t), dt, v_vo, w_vo, results)
        return self._epoch(motion, v_vo, w_vo, results)

    def _count_direction(self, v_measured: np.ndarray, w_vo: np.ndarray, dt: float) -> None:
        """This epoch's VO direction into the direction-bias estimate, after its own updates."""
        if self.direction_bias is not None:
            self.direction_bias.add(v_measured, w_vo, dt)

    def _mechanise(self, v_c: np.ndarray, dR: np.ndarray, dt: float) -> None:
        """Eq. 5-9 (exact discrete form), then P = Phi P Phi^T with Phi of the step (eq. 14)."""
        self.r_e, self.R_c_e = mechanise(self.r_e, self.R_c_e, v_c, dR, dt)
        self.ekf.propagate(transition_matrix(self.R_c_e, v_c, dt))

    def _apply(self, stage: Stage, motion: Motion, t: float, dt: float, v_vo: np.ndarray, w_vo: np.ndarray,
               results: list[UpdateResult]) -> None:  # fmt: skip
        """The measurements of one stage in order, then the feedback into the nominal states.

        At the "rates" stage the nominal v_c and omega_ec_c ARE the VO's (eq. 15's Z = 0).
        """
        if stage == "rates":
            self.v_c, self.omega_ec_c = v_vo, w_vo
        applied = [r.name for r in results if r.accepted]
        accepted = False
        for model in (m for m in self.measurements if m.stage == stage):
            ctx = UpdateContext(motion, t, dt, v_vo, w_vo, self.r_e, self.R_c_e, self.v_c, self.omega_ec_c,
                                self.ekf.P, self.mount_yaw, tuple(applied))  # fmt: skip
            m = model.measurement(ctx)
            if m is None:
                continue
            result = self.ekf.update(m)
            results.append(result)
            model.after_update(ctx, result)
            if result.accepted:
                applied.append(result.name)
                accepted = True
        if stage == "rates" or accepted:
            nominal = self.ekf.feedback(NominalState(self.r_e, self.R_c_e, self.v_c, self.omega_ec_c))
            self.r_e, self.R_c_e, self.v_c, self.omega_ec_c = nominal.r_e, nominal.R_c_e, nominal.v_c, nominal.omega_ec_c

    # --- the state at the start of a motion (a motion that bridges flagged frames) ---
    def _snapshot(self) -> tuple:
        return (self.r_e.copy(), self.R_c_e.copy(), self.v_c.copy(), self.omega_ec_c.copy(),
                self.ekf.kf.x.copy(), self.ekf.kf.P.copy(),
                self.direction_bias.state() if self.direction_bias is not None else None,
                self.ekf.extra_values())  # fmt: skip

    def _roll_back_to(self, t_start: float) -> None:
        """Restore the state of the epoch at ``t_start`` if a later epoch has moved it since (a
        coasted epoch was a prediction only); without a matching epoch nothing changes."""
        tol = 1e-6 * max(1.0, abs(t_start))
        for i in range(len(self._snapshots) - 1, -1, -1):
            t_i, snap = self._snapshots[i]
            if abs(t_i - t_start) <= tol:
                if i < len(self._snapshots) - 1:
                    r_e, R_c_e, v_c, w, x, P, direction, extra = snap
                    self.r_e, self.R_c_e, self.v_c, self.omega_ec_c = r_e.copy(), R_c_e.copy(), v_c.copy(), w.copy()
                    self.ekf.kf.x, self.ekf.kf.P = x.copy(), P.copy()
                    if direction is not None:
                        self.direction_bias.restore(direction)
                    self.ekf.restore_extra_values(extra)  # a mount yaw, a rate bias, a receiver's error
                self._snapshots = [self._snapshots[i]]  # older states are done, later ones superseded
                return

    def _epoch(self, motion: Motion, v_vo: np.ndarray, w_vo: np.ndarray, results: list[UpdateResult]) -> FilterEpoch:
        return FilterEpoch(motion.index, motion.t, self.T_ecef_cam0, self.v_c.copy(), self.omega_ec_c.copy(),
                           np.array(v_vo, dtype=float), np.array(w_vo, dtype=float), motion.status,
                           self.ekf.P[:DIM_X, :DIM_X].copy(), tuple(results), self.mount_yaw, self.mount_yaw_sigma,
                           direction_bias=self.direction_bias.value if self.direction_bias is not None else 0.0,
                           vo_rate_bias=None if self.ekf.vo_rate_bias is None else self.ekf.vo_rate_bias.copy())  # fmt: skip


def make_filter(T_ecef_cam0: np.ndarray, config: Config | None = None, v_c0: np.ndarray | None = None,
                omega0: np.ndarray | None = None, extra_measurements: Sequence[MeasurementModel] = (),
                filter_cls: type[VONHCFilter] = VONHCFilter, bank_cls: type | None = None):  # fmt: skip
    """The filter ``config`` asks for: a :class:`VONHCFilter`, or with ``[mount_yaw] estimate`` the
    two-filter bank of stereovo/mount_yaw.py (both have ``step(motion) -> FilterEpoch``)."""
    config = config if config is not None else Config()
    if not config.mount_yaw.estimate:
        return filter_cls(T_ecef_cam0, config, v_c0, omega0, extra_measurements)
    if bank_cls is None:
        from stereovo.mount_yaw import MountYawBank as bank_cls  # the bank builds on this module
    return bank_cls(T_ecef_cam0, config, v_c0, omega0, extra_measurements, filter_cls)


@dataclass
class FilterRun:
    """A whole stream through the filter: one row per motion."""

    index: np.ndarray  # (N,)
    t: np.ndarray  # (N,)
    T_ecef_cam0_vo: np.ndarray  # (N, 4, 4) VO alone (the motions accumulated)
    T_ecef_cam0_vo_nhc: np.ndarray  # (N, 4, 4) VO+NHC
    nhc_applied: np.ndarray  # (N,) bool
    P_diag: np.ndarray  # (N, 12)
    epochs: list[FilterEpoch]
    mount_yaw: np.ndarray  # (N,) the estimate after each epoch (rad; the configured value when not estimated)
    mount_yaw_sigma: np.ndarray  # (N,) its standard deviation (rad; 0 when not estimated)
    mount_yaw_selected: np.ndarray  # (N,) bool: the epoch's pose is the estimated model's


def run_filter(T_ecef_cam0: np.ndarray, motions: Iterable[Motion], config: Config | None = None,
               filter_cls: type[VONHCFilter] = VONHCFilter, extra_measurements: Sequence[MeasurementModel] = (),
               bank_cls: type | None = None) -> FilterRun:  # fmt: skip
    """Run ``motions`` through a fresh filter (:func:`make_filter`) started at ``T_ecef_cam0``."""
    motions = list(motions)
    f = make_filter(T_ecef_cam0, config, extra_measurements=extra_measurements, filter_cls=filter_cls, bank_cls=bank_cls)
    epochs = [f.step(m) for m in motions]
    if not epochs:
        raise StereoVOError("run_filter: no motions given")
    def column(field: str) -> np.ndarray:
        return np.array([getattr(e, field) for e in epochs])

    return FilterRun(column("index"), column("t"), accumulate(T_ecef_cam0, motions)[1:], column("T_ecef_cam0"),
                     column("nhc_applied"), np.array([np.diag(e.P) for e in epochs]), epochs, column("mount_yaw"),
                     column("mount_yaw_sigma"), column("mount_yaw_selected"))  # fmt: skip
