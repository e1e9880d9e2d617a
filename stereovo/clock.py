"""The frame clock: when each stereo pair was exposed, from the times a drive recorded for it.

KITTI's cameras are triggered together by the laser scanner, once per turn (10.3 Hz), but a raw
drive's ``image_00/timestamps.txt`` holds the instant the computer stamped each image on arrival:
its intervals scatter by 1.0 ms (standard deviation; 101-107 ms on raw 0039) with a lag-one
correlation of -0.36 (a late stamp lengthens one interval and shortens the next), while the images
themselves say the exposures came evenly. Divided by the recorded intervals, VO's forward speed
errs by -v / T per millisecond of an interval's deviation (-77 +- 4 mm/s per ms on raw 0039 at 8.5
m/s, -46 on 0005 at 4.5 m/s, where -v / T is -82 / -44: the translation per frame does not follow
the stamps), and its speed error's spread against OXTS's velocities is 98 mm/s; on the clock
below 58 mm/s (``python -m bench.frame_clock``, ``results/kitti/frame_clock.md``).

The exposure instants are estimated as each stamp's local straight line: a first-order
Savitzky-Golay fit (scipy) over :data:`CLOCK_WINDOW` frames, which keeps the scanner's slow changes
of rate and takes out the arrival jitter; each run of frames between two dropped frames (an
interval beyond :data:`GAP_FACTOR` of the median) on its own. A clock the fit leaves within
:data:`EXACT_CLOCK` of the recorded one (a simulated drive's even instants; the testbench's replays
expose on one straight line, sim/replay.py) is returned as recorded, bit for bit. An odometry
sequence's times.txt, even to 0.08 ms, moves by up to 0.5 ms (sequence 00).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

#: frames of each stamp's local line (2 s at 10 Hz): chosen on raw 0039 (speed error spread 97.8 ->
#: 57.5 mm/s; 11 / 41 / 81 frames: 58.0 / 59.0 / 59.3, one straight line through all 59.4), checked
#: on raw 0005 (79.1 -> 66.0; 11 / 41 / 81: 66.2 / 66.4 / 66.2)
CLOCK_WINDOW = 21
#: an interval beyond this many median intervals is a dropped frame: the clock is fitted on each side
GAP_FACTOR = 1.5
#: s: a fitted clock this close to the recorded one everywhere leaves the recorded one as it is
EXACT_CLOCK = 1e-6
#: what a dataset's frame times can be (:meth:`stereovo.datasets.base.StereoDataset.use_clock`)
CLOCK_KINDS = ("smoothed", "recorded")


def frame_clock(recorded: np.ndarray, window: int = CLOCK_WINDOW) -> np.ndarray:
    """The exposure instants (N,) of frames stamped at ``recorded`` (N,) seconds, increasing.

    Each run between dropped frames gets its own local-line fit (``window`` frames, fewer where the
    run is shorter; runs of one or two frames are kept as recorded). Starts where ``recorded`` does."""
    t = np.asarray(recorded, dtype=float)
    if window < 3 or window % 2 == 0:
        raise ValueError(f"clock window {window} must be an odd number of frames, at least 3")
    if len(t) < 3:
        return t
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise ValueError(f"recorded frame times do not increase at frame {int(np.argmax(dt <= 0)) + 1}")
    cuts = np.flatnonzero(dt > GAP_FACTOR * np.median(dt)) + 1
    out = np.concatenate([_local_line(run, window) for run in np.split(t, cuts)])
    if np.max(np.abs(out - t)) < EXACT_CLOCK:
        return t
    out = out - out[0] + t[0]
    if not np.all(np.diff(out) > 0):  # jitter beyond half an interval: the stamps say nothing of the exposures
        raise ValueError("the recorded frame times scatter by more than their own interval; no frame clock fits them")
    return out


def _local_line(t: np.ndarray, window: int) -> np.ndarray:
    """Each time replaced by the value at its frame of the straight line fitted to its ``window``
    neighbours (the ends: the first and last window's line)."""
    n = len(t)
    w = min(window, n if n % 2 else n - 1)
    if w < 3:
        return t.copy()
    return savgol_filter(t, w, 1, mode="interp")


def clock_jitter(recorded: np.ndarray, clock: np.ndarray) -> dict[str, float]:
    """How far the recorded stamps sit from the clock (s): standard deviation and largest magnitude
    of the stamps' offsets, and of the intervals' (what each epoch's rates would carry)."""
    off = np.asarray(recorded, float) - np.asarray(clock, float)
    d = np.diff(off)
    return {"offset_std": float(off.std()), "offset_max": float(np.abs(off).max()),
            "interval_std": float(d.std()) if len(d) else 0.0, "interval_max": float(np.abs(d).max()) if len(d) else 0.0}  # fmt: skip
