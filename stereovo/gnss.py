"""The GNSS position measurement of the error-state EKF (issue 17; beyond the paper, which has none).

A fix ``r_gnss_e`` (ECEF) of the antenna, which sits at the lever arm ``l_c`` from camera 0 (camera
frame), observes the pose at the epoch's end time ("pose" stage of the measurement interface,
docs/filter.md): with the error state true minus estimated and the attitude error a LEFT
perturbation in ECEF (``R_true = Exp(eps) R_c_e``, stereovo/ekf.py)::

    r_ant_true = r_e + dr_e + Exp(eps) R_c_e l_c  ~=  r_e + R_c_e l_c + dr_e - [R_c_e l_c]x eps
    z = r_gnss_e - (r_e + R_c_e l_c),   H = [I3, 0, -[R_c_e l_c]x, 0]

R is the receiver's reported accuracy (ENU sigmas, times ``sigma_scale``, floored at ``min_sigma``)
rotated into ECEF: ``R = R_ecef_enu diag(sigma^2) R_ecef_enu^T``. A chi-square gate on the NIS
``y^T S^-1 y`` (3 degrees of freedom, ``gate_chi2``) rejects a fix that disagrees with the
prediction beyond its accuracy: a multipath jump the receiver did not report. The filter's P does
not grow with VO's real drift (on the clean simulated drives it stays near R's size through a
60 s outage while the error reaches metres), so after ``gate_reset_s`` without an applied fix (an
outage, or a run of rejections) fixes are applied ungated until one passes the gate again:
otherwise the first fixes after every outage would be rejected as jumps, and an overconfident
filter could lock GNSS out for good. A multipath jump lasts seconds, so in open sky it meets the gate.

:func:`run_gnss_estimators` runs the two estimators with GNSS over a motion stream: VO+GNSS (the
filter with NHC disabled) and VO+NHC+GNSS. GNSS never replaces VO: the filter's epochs are VO's,
and a stream without OK motions is refused (:func:`check_vo_for_gnss`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from stereovo.config import Config, GNSSConfig
from stereovo.datasets.gnss import GNSSFixes
from stereovo.ekf import ATT, DIM_X, POS, ExtraStates, Measurement, UpdateResult
from stereovo.errors import StereoVOError
from stereovo.filter import VONHCFilter, make_filter
from stereovo.geodesy import R_ecef_enu, T_ecef_enu
from stereovo.geometry import inv_T, skew
from stereovo.measurement import UpdateContext
from stereovo.types import Motion, MotionStatus


def fix_covariance(lla: np.ndarray, sigma_enu: np.ndarray, cfg: GNSSConfig) -> np.ndarray:
    """(3, 3) ECEF covariance of a fix from its reported ENU sigmas (less the part the receiver-error
    states carry, with ``cfg.receiver_error``)."""
    s = np.asarray(sigma_enu, dtype=float) * cfg.sigma_scale
    if cfg.receiver_error:
        s = np.sqrt(np.maximum(s**2 - cfg.receiver_error_sigma**2, 0.0))
    s = np.maximum(s, cfg.min_sigma)
    R = R_ecef_enu(float(lla[0]), float(lla[1]))
    return R @ np.diag(s**2) @ R.T


class ReceiverError(ExtraStates):
    """The receiver's slowly varying position error e (ECEF, 3 states): first-order Gauss-Markov,
    ``receiver_error_sigma`` per axis in steady state, correlation time ``receiver_error_tau``
    (PSD q = 2 sigma^2 / tau). A fix measures the antenna plus e plus white noise, so its H has I on
    d_e and its innovation is taken less the nominal e::

        z = r_gnss_e - (r_e + R_c_e l_c) - e_hat,   H = [I3, 0, -[R_c_e l_c]x, 0 | I3]
    """

    name = "gnss_receiver_error"

    def __init__(self, cfg: GNSSConfig, measurement: str = "gnss"):
        sigma2, tau = cfg.receiver_error_sigma**2, cfg.receiver_error_tau
        super().__init__([sigma2] * 3, 2.0 * sigma2 / tau, tau)
        self.measurement = measurement

    def observe(self, m: Measurement) -> Measurement:
        if m.name != self.measurement:
            return m
        m.H[:, self.cols] = np.eye(3)
        return replace(m, z=m.z - self.value.reshape(3, 1))


def gnss_jacobian(l_e: np.ndarray) -> np.ndarray:
    """H = [I3, 0, -[R_c_e l_c]x, 0] (3 x 12), ``l_e = R_c_e l_c``."""
    H = np.zeros((3, DIM_X))
    H[:, POS] = np.eye(3)
    H[:, ATT] = -skew(l_e)
    return H


@dataclass
class GNSSLog:
    """Every fix tried: its time, accepted or rejected by the gate, and the NIS."""

    t: list[float] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)

    @property
    def rejected(self) -> int:
        return int(len(self.accepted) - sum(self.accepted))


class GNSSPosition:
    """A MeasurementModel (stage "pose") over a drive's fixes; ``lever_arm_c``: camera 0 -> antenna."""

    stage = "pose"

    def __init__(self, fixes: GNSSFixes, lever_arm_c: np.ndarray, cfg: GNSSConfig, name: str = "gnss"):
        self.name = name
        self.cfg = cfg
        self.t = np.asarray(fixes.t, dtype=float)
        self.r_gnss_e = fixes.r_e
        self.R = np.array([fix_covariance(fixes.lla[i], fixes.sigma_enu[i], cfg) for i in range(len(fixes))]).reshape(-1, 3, 3)
        self.l_c = np.asarray(lever_arm_c, dtype=float).reshape(3)
        self.log = GNSSLog()
        #: the states this measurement brings to the filter (VONHCFilter asks its extra measurements)
        self.extra_states = (ReceiverError(cfg, name),) if cfg.receiver_error else ()
        self._last_accepted: float | None = None  # time of the last fix applied (None: none asked yet)
        self._ungated = False  # re-acquiring: fixes applied ungated until one passes the gate again

    def _fix_at(self, t: float) -> int | None:
        if not len(self.t):
            return None
        i = int(np.searchsorted(self.t, t))
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.t)), key=lambda j: abs(self.t[j] - t))
        return best if abs(self.t[best] - t) <= self.cfg.max_time_offset else None

    def measurement(self, ctx: UpdateContext):
        i = self._fix_at(float(ctx.t))
        if i is None:
            return None
        l_e = ctx.R_c_e @ self.l_c
        z = (self.r_gnss_e[i] - (ctx.r_e + l_e)).reshape(3, 1)
        if self._last_accepted is None:
            self._last_accepted = float(ctx.t)  # the start: the pose is known, the gate applies
        if float(ctx.t) - self._last_accepted >= self.cfg.gate_reset_s:  # an outage, or every fix rejected
            self._ungated = True
        gate = self.cfg.gate_chi2 if self.cfg.gate and not self._ungated else None
        return Measurement(z, gnss_jacobian(l_e), self.R[i], self.name, gate)

    def after_update(self, ctx: UpdateContext, result: UpdateResult) -> None:
        self.log.t.append(float(ctx.t))
        self.log.accepted.append(bool(result.accepted))
        self.log.nis.append(float(result.nis))
        if result.accepted:
            self._last_accepted = float(ctx.t)
        if result.nis <= self.cfg.gate_chi2:  # a fix the gate would pass: the filter agrees with GNSS again
            self._ungated = False


