"""Writes a simulated drive in the KITTI raw layout, plus exact ground truth beside it.

``<out>/<date>/``: ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``.
``<out>/<date>/<date>_drive_<NNNN>_sync/``: ``image_00|image_01/data/NNNNNNNNNN.png`` and
``timestamps.txt``, ``oxts/data/NNNNNNNNNN.txt`` (30 fields), ``oxts/timestamps.txt``,
``oxts/dataformat.txt``, ``ground_truth/cam0_poses.txt`` (KITTI odometry pose format),
``ground_truth/vehicle.csv`` and ``sim_meta.json``. See ``sim/README.md``.

There is no laser scanner; ``calib_imu_to_velo`` is the identity, so the "velodyne" frame is the
IMU frame and ``calib_velo_to_cam`` holds the true IMU-to-camera-0 transform (mount errors
included). Every file is written to a temporary name and renamed, so an interrupted run leaves
only whole files.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from sim.rig import RigSpec

DATAFORMAT = """lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi
pitch: pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2
yaw:   heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
"""

VEHICLE_COLUMNS = (
    "frame", "t", "v_forward", "v_lateral", "v_up", "yaw_rate", "steer", "steer_left", "steer_right",
    "slip_angle", "x", "y", "z", "roll", "pitch", "yaw", "s", "cross_track", "v_ref", "segment",
)  # fmt: skip


def drive_dir(out: Path, date: str, drive: int) -> Path:
    return Path(out) / date / f"{date}_drive_{drive:04d}_sync"


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def atomic_write_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path}")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(values, dtype=float).ravel())


def write_calibration(date_dir: Path, rig: RigSpec, calib_time: str = "01-Jan-2030 12:00:00") -> None:
    """The three KITTI calibration files for a rectified pair with identical intrinsics."""
    w, h = rig.width, rig.height
    K = rig.K
    lines = [f"calib_time: {calib_time}", "corner_dist: 0.000000e+00"]
    for cam, T in (("00", np.zeros(3)), ("01", np.array([-rig.baseline, 0.0, 0.0]))):
        P = rig.P_rect_00 if cam == "00" else rig.P_rect_01
        lines += [
            f"S_{cam}: {_fmt([w, h])}",
            f"K_{cam}: {_fmt(K)}",
            f"D_{cam}: {_fmt(np.zeros(5))}",
            f"R_{cam}: {_fmt(np.eye(3))}",
            f"T_{cam}: {_fmt(T)}",
            f"S_rect_{cam}: {_fmt([w, h])}",
            f"R_rect_{cam}: {_fmt(np.eye(3))}",
            f"P_rect_{cam}: {_fmt(P)}",
        ]
    atomic_write_text(date_dir / "calib_cam_to_cam.txt", "\n".join(lines) + "\n")
    T = rig.T_cam0_imu  # velodyne frame = IMU frame, so velo -> cam0 is IMU -> cam0
    atomic_write_text(
        date_dir / "calib_velo_to_cam.txt",
        f"calib_time: {calib_time}\nR: {_fmt(T[:3, :3])}\nT: {_fmt(T[:3, 3])}\ndelta_f: 0 0\ndelta_c: 0 0\n",
    )
    atomic_write_text(date_dir / "calib_imu_to_velo.txt", f"calib_time: {calib_time}\nR: {_fmt(np.eye(3))}\nT: {_fmt(np.zeros(3))}\n")


def format_timestamps(start: np.datetime64, t: Sequence[float]) -> str:
    """KITTI date-time lines ``2030-01-01 12:00:00.100000000`` for offsets ``t`` (seconds)."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    stamps = start.astype("datetime64[ns]") + ns.astype("timedelta64[ns]")
    return "".join(str(s).replace("T", " ") + "\n" for s in stamps)


def frame_name(k: int, ext: str) -> str:
    return f"{k:010d}.{ext}"


