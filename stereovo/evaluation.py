"""Accuracy of estimated camera-0 trajectories against a reference (the paper's section 4).

Core maths only: no file I/O, no plotting (those live in :mod:`stereovo.report` and
:mod:`stereovo.plotting`). Every trajectory is an (N, 4, 4) array of camera-0 poses ``T_enu_cam0``
in the local east-north-up frame of :class:`stereovo.reference.Reference` (origin: camera 0 at the
first epoch), epoch k of the estimate matching epoch k of the reference.

Two families of metrics:

- the paper's: per-epoch east/north/horizontal position error (estimate minus reference), RMS and
  MAX of each (Tables 1-3), horizontal distance travelled along the reference and the relative
  horizontal error = horizontal RMS / distance (Table 4); and the horizontal error at the last
  epoch, also over the distance (the figure libviso2's anchor poses are quoted with);
- the KITTI odometry benchmark's t_err / r_err, computed as the devkit's ``evaluate_odometry.cpp``
  does (segments of 100..800 m starting every 10 frames, lengths from the ground truth).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from stereovo.geometry import inv_T

#: Segment lengths (m) of the KITTI odometry devkit (evaluate_odometry.cpp, ``lengths``).
KITTI_SEGMENT_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
#: The devkit starts a segment every 10 frames (``step_size``, one second at 10 Hz).
KITTI_STEP_FRAMES = 10


@dataclass
class EpochErrors:
    """Per-epoch position error of an estimate, estimate minus reference, in the local ENU frame (m)."""

    east: np.ndarray
    north: np.ndarray
    up: np.ndarray

    @property
    def horizontal(self) -> np.ndarray:
        return np.hypot(self.east, self.north)

    def __len__(self) -> int:
        return len(self.east)


@dataclass
class KittiOdometryError:
    """The devkit's averaged segment errors, and the segments they average."""

    t_err: float  # translation error per metre travelled (fraction; x100 for %)
    r_err: float  # rotation error per metre travelled (rad/m)
    segments: np.ndarray  # (M, 4): first_frame, length (m), t_err, r_err of each segment

    @property
    def t_err_pct(self) -> float:
        return 100.0 * self.t_err

    @property
    def r_err_deg_per_100m(self) -> float:
        return float(np.degrees(self.r_err) * 100.0)


@dataclass
class DriveMetrics:
    """One estimator on one drive: exactly the keys of ``metrics.json`` (see :meth:`to_dict`)."""

    east_rms_m: float
    north_rms_m: float
    horizontal_rms_m: float
    east_max_m: float
    north_max_m: float
    horizontal_max_m: float
    distance_m: float
    relative_horizontal_error_pct: float | None  # None where the reference does not move
    final_horizontal_error_m: float | None  # at the last epoch (None only in files written before it existed)
    final_horizontal_error_pct: float | None  # final horizontal error / distance; None where the reference does not move
    kitti_t_err_pct: float | None  # None where the drive is too short for a 100 m segment
    kitti_r_err_deg_per_100m: float | None
    frames: int
    frames_per_second: float | None = None  # processing rate, filled by the caller

    def to_dict(self) -> dict[str, Any]:
        return {k: _plain(v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DriveMetrics:
        names = [f.name for f in dataclasses.fields(cls)]
        optional = ("frames_per_second", "final_horizontal_error_m", "final_horizontal_error_pct")
        missing = [n for n in names if n not in data and n not in optional]
        if missing:
            raise ValueError(f"metrics lack {', '.join(missing)}")
        return cls(**{n: data.get(n) for n in names})


def _plain(v: Any) -> Any:
    """numpy scalars to Python numbers (for JSON); NaN to None."""
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def check_trajectories(T_est: np.ndarray, T_ref: np.ndarray) -> None:
    """Raise a ValueError unless both are finite (N, 4, 4) pose arrays of the same length N >= 1."""
    for name, T in (("estimate", T_est), ("reference", T_ref)):
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"{name} poses must be (N, 4, 4), got {T.shape}")
        if not np.all(np.isfinite(T)):
            k = int(np.argmax(~np.all(np.isfinite(T), axis=(1, 2))))
            raise ValueError(f"{name} pose of epoch {k} is not finite")
    if len(T_est) != len(T_ref):
        raise ValueError(f"estimate has {len(T_est)} poses, reference {len(T_ref)}: epochs must match")
    if len(T_ref) == 0:
        raise ValueError("empty trajectories")


def epoch_errors(T_enu_est: np.ndarray, T_enu_ref: np.ndarray) -> EpochErrors:
    """Per-epoch east/north/up error of camera 0, estimate minus reference (the paper's Figures 3, 5, 7)."""
    T_enu_est, T_enu_ref = np.asarray(T_enu_est, float), np.asarray(T_enu_ref, float)
    check_trajectories(T_enu_est, T_enu_ref)
    d = T_enu_est[:, :3, 3] - T_enu_ref[:, :3, 3]
    return EpochErrors(d[:, 0], d[:, 1], d[:, 2])


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)))