# ---- running the filter with GNSS ---------------------------------------------------------------
def check_vo_for_gnss(motions: list[Motion]) -> None:
    """GNSS corrects VO's drift; it cannot stand in for VO. A stream without one OK motion is
    refused: the filter would coast on its initial speed between fixes and invent a path."""
    ok = sum(m.status is MotionStatus.OK for m in motions)
    if ok == 0:
        raise StereoVOError(f"GNSS needs the VO motions it corrects: none of the {len(motions)} epochs produced a motion "
                            "(VO off or failed); a GNSS-only track is not an estimate of this package")  # fmt: skip


def lever_arm(config: GNSSConfig, T_cam0_imu: np.ndarray | None) -> np.ndarray:
    """camera 0 -> antenna (camera frame): the OXTS unit's origin from the calibration, or the config's."""
    if config.lever_arm_source == "config":
        return np.asarray(config.lever_arm, dtype=float)
    if T_cam0_imu is None:
        raise StereoVOError("[gnss] lever_arm_source = 'calibration' needs the drive's IMU-to-camera calibration "
                            "(KITTI raw); set lever_arm_source = 'config' and [gnss] lever_arm")  # fmt: skip
    return np.asarray(T_cam0_imu, dtype=float)[:3, 3].copy()


#: metrics.json keys of the estimators with GNSS
VO_GNSS, VO_NHC_GNSS = "vo_gnss", "vo_nhc_gnss"


