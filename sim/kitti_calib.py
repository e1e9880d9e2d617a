"""KITTI's rectified stereo geometry from a calibration file of an extract, for digital twins.

Two layouts: a raw drive's ``calib_cam_to_cam.txt`` (``S_rect_00``, ``P_rect_00``, ``P_rect_01``)
and an odometry sequence's ``calib.txt`` (``P0``, ``P1``; no image size, which the scenario then
gives). The baseline is ``-P1[0, 3] / P1[0, 0]`` (KITTI: ``P_rect_01[0, 3] = -fx * b``). Written here
rather than taken from the estimator's reader, because the testbench never imports the estimator.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


class CalibrationError(ValueError):
    """A calibration file that does not hold a rectified pair; the message names the file and key."""


@dataclass(frozen=True)
class RectifiedGeometry:
    fx: float
    fy: float
    u0: float
    v0: float
    baseline: float
    size: tuple[int, int] | None  # (width, height); None in an odometry calib.txt


def _matrix(values: dict[str, str], key: str, path: Path, n: int) -> np.ndarray:
    try:
        a = np.array([float(x) for x in values[key].split()])
    except KeyError:
        raise CalibrationError(f"{path}: no {key}") from None
    except ValueError as exc:
        raise CalibrationError(f"{path}: {key} does not parse ({exc})") from exc
    if a.size != n:
        raise CalibrationError(f"{path}: {key} has {a.size} numbers, expected {n}")
    return a


def read_rectified_geometry(path: Path | str) -> RectifiedGeometry:
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"calibration file {path} not found")
    values = {}
    for line in path.read_text().splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            values[k.strip()] = v
    if "P_rect_00" in values:
        P0 = _matrix(values, "P_rect_00", path, 12).reshape(3, 4)
        P1 = _matrix(values, "P_rect_01", path, 12).reshape(3, 4)
        w, h = _matrix(values, "S_rect_00", path, 2)
        size = (int(round(w)), int(round(h)))
    else:
        P0 = _matrix(values, "P0", path, 12).reshape(3, 4)
        P1 = _matrix(values, "P1", path, 12).reshape(3, 4)
        size = None
    if not np.allclose(P0[:, :3], P1[:, :3]) or P0[0, 1] != 0.0:
        raise CalibrationError(f"{path}: the two rectified cameras differ in K (not a rectified pair)")
    baseline = -P1[0, 3] / P1[0, 0]
    if baseline <= 0:
        raise CalibrationError(f"{path}: baseline {baseline} from P1[0, 3] is not positive")
    return RectifiedGeometry(float(P0[0, 0]), float(P0[1, 1]), float(P0[0, 2]), float(P0[1, 2]), float(baseline), size)
