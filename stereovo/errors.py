"""Errors that name the file and the frame, so that bad input never ends in a bare traceback."""

from __future__ import annotations

from pathlib import Path


class StereoVOError(Exception):
    """Base class of every error this package raises on purpose."""


class DatasetError(StereoVOError):
    """A drive folder that cannot be read as a whole (layout, counts, timestamps, OXTS rows)."""


class CalibrationError(DatasetError):
    """A calibration file that is missing or does not parse."""

    def __init__(self, path: Path | str, why: str):
        self.path = Path(path)
        super().__init__(f"calibration file {self.path}: {why}")


class ImageError(StereoVOError):
    """One image that is missing, unreadable or of the wrong size."""

    def __init__(self, path: Path | str, frame: int | None, why: str):
        self.path = Path(path)
        self.frame = frame
        where = f"frame {frame}: " if frame is not None else ""
        super().__init__(f"{where}image {self.path}: {why}")