def horizontal_distance(T_enu_ref: np.ndarray) -> float:
    """Horizontal distance travelled (m): the sum of the east/north steps of the reference."""
    p = np.asarray(T_enu_ref, float)[:, :2, 3]
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def trajectory_distances(T_ref: np.ndarray) -> np.ndarray:
    """Cumulative 3-D path length at each frame, from the ground truth (devkit ``trajectoryDistances``)."""
    p = np.asarray(T_ref, float)[:, :3, 3]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def last_frame_from_segment_length(dist: np.ndarray, first_frame: int, length: float) -> int:
    """First frame whose distance exceeds ``dist[first_frame] + length`` (strictly), or -1 (devkit)."""
    # dist never decreases, so a binary search finds the devkit's linear scan's answer
    last = int(np.searchsorted(dist, dist[first_frame] + length, side="right"))
    return last if last < len(dist) else -1


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix from its trace, clamped as the devkit's ``rotationError``."""
    d = 0.5 * (np.trace(R[:3, :3]) - 1.0)
    return float(np.arccos(np.clip(d, -1.0, 1.0)))


def kitti_segment_errors(
    T_ref: np.ndarray,
    T_est: np.ndarray,
    lengths: tuple[float, ...] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_STEP_FRAMES,
) -> np.ndarray:
    """(M, 4) rows ``first_frame, length, t_err, r_err`` as ``calcSequenceErrors`` of evaluate_odometry.cpp.

    For each first frame (every ``step`` frames) and each length: the last frame is the first one
    farther than ``length`` along the ground truth; the pose error is
    ``inv(inv(E_first) E_last) @ inv(G_first) G_last``; t_err = |its translation| / length and
    r_err = its rotation angle / length. Relative poses make this independent of the world frame in
    which either trajectory is expressed.
    """
    T_ref, T_est = np.asarray(T_ref, float), np.asarray(T_est, float)
    check_trajectories(T_est, T_ref)
    dist = trajectory_distances(T_ref)
    rows = []
    for first in range(0, len(T_ref), step):
        for length in lengths:
            last = last_frame_from_segment_length(dist, first, length)
            if last == -1:
                continue
            delta_gt = inv_T(T_ref[first]) @ T_ref[last]
            delta_est = inv_T(T_est[first]) @ T_est[last]
            E = inv_T(delta_est) @ delta_gt
            rows.append((first, length, np.linalg.norm(E[:3, 3]) / length, rotation_angle(E) / length))
    return np.array(rows, dtype=float).reshape(-1, 4)


def kitti_odometry_error(
    T_ref: np.ndarray,
    T_est: np.ndarray,
    lengths: tuple[float, ...] = KITTI_SEGMENT_LENGTHS,
    step: int = KITTI_STEP_FRAMES,
) -> KittiOdometryError | None:
    """The devkit's t_err and r_err averaged over all segments (``getStats``); None where none fits."""
    seg = kitti_segment_errors(T_ref, T_est, lengths, step)
    if len(seg) == 0:
        return None
    return KittiOdometryError(float(seg[:, 2].mean()), float(seg[:, 3].mean()), seg)


