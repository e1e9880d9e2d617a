"""What every dataloader offers: a rig, timestamps, streamed stereo frames and, optionally, a reference."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from stereovo.camera import StereoRig
from stereovo.clock import CLOCK_KINDS, frame_clock
from stereovo.datasets.gnss import GNSSFixes
from stereovo.errors import DatasetError, ImageError
from stereovo.reference import Reference, velocity_heading_offset
from stereovo.types import StereoFrame


def load_grey(path: Path, frame: int | None = None, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read an 8-bit grey image, or raise an ImageError naming the file and the frame.

    Images of more than 8 bits (16-bit PNG, 32-bit TIFF) are refused, naming the bit depth and the
    largest value: OpenCV would keep their top 8 bits, which turns 12-bit data in a 16-bit PNG into
    a near-black image, and guessing a scale per frame would make left and right (and successive
    frames) disagree in brightness. Convert such a drive to 8 bits first.
    """
    if not path.is_file():
        raise ImageError(path, frame, "file not found")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise ImageError(path, frame, "cannot be decoded (corrupt or not an image)")
    if img.dtype != np.uint8:
        bits = 8 * img.dtype.itemsize
        top = float(img.max())
        used = f", i.e. {int(top).bit_length()}-bit data" if img.dtype.kind == "u" else ""
        raise ImageError(path, frame, f"is a {bits}-bit image (largest value {top:g}{used}); stereovo reads 8-bit grey "
                                      f"images: convert the drive to 8 bits (scaled by 255 / the sensor's maximum)")  # fmt: skip
    if size is not None and size[0] and (img.shape[1], img.shape[0]) != tuple(size):
        raise ImageError(path, frame, f"size {img.shape[1]}x{img.shape[0]} differs from the calibration's {size[0]}x{size[1]}")
    return img


def list_pair(left_dir: Path, right_dir: Path, pattern: str = "*.png") -> tuple[list[Path], list[Path]]:
    """Left and right image lists, checked to hold the same frames."""
    for d in (left_dir, right_dir):
        if not d.is_dir():
            raise DatasetError(f"image folder {d} not found")
    left = sorted(left_dir.glob(pattern))
    right = sorted(right_dir.glob(pattern))
    if not left:
        raise DatasetError(f"no images ({pattern}) in {left_dir}")
    names_l = {p.name for p in left}
    names_r = {p.name for p in right}
    if names_l != names_r:
        only_l = sorted(names_l - names_r)
        only_r = sorted(names_r - names_l)
        detail = []
        if only_l:
            detail.append(f"{len(only_l)} missing from the right camera, first {right_dir / only_l[0]}")
        if only_r:
            detail.append(f"{len(only_r)} missing from the left camera, first {left_dir / only_r[0]}")
        raise DatasetError(
            f"left/right image counts differ ({len(left)} in {left_dir}, {len(right)} in {right_dir}): " + "; ".join(detail)
        )
    return left, right


def read_seconds(path: Path, count: int, kind: str = "timestamps", origin: np.datetime64 | None = None) -> np.ndarray:
    """Timestamps as seconds from the first (or from ``origin``, a KITTI raw date-time, for a file of
    them: another file's clock): KITTI raw date-time lines or plain floats (odometry times.txt)."""
    if not path.is_file():
        raise DatasetError(f"{kind} file {path} not found")
    lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    if not lines:
        raise DatasetError(f"{kind} file {path} is empty ({count} frames need {count} rows)")
    dated = " " in lines[0]  # KITTI raw: "2011-09-26 13:04:32.351950336"; odometry: seconds
    values = []
    for row, ln in enumerate(lines):
        try:
            values.append(np.datetime64(ln.replace(" ", "T"), "ns") if dated else float(ln))
        except ValueError as exc:
            raise DatasetError(f"{kind} file {path}: row {row} ({ln[:40]!r}) does not parse: {exc}") from exc
    if dated:
        t = np.array(values, dtype="datetime64[ns]")
        sec = (t - (t[0] if origin is None else origin)).astype(np.int64) * 1e-9
    else:
        sec = np.array(values) - values[0]
    if not np.all(np.isfinite(sec)):  # NaN passes the "increases" test below
        k = int(np.argmax(~np.isfinite(sec)))
        raise DatasetError(f"{kind} file {path}: row {k} ({lines[k][:40]!r}) is not a finite time")
    if len(sec) != count:
        raise DatasetError(f"{kind} file {path} has {len(sec)} rows for {count} frames")
    if np.any(np.diff(sec) <= 0):
        k = int(np.argmax(np.diff(sec) <= 0)) + 1
        raise DatasetError(f"{kind} file {path}: time does not increase at row {k}")
    return sec


