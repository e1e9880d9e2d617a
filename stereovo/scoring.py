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
from stereovo.errors import StereoVOError
from stereovo.evaluation import DriveMetrics
from stereovo.geometry import inv_T
from stereovo.io import PoseFileError, read_pose_file, replacing_folder
from stereovo.reference import extrapolated_start_note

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


def referenced_drive(drive: Path, first: int = 0, frames: int | None = None, reference_from: str = "poses",
                     purpose: str = "evaluate against"):
    """The dataset of ``drive``, cut as ``stereovo run --first/--frames`` does, judged by ``reference_from``
    (:meth:`StereoDataset.use_reference`); a drive without a reference is a clear error naming ``purpose``."""
    from stereovo.datasets import open_dataset

    ds = open_dataset(drive)
    if first or frames is not None:
        ds = ds.limit(first, frames)
    if ds.reference is None:
        raise StereoVOError(f"{drive}: no reference (OXTS or poses file) to {purpose}")
    return ds.use_reference(reference_from)


def eval_pose_file(poses_path: Path, drive: Path, out: Path | None = None, fmt: str = "kitti", first: int = 0,
                   frames: int | None = None, name: str = "estimate", extra: dict | None = None,
                   reference_from: str = "poses") -> dict[str, DriveMetrics]:
    """Score one pose file against a drive's reference; write a run's report into ``out`` if given.

    ``first``/``frames`` cut the drive as ``stereovo run --first/--frames`` does (the reference's
    ENU frame then starts at frame ``first``), so a run on part of a drive is scored on the same part.
    ``reference_from``: "poses" or "rates" (:meth:`StereoDataset.use_reference`). Returns ``{name: DriveMetrics}``.
    """
    from stereovo.evaluation import drive_metrics
    from stereovo.report import check_out_folder, image_folders, write_run_report

    ds = referenced_drive(drive, first, frames, reference_from)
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
            "first_frame": first, "placement": "T_enu = T_ref[0] @ inv(P[0]) @ P (the reference's first camera-0 pose)",
            "reference_note": extrapolated_start_note(T_ref, ds.reference_timestamps)}  # fmt: skip
    meta.update(extra or {})
    try:  # into a folder beside OUT, renamed into place when every file is written
        with replacing_folder(out) as tmp:
            return write_run_report(tmp, Path(drive).name, ds.reference, {name: T_enu}, ds.timestamps, meta)
    except OSError as exc:
        raise StereoVOError(f"results not written, {out} left as it was: {exc}") from exc