def kitti_overall_error(segments: Iterable[np.ndarray]) -> KittiOdometryError | None:
    """The devkit's overall t_err / r_err of several sequences: the mean over all their segments.

    ``evaluate_odometry.cpp`` appends every sequence's segment errors to one list and averages that
    (``getStats(total_err)``), so a long sequence weighs by its segment count, not as one sequence.
    ``segments`` are the (M, 4) arrays of :func:`kitti_segment_errors`; None where none holds a segment.
    """
    seg = np.concatenate([np.asarray(s, float).reshape(-1, 4) for s in segments] or [np.empty((0, 4))])
    if len(seg) == 0:
        return None
    return KittiOdometryError(float(seg[:, 2].mean()), float(seg[:, 3].mean()), seg)


def drive_metrics(
    T_enu_est: np.ndarray,
    T_enu_ref: np.ndarray,
    frames_per_second: float | None = None,
) -> DriveMetrics:
    """All metrics.json numbers of one estimator on one drive (``stereovo run`` and ``stereovo eval``)."""
    err = epoch_errors(T_enu_est, T_enu_ref)
    h = err.horizontal
    distance = horizontal_distance(T_enu_ref)
    h_rms = rms(h)  # = sqrt(east_rms^2 + north_rms^2), as the paper's tables
    kitti = kitti_odometry_error(T_enu_ref, T_enu_est)
    return DriveMetrics(
        east_rms_m=rms(err.east),
        north_rms_m=rms(err.north),
        horizontal_rms_m=h_rms,
        east_max_m=max_abs(err.east),
        north_max_m=max_abs(err.north),
        horizontal_max_m=max_abs(h),
        distance_m=distance,
        relative_horizontal_error_pct=100.0 * h_rms / distance if distance > 0 else None,
        final_horizontal_error_m=float(h[-1]),
        final_horizontal_error_pct=100.0 * float(h[-1]) / distance if distance > 0 else None,
        kitti_t_err_pct=None if kitti is None else kitti.t_err_pct,
        kitti_r_err_deg_per_100m=None if kitti is None else kitti.r_err_deg_per_100m,
        frames=len(err),
        frames_per_second=frames_per_second,
    )


def rate_errors(motions: list, v_c_nhc: np.ndarray, omega_nhc: np.ndarray, T_ref: np.ndarray,
                timestamps: np.ndarray) -> dict[str, np.ndarray]:
    """Per-epoch errors of the lateral velocity v_x and the yaw rate omega_y (camera frame), of VO
    alone and as corrected by the filter, against the reference's own eq. 6/9 rates.

    Epoch k is the interval k-1 -> k; NaN at epoch 0 and where VO failed. Keys: vx_vo, vx_nhc,
    wy_vo, wy_nhc (m/s, rad/s).
    """
    from stereovo.geometry import R_to_euler
    from stereovo.mechanisation import omega_from_euler, velocity_from_translation

    n = len(T_ref)
    out = {k: np.full(n, np.nan) for k in ("vx_vo", "vx_nhc", "wy_vo", "wy_nhc")}
    for k in range(1, n):
        m = motions[k]
        if not m.ok:
            continue
        dt = timestamps[k] - timestamps[k - 1]
        rel = inv_T(T_ref[k]) @ T_ref[k - 1]
        v_true = velocity_from_translation(rel[:3, 3], dt)
        w_true = omega_from_euler(R_to_euler(rel[:3, :3]), dt)
        out["vx_vo"][k] = velocity_from_translation(m.T, m.dt)[0] - v_true[0]
        out["wy_vo"][k] = omega_from_euler(m.angles, m.dt)[1] - w_true[1]
        out["vx_nhc"][k] = v_c_nhc[k, 0] - v_true[0]
        out["wy_nhc"][k] = omega_nhc[k, 1] - w_true[1]
    return out