def read_first_datetime(path: Path) -> np.datetime64 | None:
    """The first row of a KITTI raw timestamps file as a date-time (None for plain seconds)."""
    first = next((ln.strip() for ln in path.read_text().splitlines() if ln.strip()), "")
    return np.datetime64(first.replace(" ", "T"), "ns") if " " in first else None


def _cut(ref: Reference, first: int, end: int, origin: float) -> Reference:
    """Frames [first, end) of a reference, its ENU frame moved to the new first camera-0 pose, its
    sample times to the recorded clock's new ``origin``."""
    lat = None if ref.lateral_velocity is None else ref.lateral_velocity[first:end]
    at = None if ref.sample_times is None else ref.sample_times[first:end] - origin
    return Reference.from_T_ecef_cam0(ref.T_ecef_cam0[first:end], ref.source, lateral_velocity=lat, sample_times=at)


#: what a drive can be judged by (:meth:`StereoDataset.use_reference`)
REFERENCE_KINDS = ("poses", "rates", "rates-on-velocity")


class StereoDataset:
    """A sequence of rectified stereo pairs on disk, streamed frame by frame (nothing loads it whole)."""

    name: str = ""
    root: Path
    rig: StereoRig
    timestamps: np.ndarray  # s: the frame clock, each pair's exposure (stereovo.clock; use_clock switches it)
    recorded_timestamps: np.ndarray  # s: the times the drive recorded for its frames
    reference: Reference | None = None
    gnss: GNSSFixes | None = None  # a receiver's fixes (drive's gnss/ folder), never the reference
    oxts: np.ndarray | None = None  # a raw drive's OXTS packets (N, 30), one per frame, where it has them
    oxts_timestamps: np.ndarray | None = None  # s, on the recorded stamps' origin: each packet's own instant
    T_cam0_imu: np.ndarray | None = None  # the IMU -> camera 0 calibration, with the OXTS record
    oxts_rate_delay: float = 0.0  # s, how late the record's rates are (reference.OXTS_RATE_DELAY on KITTI's)
    _recorded_reference: Reference | None = None  # the reference as read, once use_reference switched it

    def __init__(self, root: Path, rig: StereoRig, left: list[Path], right: list[Path], timestamps: np.ndarray):
        self.root = root
        self.rig = rig
        self.left_paths = left
        self.right_paths = right
        self.recorded_timestamps = np.asarray(timestamps, dtype=float)
        self.use_clock("smoothed")

    def __len__(self) -> int:
        return len(self.left_paths)

    def __getitem__(self, i: int) -> StereoFrame:
        size = (self.rig.width, self.rig.height)
        lp, rp = self.left_paths[i], self.right_paths[i]
        return StereoFrame(i, float(self.timestamps[i]), load_grey(lp, i, size), load_grey(rp, i, size), lp, rp)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(len(self)):
            yield self[i]

    def limit(self, first: int = 0, count: int | None = None) -> StereoDataset:
        """The same dataset restricted to frames [first, first + count)."""
        end = len(self) if count is None else min(len(self), first + count)
        if not 0 <= first < end:
            raise DatasetError(f"frames {first}..{end} out of range for {len(self)} frames")
        sub = object.__new__(type(self))
        sub.__dict__.update(self.__dict__)
        sub.left_paths = self.left_paths[first:end]
        sub.right_paths = self.right_paths[first:end]
        sub.timestamps = self.timestamps[first:end] - self.timestamps[first]
        sub.recorded_timestamps = self.recorded_timestamps[first:end] - self.recorded_timestamps[first]
        origin = float(self.recorded_timestamps[first])
        if self.reference is not None:
            sub.reference = _cut(self.reference, first, end, origin)
        if self._recorded_reference is not None:  # switched by use_reference: cut both
            sub._recorded_reference = _cut(self._recorded_reference, first, end, origin)
        if self.gnss is not None:
            sub.gnss = self.gnss.limit(float(self.timestamps[first]), float(self.timestamps[end - 1]))
        if self.oxts is not None:
            sub.oxts = self.oxts[first:end]
        if self.oxts_timestamps is not None:
            sub.oxts_timestamps = self.oxts_timestamps[first:end] - origin
        return sub

    @property
    def reference_timestamps(self) -> np.ndarray:
        """s: the instants of the reference's poses (its ``sample_times``: a raw drive's OXTS packets, the
        rates reference's integration instants), else the frames' recorded times (an odometry sequence's
        poses are given at them): the reference's pose increments are rates over these intervals."""
        at = None if self.reference is None else self.reference.sample_times
        return self.recorded_timestamps if at is None else at

    def use_clock(self, kind: str) -> StereoDataset:
        """Time the frames by the exposure clock fitted to the recorded stamps (``"smoothed"``, the
        default: :func:`stereovo.clock.frame_clock`) or by the stamps as recorded (``"recorded"``)."""
        if kind not in CLOCK_KINDS:
            raise DatasetError(f"unknown clock {kind!r} (have {', '.join(CLOCK_KINDS)})")
        try:
            self.timestamps = frame_clock(self.recorded_timestamps) if kind == "smoothed" else self.recorded_timestamps
        except ValueError as exc:  # stamps no clock fits: name the drive, and the way out
            raise DatasetError(f"{self.root}: {exc} (--clock recorded takes the stamps as they are)") from exc
        return self

    def use_reference(self, kind: str) -> StereoDataset:
        """Judge by the drive's recorded poses (``"poses"``, the default: OXTS positions and attitude,
        or an odometry sequence's poses file) or, on a raw drive, by its OXTS record's own velocities
        and gyros dead-reckoned (``"rates"``, :meth:`Reference.from_oxts_rates`): the sounder one over
        an extract of 10-20 s whose positions wander (``results/kitti/reference_error.md``); or that,
        with its heading turned onto the record's own velocity (``"rates-on-velocity"``,
        :func:`stereovo.reference.velocity_heading_offset`: the record's heading error over the extract,
        1 degree on raw 0005, taken out)."""
        if kind not in REFERENCE_KINDS:
            raise DatasetError(f"unknown reference {kind!r} (have {', '.join(REFERENCE_KINDS)})")
        if self._recorded_reference is None:
            self._recorded_reference = self.reference
        recorded = self._recorded_reference
        if kind == "poses":
            self.reference = recorded
            return self
        if self.oxts is None or self.T_cam0_imu is None or recorded is None:
            raise DatasetError(f"{self.root}: the rates reference needs an OXTS record and the IMU calibration "
                               "(a KITTI raw drive); this drive has none")  # fmt: skip
        fit = velocity_heading_offset(self.oxts) if kind == "rates-on-velocity" else None
        if kind == "rates-on-velocity" and fit is None:
            raise DatasetError(f"{self.root}: fewer than 20 OXTS packets above 2 m/s with a lateral acceleration "
                               "below 1 m/s^2: too few to measure the record's heading against its velocity")  # fmt: skip
        turn = "" if fit is None else f", heading turned onto the record's velocity by {np.degrees(fit[0]):+.2f} deg"
        # on the recorded image stamps, as every table was scored (the packets' own instants, 2.9 ms RMS from
        # them, would move raw 0039's dead-reckoned positions by 4 cm RMS, 7 cm at most)
        rates = Reference.from_oxts_rates(self.oxts, self.recorded_timestamps, self.T_cam0_imu,
                                          f"{recorded.source} (rates dead-reckoned{turn})", self.oxts_rate_delay)
        self.reference = rates if fit is None else rates.turned(fit[0])
        return self


def stream(dataset: StereoDataset, prefetch: int = 4) -> Iterator[StereoFrame | ImageError]:
    """Frames in order, decoded ``prefetch`` ahead on a background thread (OpenCV releases the GIL
    while decoding, so decoding overlaps tracking). A frame that cannot be read comes as its
    ImageError instead, so the caller can flag that epoch and go on. Memory stays flat: at most
    ``prefetch`` frames are held.
    """
    if prefetch <= 0:
        for i in range(len(dataset)):
            try:
                yield dataset[i]
            except ImageError as exc:
                yield exc
        return
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=prefetch)
    stop = threading.Event()

    def put(item) -> None:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def work() -> None:
        for i in range(len(dataset)):
            if stop.is_set():
                return
            try:
                put(dataset[i])
            except ImageError as exc:
                put(exc)
        put(None)

    thread = threading.Thread(target=work, name="stereovo-prefetch", daemon=True)
    thread.start()
    try:
        while (item := q.get()) is not None:
            yield item
    finally:
        stop.set()
        thread.join(timeout=5)