class DriveWriter:
    """Files of one drive; images go through ``write_pair``, everything else through ``add``/``finish``."""

    def __init__(self, out: Path, date: str, drive: int, rig: RigSpec):
        self.date_dir = Path(out) / date
        self.dir = drive_dir(out, date, drive)
        self.rig = rig
        for sub in ("image_00/data", "image_01/data", "oxts/data", "ground_truth"):
            (self.dir / sub).mkdir(parents=True, exist_ok=True)
        write_calibration(self.date_dir, rig)
        atomic_write_text(self.dir / "oxts" / "dataformat.txt", DATAFORMAT)
        self.times: list[float] = []
        self.poses: list[np.ndarray] = []
        self.vehicle_rows: list[list] = []
        self._T0_inv: np.ndarray | None = None

    def image_paths(self, k: int) -> tuple[Path, Path]:
        return self.dir / "image_00" / "data" / frame_name(k, "png"), self.dir / "image_01" / "data" / frame_name(k, "png")

    def has_pair(self, k: int) -> bool:
        a, b = self.image_paths(k)
        return a.is_file() and b.is_file()

    def write_pair(self, k: int, left: np.ndarray, right: np.ndarray) -> None:
        a, b = self.image_paths(k)
        atomic_write_png(a, left)
        atomic_write_png(b, right)

    def add(self, k: int, t: float, packet_line: str, T_world_cam0: np.ndarray, vehicle_row: list) -> None:
        """Ground truth of frame ``k`` (frames must come in order from 0)."""
        if k != len(self.times):
            raise ValueError(f"frame {k} added out of order (expected {len(self.times)})")
        atomic_write_text(self.dir / "oxts" / "data" / frame_name(k, "txt"), packet_line + "\n")
        if self._T0_inv is None:
            self._T0_inv = np.linalg.inv(T_world_cam0)
        self.times.append(t)
        self.poses.append((self._T0_inv @ T_world_cam0)[:3, :4].copy())
        self.vehicle_rows.append(vehicle_row)

    def write_meta(self, meta: dict) -> None:
        atomic_write_text(self.dir / "sim_meta.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")

    def finish(self, start_time: np.datetime64, meta: dict, image_time_error: Callable[[int], float] | None = None) -> None:
        """Timestamps, poses, vehicle table and metadata for the frames added so far.
        ``image_time_error(k)``: seconds added to the images' time stamp of frame k (the realism
        profile's time-stamp jitter; the OXTS time stamps stay the true ones)."""
        stamps = format_timestamps(start_time, self.times)
        image_stamps = stamps
        if image_time_error is not None:
            image_stamps = format_timestamps(start_time, [t + image_time_error(k) for k, t in enumerate(self.times)])
        for sub, text in (("image_00", image_stamps), ("image_01", image_stamps), ("oxts", stamps)):
            atomic_write_text(self.dir / sub / "timestamps.txt", text)
        atomic_write_text(
            self.dir / "ground_truth" / "cam0_poses.txt", "".join(_fmt(P) + "\n" for P in self.poses)
        )
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        wr.writerow(VEHICLE_COLUMNS)
        for row in self.vehicle_rows:
            wr.writerow([f"{x:.9g}" if isinstance(x, float) else x for x in row])
        atomic_write_text(self.dir / "ground_truth" / "vehicle.csv", buf.getvalue())
        self.write_meta(meta)

    def truncate(self, n: int) -> None:
        """Keep the ground truth of frames 0..n-1 only (an interrupted run: frames without images)."""
        for k in range(n, len(self.times)):
            (self.dir / "oxts" / "data" / frame_name(k, "txt")).unlink(missing_ok=True)
        del self.times[n:], self.poses[n:], self.vehicle_rows[n:]

    def count_existing_pairs(self) -> int:
        """Frames 0..n-1 whose two images are already on disk (an earlier, interrupted run)."""
        n = 0
        while self.has_pair(n):
            n += 1
        return n