def motion_errors(motions: list, T_ref: np.ndarray) -> dict[str, np.ndarray]:
    """Each OK epoch's motion error against the reference and its NEES under R_pnp.

    The true parameters of epoch k are those of T_c_p = inv(T_ref[k]) @ T_ref[k-1] in eq. 1's
    order (alpha, beta, gamma, tx, ty, tz). Returns ``errors`` (m, 6), ``sigmas`` (m, 6) (square
    roots of R_pnp's diagonal), ``nees`` (m,) = e^T R_pnp^-1 e (chi-square with 6 degrees of
    freedom, mean 6, if R_pnp is the motion's covariance), and ``index`` (m,) the epochs used.
    """
    from stereovo.geometry import R_to_euler

    errors, sigmas, nees, index = [], [], [], []
    for k in range(1, min(len(motions), len(T_ref))):
        m = motions[k]
        if not m.ok or m.R_pnp is None:
            continue
        rel = inv_T(T_ref[k]) @ T_ref[k - 1]
        e = np.concatenate([m.angles, m.T]) - np.concatenate([R_to_euler(rel[:3, :3]), rel[:3, 3]])
        errors.append(e)
        sigmas.append(np.sqrt(np.diag(m.R_pnp)))
        nees.append(float(e @ np.linalg.solve(m.R_pnp, e)))
        index.append(k)
    return {"errors": np.reshape(errors, (-1, 6)), "sigmas": np.reshape(sigmas, (-1, 6)), "nees": np.asarray(nees),
            "index": np.asarray(index, int)}  # fmt: skip


# --- per-epoch motions: rates against a reference's, and their statistics --------------------------

#: The six motion quantities reported per epoch, each an entry of the (v_c, omega_ec_c) vector of
#: eq. 6 and 9 (camera 0 at the current epoch: x right, y down, z forward; the order in which A of
#: eq. 15 maps R_pnp): lateral = v_x, vertical = v_y (down positive), forward = v_z, pitch rate =
#: omega_x, yaw rate = omega_y (about the down axis: positive turning right), roll rate = omega_z.
MOTION_QUANTITIES: dict[str, int] = {
    "forward_speed": 2, "yaw_rate": 4, "pitch_rate": 3, "roll_rate": 5, "lateral_velocity": 0, "vertical_velocity": 1,
}  # fmt: skip
#: The chi-square 95 % band of a 6-dof NEES (scipy.stats.chi2.ppf(0.025 / 0.975, 6)).
NEES_BAND_6DOF: tuple[float, float] = (1.2373442457912027, 14.44937533544792)


