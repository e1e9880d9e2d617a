"""KITTI odometry layout: ``sequences/XX/image_0|image_1``, ``calib.txt``, ``times.txt``, ``poses/XX.txt``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stereovo.calibration import read_calib_file, require
from stereovo.camera import StereoRig
from stereovo.datasets.base import StereoDataset, list_pair, load_grey, read_seconds
from stereovo.errors import DatasetError
from stereovo.io import read_kitti_poses
from stereovo.reference import Reference


def is_odometry_sequence(path: Path) -> bool:
    """A sequence folder holds ``image_0/``; its calib.txt is checked (and a missing one named) on opening."""
    return (path / "image_0").is_dir()


def frame_numbers(images: list[Path]) -> np.ndarray:
    """The frame number of each image from its name (``000050.png`` is frame 50), checked to increase."""
    numbers = []
    for p in images:
        if not p.stem.isdigit():
            raise DatasetError(f"image {p}: the name is not a frame number (KITTI odometry: 000000.png, 000001.png, ...)")
        numbers.append(int(p.stem))
    numbers = np.array(numbers, dtype=int)
    if np.any(np.diff(numbers) <= 0):
        k = int(np.argmax(np.diff(numbers) <= 0)) + 1
        raise DatasetError(f"image {images[k]} is frame {numbers[k]} but follows frame {numbers[k - 1]}: names of unequal width?")
    return numbers


class KittiOdometry(StereoDataset):
    name = "kitti_odometry"

    def __init__(self, seq_dir: Path | str):
        seq_dir = Path(seq_dir)
        if not is_odometry_sequence(seq_dir):
            raise DatasetError(f"{seq_dir} is not a KITTI odometry sequence (needs image_0/ and calib.txt)")
        calib_path = seq_dir / "calib.txt"
        calib = read_calib_file(calib_path)
        left, right = list_pair(seq_dir / "image_0", seq_dir / "image_1")
        h, w = load_grey(left[0], 0).shape
        rig = StereoRig.from_projections(
            require(calib, calib_path, "P0", 12), require(calib, calib_path, "P1", 12), (w, h), calib_path
        )
        super().__init__(seq_dir, rig, left, right, read_seconds(seq_dir / "times.txt", len(left), "times"))
        self.sequence = seq_dir.name
        pose_file = seq_dir.parent.parent / "poses" / f"{seq_dir.name}.txt"
        if pose_file.is_file():
            # row N of the pose file is frame N: matched by the images' names, so that a frame missing
            # from the image folders does not shift the reference from the gap on
            poses = read_kitti_poses(pose_file)
            frames = frame_numbers(left)
            if len(poses) <= frames[-1]:
                raise DatasetError(f"pose file {pose_file} has {len(poses)} rows for {len(left)} frames "
                                   f"(the last image, {left[-1]}, is frame {frames[-1]})")  # fmt: skip
            self.reference = Reference.from_camera_poses(poses[frames], source=str(pose_file))
