"""KITTI raw layout: ``<root>/<date>/<date>_drive_<NNNN>_sync`` with grey cameras 0/1 and OXTS.

Simulated drives from ``sim/`` are written in this layout, so this one reader serves both.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stereovo.calibration import read_calib_file, read_rigid, require
from stereovo.camera import StereoRig
from stereovo.datasets.base import StereoDataset, list_pair, read_first_datetime, read_seconds
from stereovo.datasets.gnss import read_gnss_folder
from stereovo.errors import CalibrationError, DatasetError
from stereovo.reference import OXTS_RATE_DELAY, Reference, oxts_packet_files, read_oxts_folder


def is_raw_drive(path: Path) -> bool:
    """A drive folder holds ``image_00/``; its calibration is checked (and a missing one named) on opening."""
    return (path / "image_00").is_dir()


def read_T_cam0_imu(calib_dir: Path) -> np.ndarray:
    """Rectified camera 0 from the IMU: R_rect_00 * T_cam0_velo * T_velo_imu (KITTI raw devkit).

    KITTI prints its rotations to 7 digits, so their product is orthonormal only to ~1e-7; it is
    projected onto the nearest rotation (scipy) so that inverses by transpose stay exact downstream.
    """
    cam_path = calib_dir / "calib_cam_to_cam.txt"
    R_rect = np.eye(4)
    R_rect[:3, :3] = require(read_calib_file(cam_path), cam_path, "R_rect_00", 9).reshape(3, 3)
    T = R_rect @ read_rigid(calib_dir / "calib_velo_to_cam.txt") @ read_rigid(calib_dir / "calib_imu_to_velo.txt")
    det = np.linalg.det(T[:3, :3])
    if not np.isfinite(det) or abs(det - 1.0) > 1e-3:
        raise CalibrationError(calib_dir, f"R_rect_00 * R_cam0_velo * R_velo_imu is not a rotation (det {det:.4f})")
    T[:3, :3] = Rotation.from_matrix(T[:3, :3]).as_matrix()
    return T


def read_rig(calib_dir: Path) -> StereoRig:
    cam_path = calib_dir / "calib_cam_to_cam.txt"
    calib = read_calib_file(cam_path)
    size = require(calib, cam_path, "S_rect_00", 2)
    return StereoRig.from_projections(
        require(calib, cam_path, "P_rect_00", 12),
        require(calib, cam_path, "P_rect_01", 12),
        (int(round(size[0])), int(round(size[1]))),
        cam_path,
    )


def check_oxts_names(packet_files: list[Path], left: list[Path]) -> None:
    """OXTS packet N must be image N by name too (a gap in one folder would shift the reference)."""
    for i, (f, img) in enumerate(zip(packet_files, left)):
        if f.stem != img.stem:
            raise DatasetError(f"OXTS rows do not match the frames: frame {i} is image {img} but OXTS packet {f}")


class IncompleteDriveWarning(UserWarning):
    """A simulated drive whose ``stereovo simulate`` was stopped before its last frame."""


def check_simulated_drive_complete(drive_dir: Path) -> None:
    """Warn where a simulated drive (``sim_meta.json`` beside its images) was not written to its end:
    a stopped ``stereovo simulate`` leaves a consistent but shorter drive, which a run may still use."""
    meta_path = drive_dir / "sim_meta.json"
    if not meta_path.is_file():
        return
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{meta_path} does not parse: {exc}") from exc
    if isinstance(meta, dict) and meta.get("complete") is False:
        warnings.warn(
            f"{drive_dir} is an incomplete simulated drive ({meta_path}: complete = false, "
            f"{meta.get('frames', '?')} frames written); the same `stereovo simulate` command finishes it "
            "(it resumes where it stopped)",
            IncompleteDriveWarning, stacklevel=3,
        )


class KittiRaw(StereoDataset):
    name = "kitti_raw"

    def __init__(self, drive_dir: Path | str):
        drive_dir = Path(drive_dir)
        if not is_raw_drive(drive_dir):
            raise DatasetError(
                f"{drive_dir} is not a KITTI raw drive (needs image_00/ and ../calib_cam_to_cam.txt)"
            )
        check_simulated_drive_complete(drive_dir)
        calib_dir = drive_dir.parent
        rig = read_rig(calib_dir)
        left, right = list_pair(drive_dir / "image_00" / "data", drive_dir / "image_01" / "data")
        t = read_seconds(drive_dir / "image_00" / "timestamps.txt", len(left))
        # the frames timed by the clock through their stamps (stereovo.clock): a real drive's stamps are
        # its images' arrival; the testbench's are its exposures, even (kept as they are) or, with the
        # kitti profile, jittered as KITTI's
        super().__init__(drive_dir, rig, left, right, t)
        simulated = (drive_dir / "sim_meta.json").is_file()
        self.drive = drive_dir.name
        oxts_dir = drive_dir / "oxts"
        if (oxts_dir / "data").is_dir():
            packets = read_oxts_folder(oxts_dir)
            if len(packets) != len(left):
                raise DatasetError(
                    f"OXTS rows do not match the frames: {len(packets)} packets in {oxts_dir / 'data'} for {len(left)} images"
                )
            check_oxts_names(oxts_packet_files(oxts_dir), left)
            self.oxts = packets
            stamps = oxts_dir / "timestamps.txt"
            sampled = None  # the packets' own instants (a sync drive's packet is the nearest of a 100 Hz record to its image)
            if stamps.is_file():
                sampled = read_seconds(stamps, len(left), "OXTS timestamps",
                                       read_first_datetime(drive_dir / "image_00" / "timestamps.txt"))
            self.oxts_timestamps = self.recorded_timestamps if sampled is None else sampled
            # a real record's rates lag its poses; the testbench writes each packet's instant
            self.oxts_rate_delay = 0.0 if simulated else OXTS_RATE_DELAY
            self.T_cam0_imu = read_T_cam0_imu(calib_dir)
            self.reference = Reference.from_oxts(packets, self.T_cam0_imu, source=str(oxts_dir), sample_times=sampled)
        if (drive_dir / "gnss").is_dir():  # a simulated receiver's stream (sim/gnss.py), not the reference
            self.gnss = read_gnss_folder(drive_dir / "gnss")