def relative_pose_rates(T_c_p: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """(N, 6) (v_c, omega_ec_c) of relative poses T_c_p (previous -> current camera) over ``dt``,
    by eq. 6 (note 1's sign) and eq. 9 applied to their Euler angles: exactly what VO's motions give."""
    from stereovo.geometry import R_to_euler
    from stereovo.mechanisation import omega_from_euler, velocity_from_translation

    out = np.empty((len(T_c_p), 6))
    for k, (M, h) in enumerate(zip(np.asarray(T_c_p, float), np.broadcast_to(dt, (len(T_c_p),)))):
        out[k] = np.concatenate([velocity_from_translation(M[:3, 3], h), omega_from_euler(R_to_euler(M[:3, :3]), h)])
    return out


def pose_increment_rates(T_w_c: np.ndarray, timestamps: np.ndarray) -> np.ndarray:
    """(N, 6) rates of each interval k-1 -> k of a pose sequence (any world frame), NaN at epoch 0."""
    T_w_c, t = np.asarray(T_w_c, float), np.asarray(timestamps, float)
    out = np.full((len(T_w_c), 6), np.nan)
    if len(T_w_c) > 1:
        rel = np.stack([inv_T(T_w_c[k]) @ T_w_c[k - 1] for k in range(1, len(T_w_c))])
        out[1:] = relative_pose_rates(rel, np.diff(t))
    return out


def motion_rates(motions: list) -> tuple[np.ndarray, np.ndarray]:
    """VO's (N, 6) rates and their (N, 6, 6) covariances A R_pnp A^T (eq. 15); NaN where not OK."""
    from stereovo.mechanisation import vo_rate_covariance

    rates, cov = np.full((len(motions), 6), np.nan), np.full((len(motions), 6, 6), np.nan)
    for k, m in enumerate(motions):
        if not m.ok:
            continue
        rates[k] = relative_pose_rates(m.T_c_p[None], m.dt)[0]
        if m.R_pnp is not None:
            cov[k] = vo_rate_covariance(m.angles, m.dt, m.R_pnp)
    return rates, cov


def motion_error_statistics(rates: np.ndarray, ref_rates: np.ndarray, cov: np.ndarray | None = None) -> dict:
    """Per-epoch errors ``rates - ref_rates`` (N, 6) and their statistics, over the epochs where both are finite.

    Per quantity of MOTION_QUANTITIES: ``mean`` (the bias), ``std`` (ddof 1), ``sem`` = std / sqrt(n)
    (the standard error of the mean if the epochs' errors are independent), ``rms``, and with
    ``cov`` ``claimed_sigma``, the mean over epochs of the quantity's sigma in ``cov``. Then
    ``corr_lateral_yaw``, the correlation coefficient of the lateral-velocity and yaw-rate errors
    over the epochs; and with ``cov`` (N, 6, 6, the claimed covariance of each epoch's rates):
    ``claimed_corr_lateral_yaw``, the mean over epochs of the same coefficient in ``cov``, and the
    NEES e^T cov^-1 e of each epoch's 6-dof error: its mean (6 if ``cov`` is right) and the fraction
    inside the chi-square 95 % band (0.95 if right). ``errors`` and ``index`` are the epochs used.
    """
    rates, ref_rates = np.asarray(rates, float), np.asarray(ref_rates, float)
    ok = np.all(np.isfinite(rates), axis=1) & np.all(np.isfinite(ref_rates), axis=1)
    if cov is not None:
        ok &= np.all(np.isfinite(cov), axis=(1, 2))
    e = rates[ok] - ref_rates[ok]
    n = len(e)
    out: dict = {"n": n, "index": np.flatnonzero(ok), "errors": e}
    for name, i in MOTION_QUANTITIES.items():
        std = float(np.std(e[:, i], ddof=1)) if n > 1 else float("nan")
        out[name] = {"mean": float(np.mean(e[:, i])) if n else float("nan"), "std": std, "sem": std / np.sqrt(n) if n else float("nan"),
                     "rms": float(np.sqrt(np.mean(e[:, i] ** 2))) if n else float("nan")}  # fmt: skip
    lat, yaw = MOTION_QUANTITIES["lateral_velocity"], MOTION_QUANTITIES["yaw_rate"]
    out["corr_lateral_yaw"] = float(np.corrcoef(e[:, lat], e[:, yaw])[0, 1]) if n > 2 else float("nan")
    if cov is not None:
        C = np.asarray(cov, float)[ok]
        for name, i in MOTION_QUANTITIES.items():
            out[name]["claimed_sigma"] = float(np.mean(np.sqrt(C[:, i, i]))) if n else float("nan")
        out["claimed_corr_lateral_yaw"] = float(np.mean(C[:, lat, yaw] / np.sqrt(C[:, lat, lat] * C[:, yaw, yaw]))) if n else float("nan")
        nees = np.einsum("ni,ni->n", e, np.linalg.solve(C, e[:, :, None])[:, :, 0])
        lo, hi = NEES_BAND_6DOF
        out["nees"] = nees
        out["nees_mean"] = float(nees.mean()) if n else float("nan")
        out["nees_in_band"] = float(np.mean((nees >= lo) & (nees <= hi))) if n else float("nan")
    return out
