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


#: the parts of an estimate's error that :func:`error_part` keeps
ERROR_PARTS = ("rotation", "translation")


def error_part(T_est: np.ndarray, T_ref: np.ndarray, part: str) -> np.ndarray:
    """The estimate with only one part of its per-epoch error: started on the reference's first pose,
    each step ``D_k = T_(k-1)^-1 T_k`` made of the estimate's rotation and the reference's translation
    (``part="rotation"``: the trajectory error its attitude errors alone cause, a correct body-frame
    step turned the wrong way) or the reference's rotation and the estimate's translation
    (``"translation"``: its speed and lateral-velocity errors alone, the step's length and direction
    in the camera frame). The two add up to the whole error to first order.
    """
    T_est, T_ref = np.asarray(T_est, float), np.asarray(T_ref, float)
    check_trajectories(T_est, T_ref)
    if part not in ERROR_PARTS:
        raise ValueError(f"unknown error part {part!r} ({' or '.join(ERROR_PARTS)})")
    steps = {name: [inv_T(T[k - 1]) @ T[k] for k in range(1, len(T))] for name, T in (("est", T_est), ("ref", T_ref))}
    rot, trans = (steps["est"], steps["ref"]) if part == "rotation" else (steps["ref"], steps["est"])
    out = [T_ref[0]]
    for R_step, t_step in zip(rot, trans):
        step = R_step.copy()
        step[:3, 3] = t_step[:3, 3]
        out.append(out[-1] @ step)
    return np.stack(out)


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
