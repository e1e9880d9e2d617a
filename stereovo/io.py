"""Trajectories, motion streams and metrics on disk, and the one atomic writer every result goes through.

- poses: KITTI odometry files (12 numbers a line, the 3x4 pose row-major) and TUM files
  (``t x y z qx qy qz qw``), written (:func:`write_kitti_poses`, :func:`write_tum_poses`) and read,
  strictly with the line to blame (:func:`read_pose_file`, ``stereovo eval``) or as a dataset's
  ground truth (:func:`read_kitti_poses`);
- motions: the front end's whole output as a compressed .npz (:func:`save_motions`, :func:`load_motions`);
- ``metrics.json`` of a run (:func:`write_metrics_json`, :func:`read_metrics_json`) and any JSON of
  results (:func:`json_text`, numpy and dataclasses converted, NaN refused);
- :func:`write_atomic` and its forms for text (:func:`write_text_atomic`) and copies
  (:func:`copy_atomic`): a temporary file beside the target renamed over it, so no reader ever sees
  a half-written file; :func:`replacing_folder` does the same for a whole results folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from stereovo.errors import DatasetError, StereoVOError
from stereovo.evaluation import DriveMetrics
from stereovo.types import Motion, MotionStatus

# --- the atomic writers ----------------------------------------------------------------------------


def write_atomic(path: Path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it over ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was. The file gets
    the permissions a plain ``open`` would give it (mkstemp's 0600 would survive the rename).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """``text`` into ``path`` through :func:`write_atomic` (never half written)."""
    return write_atomic(path, lambda tmp: tmp.write_text(text))


def copy_atomic(src: Path, dest: Path) -> Path:
    """A copy of ``src`` at ``dest`` through :func:`write_atomic`."""
    return write_atomic(dest, lambda tmp: shutil.copyfile(src, tmp))


@contextmanager
def replacing_folder(out: Path) -> Iterator[Path]:
    """A new hidden folder beside ``out`` to write the results into; it replaces ``out`` (an earlier
    run's folder included) only when the block ends normally. On any exception, Ctrl-C included, it
    is deleted and ``out`` is left exactly as it was (or absent), so no metrics.json ever stands
    beside missing, truncated or older files. (A SIGKILL can leave the hidden ``.NAME.partial-*``.)"""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(3)}"
    tmp = out.with_name(f".{out.name}.partial-{tag}")
    tmp.mkdir()
    try:
        yield tmp
        old = out.with_name(f".{out.name}.old-{tag}") if out.exists() else None
        if old is not None:
            os.rename(out, old)
        try:
            os.rename(tmp, out)
        except BaseException:
            if old is not None:
                os.rename(old, out)
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --- JSON ------------------------------------------------------------------------------------------


def json_default(obj: Any) -> Any:
    """``json.dumps``' ``default``: dataclasses (their ``to_dict`` where they have one), numpy arrays
    and scalars, paths."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return obj.to_dict() if hasattr(obj, "to_dict") else dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def json_text(data: Any) -> str:
    """The JSON text of results: indented, converted by :func:`json_default`, NaN refused, one final newline."""
    return json.dumps(data, indent=2, default=json_default, allow_nan=False) + "\n"


def write_metrics_json(path: Path, metrics: dict[str, DriveMetrics], meta: dict[str, Any]) -> Path:
    """``{"meta": meta, <estimator>: DriveMetrics.to_dict(), ...}`` as JSON (NaN never written)."""
    data: dict[str, Any] = {"meta": meta}
    data.update({name: m.to_dict() for name, m in metrics.items()})
    return write_text_atomic(Path(path), json_text(data))


def read_metrics_json(path: Path) -> tuple[dict[str, DriveMetrics], dict[str, Any]]:
    """The estimators' metrics and the metadata of a run's ``metrics.json``."""
    try:
        data = json.loads(Path(path).read_text())
        meta = data.pop("meta", {})
        return {name: DriveMetrics.from_dict(d) for name, d in data.items()}, meta
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        raise StereoVOError(f"{path}: not a readable metrics.json of a run ({exc})") from exc


# --- poses -----------------------------------------------------------------------------------------

#: Largest |R^T R - I| entry and |det R - 1| accepted as a rotation (KITTI files print 7-10 digits).
ROTATION_TOLERANCE = 1e-4
POSE_FORMATS = ("kitti", "tum")


def write_kitti_poses(path: Path, T: np.ndarray) -> Path:
    """KITTI odometry pose file: the top 3x4 of each pose, row-major, 12 numbers a row."""
    T = np.asarray(T, dtype=float)
    np.savetxt(path, T[:, :3, :4].reshape(len(T), 12), fmt="%.9e")
    return Path(path)


def write_tum_poses(path: Path, timestamps: np.ndarray, T: np.ndarray) -> Path:
    """TUM trajectory file: ``t x y z qx qy qz qw`` a row (scipy's quaternion order is x, y, z, w)."""
    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    rows = np.column_stack([np.asarray(timestamps, float), T[:, :3, 3], q])
    header = "timestamp tx ty tz qx qy qz qw"
    np.savetxt(path, rows, fmt=["%.6f"] + ["%.9f"] * 7, header=header)
    return Path(path)


def read_kitti_poses(path: Path) -> np.ndarray:
    """A dataset's KITTI pose file (12 numbers a row, 3x4 row-major) as (N, 4, 4); DatasetError if it does not parse."""
    try:
        if not path.read_text().strip():
            raise DatasetError(f"pose file {path} is empty")
        rows = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"pose file {path} does not parse: {exc}") from exc
    if rows.shape[1] != 12:
        raise DatasetError(f"pose file {path} has {rows.shape[1]} columns, expected 12")
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        raise DatasetError(f"pose file {path}: row {int(np.argmax(bad))} holds a non-finite number (nan or inf)")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :4] = rows.reshape(-1, 3, 4)
    return T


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


