"""Pluggable dataloaders (one module per format) and layout detection."""

from __future__ import annotations

from pathlib import Path

from stereovo.datasets.base import StereoDataset
from stereovo.datasets.kitti_odometry import KittiOdometry, is_odometry_sequence
from stereovo.datasets.kitti_raw import KittiRaw, is_raw_drive
from stereovo.errors import DatasetError

#: name -> (detector, loader); add a format by adding a module and a line here.
DATALOADERS = {
    "kitti_raw": (is_raw_drive, KittiRaw),
    "kitti_odometry": (is_odometry_sequence, KittiOdometry),
}


def open_dataset(path: Path | str, kind: str | None = None) -> StereoDataset:
    """Open a drive folder, detecting its layout unless ``kind`` names one."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path} does not exist")
    if kind is not None:
        if kind not in DATALOADERS:
            raise DatasetError(f"unknown dataset kind {kind!r} (have {', '.join(DATALOADERS)})")
        return DATALOADERS[kind][1](path)
    for detect, loader in DATALOADERS.values():
        if detect(path):
            return loader(path)
    # a raw date folder holding exactly one drive, or an odometry root with one sequence
    candidates = [p for p in sorted(path.glob("*_sync")) if is_raw_drive(p)]
    candidates += [p for p in sorted(path.glob("sequences/*")) if is_odometry_sequence(p)]
    if len(candidates) == 1:
        return open_dataset(candidates[0])
    raise DatasetError(
        f"{path} is neither a KITTI raw drive (<date>/<date>_drive_NNNN_sync) nor a KITTI odometry sequence "
        f"(sequences/XX with image_0/, image_1/, calib.txt)"
        + (f"; it holds {len(candidates)} drives, name one" if candidates else "")
    )


__all__ = ["DATALOADERS", "KittiOdometry", "KittiRaw", "StereoDataset", "open_dataset"]
