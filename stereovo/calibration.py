"""Parsing of KITTI calibration files (``key: v1 v2 ...`` per line).

Written by hand rather than taken from pykitti's ``read_calib_file``: that one silently skips a
value that does not parse, so a corrupt calibration would surface much later as a KeyError or a
wrong rig. Here every failure names the file, the line and the key.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stereovo.errors import CalibrationError

# Keys whose values are not numbers (KITTI writes a date there).
_TEXT_KEYS = {"calib_time"}


def read_calib_file(path: Path | str) -> dict[str, np.ndarray]:
    """Read a KITTI calibration file into {key: 1-D float array}."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(path, "file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(path, f"cannot be read ({exc})") from exc
    out: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key:
            raise CalibrationError(path, f"line {lineno} is not 'key: values': {line[:60]!r}")
        if key in _TEXT_KEYS:
            continue
        try:
            out[key] = np.array([float(x) for x in value.split()], dtype=float)
        except ValueError as exc:
            raise CalibrationError(path, f"line {lineno}, key {key!r}: {exc}") from exc
    if not out:
        raise CalibrationError(path, "no calibration entries")
    return out


def require(calib: dict[str, np.ndarray], path: Path | str, key: str, size: int) -> np.ndarray:
    """Return ``calib[key]`` checked to hold ``size`` numbers, else a CalibrationError naming it."""
    if key not in calib:
        raise CalibrationError(path, f"key {key!r} missing (have: {', '.join(sorted(calib))})")
    value = calib[key]
    if value.size != size:
        raise CalibrationError(path, f"key {key!r} has {value.size} numbers, expected {size}")
    if not np.all(np.isfinite(value)):  # nan/inf parse as floats and pass every later comparison
        raise CalibrationError(path, f"key {key!r} holds a non-finite number (nan or inf): {' '.join(str(v) for v in value)}")
    return value


def read_rigid(path: Path | str) -> np.ndarray:
    """A KITTI ``R: ... T: ...`` file (calib_imu_to_velo, calib_velo_to_cam) as a 4x4 transform."""
    calib = read_calib_file(path)
    M = np.eye(4)
    M[:3, :3] = require(calib, path, "R", 9).reshape(3, 3)
    M[:3, 3] = require(calib, path, "T", 3)
    return M