def _is_float(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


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


# --- motion streams --------------------------------------------------------------------------------


def save_motions(path: Path, motions: list[Motion]) -> None:
    """The motion stream as a compressed .npz (the front end's whole output)."""
    n = len(motions)
    R = np.full((n, 6, 6), np.nan)
    for i, m in enumerate(motions):
        if m.R_pnp is not None:
            R[i] = m.R_pnp
    np.savez_compressed(
        path,
        index=np.array([m.index for m in motions]), t=np.array([m.t for m in motions]), dt=np.array([m.dt for m in motions]),
        angles=np.array([m.angles for m in motions]), T=np.array([m.T for m in motions]), R_pnp=R,
        inliers=np.array([m.inliers for m in motions]), tracks=np.array([m.tracks for m in motions]),
        residual_rms=np.array([m.residual_rms for m in motions]),
        status=np.array([m.status.value for m in motions]), message=np.array([m.message for m in motions]),
        disparity_offset=np.array([m.disparity_offset for m in motions]),
    )  # fmt: skip


def load_motions(path: Path) -> list[Motion]:
    """The motion stream :func:`save_motions` wrote; a StereoVOError naming the file if it cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as npz:  # each npz[key] reads and inflates its array again: once
            z = {key: npz[key] for key in npz.files}
        offset = z["disparity_offset"] if "disparity_offset" in z else np.zeros(len(z["index"]))  # older files
        return [
            Motion(int(z["index"][i]), float(z["t"][i]), float(z["dt"][i]), z["angles"][i].copy(), z["T"][i].copy(),
                   None if np.isnan(z["R_pnp"][i]).any() else z["R_pnp"][i].copy(), int(z["inliers"][i]),
                   int(z["tracks"][i]), float(z["residual_rms"][i]), MotionStatus(str(z["status"][i])), str(z["message"][i]),
                   float(offset[i]))
            for i in range(len(z["index"]))
        ]  # fmt: skip
    except (OSError, KeyError, ValueError) as exc:
        raise StereoVOError(f"motion file {path} cannot be read: {exc}") from exc
