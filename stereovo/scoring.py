"""``stereovo eval``: score any camera-0 pose file against a drive's reference, as ``stereovo run`` scores its own.

A pose file (KITTI odometry format: 12 numbers a line, the 3x4 camera-0 pose row-major; or TUM:
``t x y z qx qy qz qw``) holds one pose per frame of the drive, in any world frame of its own:
KITTI's convention is the first camera's frame (first pose identity), as libviso2 and ORB-SLAM
write them. The poses are placed in the reference's local ENU frame through the reference's first
camera-0 pose, ``T_enu[k] = T_ref[0] @ inv(P[0]) @ P[k]``, exactly as the VO estimate of a run
starts from ``T_ref[0]``; for a first pose that is identity this is ``T_ref[0] @ P[k]``, and a TUM
file written by ``stereovo run`` (already in that ENU frame) comes back unchanged. The metrics, the
files and the figures are then those of a run (:func:`stereovo.report.write_run_report`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stereovo.errors import StereoVOError
from stereovo.evaluation import DriveMetrics
from stereovo.geometry import inv_T

#: Largest |R^T R - I| entry and |det R - 1| accepted as a rotation (KITTI files print 7-10 digits).
ROTATION_TOLERANCE = 1e-4
POSE_FORMATS = ("kitti", "tum")


class PoseFileError(StereoVOError):
    """A pose file that cannot be scored, naming the file and, where one is to blame, the line."""

    def __init__(self, path: Path | str, why: str, line: int | None = None):
        self.path, self.line = Path(path), line
        where = f" line {line}" if line is not None else ""
        super().__init__(f"pose file {self.path}{where}: {why}")


def _rotation_problem(R: np.ndarray) -> str | None:
    ortho = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if ortho > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        return f"not a rotation matrix (max |R^T R - I| = {ortho:.2g}, det {det:.6g})"
    return None


def read_pose_file(path: Path | str, fmt: str = "kitti") -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(N, 4, 4) poses, the TUM timestamps (None for KITTI files) and each pose's line number (from 1).

    Every line is checked: its count of numbers, that each is a finite number, and that its
    rotation is one (orthonormal to ROTATION_TOLERANCE, determinant +1; a TUM quaternion of unit
    norm to the same tolerance). TUM lines starting with ``#`` are comments.
    """
    path = Path(path)
    if fmt not in POSE_FORMATS:
        raise PoseFileError(path, f"unknown format {fmt!r} (have {', '.join(POSE_FORMATS)})")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PoseFileError(path, f"cannot be read: {exc}") from exc
    width = 12 if fmt == "kitti" else 8
    poses, times, numbers = [], [], []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or (fmt == "tum" and line.startswith("#")):
            continue
        fields = line.split()
        if len(fields) != width:
            raise PoseFileError(path, f"{len(fields)} numbers, a {fmt.upper()} pose has {width}", number)
        try:
            values = np.array([float(x) for x in fields])
        except ValueError:
            bad = next(x for x in fields if not _is_float(x))
            raise PoseFileError(path, f"{bad[:20]!r} is not a number", number) from None
        if not np.all(np.isfinite(values)):
            raise PoseFileError(path, f"{fields[int(np.argmax(~np.isfinite(values)))]!r} is not a finite number", number)
        T = np.eye(4)
        if fmt == "kitti":
            T[:3, :4] = values.reshape(3, 4)
            problem = _rotation_problem(T[:3, :3])
        else:
            q = values[4:]
            norm = float(np.linalg.norm(q))
            problem = None if abs(norm - 1.0) <= ROTATION_TOLERANCE else f"quaternion of norm {norm:.6g}, not a rotation"
            if problem is None:
                T[:3, :3] = Rotation.from_quat(q).as_matrix()  # scipy's order is x, y, z, w, as TUM's
                T[:3, 3] = values[1:4]
                times.append(values[0])
        if problem:
            raise PoseFileError(path, problem, number)
        poses.append(T)
        numbers.append(number)
    if not poses:
        raise PoseFileError(path, "holds no pose")
    return np.stack(poses), (np.array(times) if fmt == "tum" else None), np.array(numbers)


def _is_float(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def check_pose_count(path: Path | str, lines: np.ndarray, frames: int, reference: str) -> None:
    """One pose per reference frame (``lines``: each pose's line number), or a PoseFileError naming the line."""
    n = len(lines)
    if n < frames:
        raise PoseFileError(path, f"the file ends after {n} poses, but {reference} has {frames} frames (one pose a line)",
                            int(lines[-1]))  # fmt: skip
    if n > frames:
        raise PoseFileError(path, f"pose {frames + 1} of {n} is beyond the {frames} frames of {reference} (one pose a line)",
                            int(lines[frames]))  # fmt: skip


def place_in_reference(poses: np.ndarray, T_enu_ref: np.ndarray) -> np.ndarray:
    """Poses of any world frame as ``T_enu_cam0`` in the reference's ENU frame, anchored at its first pose."""
    poses, T_enu_ref = np.asarray(poses, float), np.asarray(T_enu_ref, float)
    return T_enu_ref[0] @ inv_T(poses[0]) @ poses


def eval_pose_file(poses_path: Path, drive: Path, out: Path | None = None, fmt: str = "kitti", first: int = 0,
                   frames: int | None = None, name: str = "estimate", extra: dict | None = None) -> dict[str, DriveMetrics]:
    """Score one pose file against a drive's reference; write a run's report into ``out`` if given.

    ``first``/``frames`` cut the drive as ``stereovo run --first/--frames`` does (the reference's
    ENU frame then starts at frame ``first``), so a run on part of a drive is scored on the same part.
    Returns ``{name: DriveMetrics}``.
    """
    from stereovo.datasets import open_dataset
    from stereovo.evaluation import drive_metrics
    from stereovo.report import check_out_folder, image_folders, replacing_folder, write_run_report

    ds = open_dataset(drive)
    if first or frames is not None:
        ds = ds.limit(first, frames)
    if ds.reference is None:
        raise StereoVOError(f"{drive}: no reference (OXTS or poses file) to evaluate against")
    if out is not None:
        check_out_folder(out, inside_forbidden=image_folders(ds), inputs=[poses_path])
    P, _, lines = read_pose_file(poses_path, fmt)
    what = f"{drive}" + (f" (frames {first}..{first + len(ds) - 1})" if first or frames is not None else "")
    check_pose_count(poses_path, lines, len(ds), what)
    T_ref = ds.reference.T_enu_cam0
    T_enu = place_in_reference(P, T_ref)
    if out is None:
        return {name: drive_metrics(T_enu, T_ref)}
    meta = {"command": "eval", "poses": str(Path(poses_path).resolve()), "pose_format": fmt, "drive": str(Path(drive).resolve()),
            "first_frame": first, "placement": "T_enu = T_ref[0] @ inv(P[0]) @ P (the reference's first camera-0 pose)"}  # fmt: skip
    meta.update(extra or {})
    try:  # into a folder beside OUT, renamed into place when every file is written
        with replacing_folder(out) as tmp:
            return write_run_report(tmp, Path(drive).name, ds.reference, {name: T_enu}, ds.timestamps, meta)
    except OSError as exc:
        raise StereoVOError(f"results not written, {out} left as it was: {exc}") from exc