@dataclass
class GNSSRun:
    """Poses (reference ENU) of the estimators with GNSS, and each one's log of fixes."""

    T_enu: dict[str, np.ndarray]
    logs: dict[str, GNSSLog]


def run_gnss_estimators(motions: list[Motion], T_enu_cam0_start: np.ndarray, lla0: np.ndarray, v0: np.ndarray, w0: np.ndarray,
                        config: Config, fixes: GNSSFixes, lever_arm_c: np.ndarray, filter_cls=None,
                        model_cls: type[GNSSPosition] | None = None) -> GNSSRun:
    """VO+GNSS (NHC disabled) and VO+NHC+GNSS over one motion stream, in the ENU frame at ``lla0``
    (``filter_cls``, ``model_cls``: the tests' mutants of the filter and of the measurement)."""
    check_vo_for_gnss(motions)
    T_ecef_enu0 = T_ecef_enu(lla0)
    out, logs = {}, {}
    for name, nhc in ((VO_GNSS, False), (VO_NHC_GNSS, True)):
        cfg = copy.deepcopy(config)
        cfg.nhc.enabled = nhc and config.nhc.enabled  # VO+GNSS: the filter with NHC disabled
        model = (model_cls or GNSSPosition)(fixes, lever_arm_c, cfg.gnss)
        flt = make_filter(T_ecef_enu0 @ T_enu_cam0_start, cfg, v0, w0, extra_measurements=(model,), filter_cls=filter_cls or VONHCFilter)
        T = [np.asarray(T_enu_cam0_start, dtype=float).copy()]
        for m in motions[1:]:
            T.append(inv_T(T_ecef_enu0) @ flt.step(m).T_ecef_cam0)
        out[name], logs[name] = np.stack(T), model.log
    return GNSSRun(out, logs)


def drive_fixes(dataset, config: Config) -> GNSSFixes:
    """The fixes a run uses: the drive's gnss/ stream, else one made from its OXTS record
    (``[gnss] from_reference``); ``[gnss] outages`` are cut out of either. Checked before any frame."""
    g = config.gnss
    root = getattr(dataset, "root", "the drive")
    if dataset.gnss is not None and not g.from_reference:
        fixes = dataset.gnss
    elif g.from_reference:
        oxts = getattr(dataset, "oxts", None)
        if oxts is None:
            raise StereoVOError(f"{root}: [gnss] from_reference = {g.from_reference!r} needs the drive's OXTS record (KITTI raw)")
        from stereovo.datasets.gnss import from_reference

        fixes = from_reference(np.asarray(dataset.timestamps), oxts[:, :3], g.from_reference, list(g.outages),
                               g.reference_rate_hz, g.reference_seed)  # fmt: skip
    else:
        raise StereoVOError(f"{root}: [gnss] enabled but the drive has no gnss/ folder; simulate it with a [gnss] "
                            "table in the scenario, or set [gnss] from_reference = \"dgps\" (a stream made from the OXTS record)")  # fmt: skip
    if g.outages and fixes is dataset.gnss:
        fixes = fixes.without(list(g.outages))
    if len(fixes) == 0:
        raise StereoVOError(f"{root}: the GNSS stream ({fixes.source}) holds no fix within the run's frames")
    return fixes


def run_for_dataset(dataset, motions: list[Motion], ref, v0: np.ndarray, w0: np.ndarray, config: Config) -> tuple[GNSSRun, GNSSFixes]:
    """Both GNSS estimators on a dataset's motions (its fixes from :func:`drive_fixes`)."""
    fixes = drive_fixes(dataset, config)
    l_c = lever_arm(config.gnss, getattr(dataset, "T_cam0_imu", None))
    return run_gnss_estimators(motions, ref.T_enu_cam0[0], ref.lla0, v0, w0, config, fixes, l_c), fixes
