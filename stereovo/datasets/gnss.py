"""A drive's GNSS stream: the fixes of a receiver, beside (never instead of) the reference.

Read from a drive's ``gnss/`` folder (``data.csv``: t, lat, lon, alt, sigma_e, sigma_n, sigma_u, fix;
``meta.json``: receiver and the outage windows; the simulator writes it, sim/gnss.py), or made from
the reference of a real drive with a receiver's noise added (:func:`from_reference`: KITTI raw has
no separate GNSS record, only the OXTS solution that is also the reference; the evaluation then
counts only the outages, where the filter had no GNSS).

Positions are those of the OXTS unit's origin (the IMU frame); the filter reaches them from camera
0 through the lever arm of the calibration (stereovo/gnss.py).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stereovo.errors import DatasetError
from stereovo.geodesy import lla_to_ecef

COLUMNS = ("t", "lat", "lon", "alt", "sigma_e", "sigma_n", "sigma_u", "fix")
#: The receivers :func:`from_reference` can imitate: (white, Gauss-Markov) per-axis sigmas in metres,
#: horizontal and up, and the Gauss-Markov correlation time (s). The same numbers as the simulator's
#: ``sim.gnss.RECEIVERS`` (tests/test_gnss.py checks that they agree; the estimator cannot import sim).
RECEIVER_NOISE: dict[str, tuple[float, float, float, float, float]] = {
    "rtk": (0.01, 0.015, 0.015, 0.025, 30.0),
    "dgps": (0.10, math.sqrt((0.4 / math.sqrt(2.0 * math.log(2.0))) ** 2 - 0.10**2), 0.15, 0.5, 30.0),
    "standard": (0.5, 1.7, 0.8, 3.0, 60.0),
}


@dataclass
class GNSSFixes:
    """Fixes in time order: t (s from the drive's first frame), ECEF position, reported ENU sigmas."""

    t: np.ndarray  # (M,)
    lla: np.ndarray  # (M, 3) degrees, degrees, metres
    sigma_enu: np.ndarray  # (M, 3) m, as the receiver reports them
    fix: list[str]
    outages: list[tuple[float, float]] = field(default_factory=list)  # s, the windows without GNSS
    source: str = ""
    receiver: str = ""

    def __len__(self) -> int:
        return len(self.t)

    @property
    def r_e(self) -> np.ndarray:
        """(M, 3) ECEF positions of the fixes."""
        return lla_to_ecef(self.lla[:, 0], self.lla[:, 1], self.lla[:, 2])

    def limit(self, t_first: float, t_last: float) -> GNSSFixes:
        """The fixes within [t_first, t_last], with times (and outages) from t_first."""
        keep = (self.t >= t_first - 1e-6) & (self.t <= t_last + 1e-6)
        outages = [(max(a, t_first) - t_first, min(b, t_last) - t_first) for a, b in self.outages if b > t_first and a < t_last]
        return replace(self, t=self.t[keep] - t_first, lla=self.lla[keep], sigma_enu=self.sigma_enu[keep],
                       fix=[f for f, k in zip(self.fix, keep) if k], outages=outages)  # fmt: skip

    def without(self, windows: list[tuple[float, float]]) -> GNSSFixes:
        """The fixes outside ``windows`` (s), which join the outages."""
        keep = np.ones(len(self.t), dtype=bool)
        for a, b in windows:
            keep &= ~((self.t >= a) & (self.t < b))
        return replace(self, t=self.t[keep], lla=self.lla[keep], sigma_enu=self.sigma_enu[keep],
                       fix=[f for f, k in zip(self.fix, keep) if k], outages=sorted(set(self.outages) | set(map(tuple, windows))))  # fmt: skip


def read_gnss_folder(folder: Path) -> GNSSFixes:
    """``gnss/data.csv`` (and ``meta.json`` if present), checked row by row, errors naming the row."""
    path = folder / "data.csv"
    if not path.is_file():
        raise DatasetError(f"GNSS folder {folder} has no data.csv")
    rows = list(csv.reader(io.StringIO(path.read_text())))
    if not rows or tuple(c.strip() for c in rows[0]) != COLUMNS:
        raise DatasetError(f"GNSS file {path}: the first row must be the header {','.join(COLUMNS)}")
    vals, fix = [], []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(COLUMNS):
            raise DatasetError(f"GNSS file {path}: row {i} has {len(r)} fields, expected {len(COLUMNS)}")
        try:
            v = [float(x) for x in r[:7]]
        except ValueError as exc:
            raise DatasetError(f"GNSS file {path}: row {i} does not parse ({exc})") from exc
        if not all(math.isfinite(x) for x in v) or min(v[4:7]) <= 0:
            raise DatasetError(f"GNSS file {path}: row {i} needs finite numbers and positive sigmas, got {r}")
        vals.append(v)
        fix.append(r[7].strip())
    a = np.array(vals, dtype=float).reshape(-1, 7)
    if len(a) > 1 and np.any(np.diff(a[:, 0]) <= 0):
        raise DatasetError(f"GNSS file {path}: time does not increase at row {int(np.argmax(np.diff(a[:, 0]) <= 0)) + 3}")
    meta = {}
    if (folder / "meta.json").is_file():
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise DatasetError(f"GNSS meta {folder / 'meta.json'} does not parse: {exc}") from exc
    outages = [(float(w[0]), float(w[1])) for w in meta.get("outages_s", [])]
    return GNSSFixes(a[:, 0], a[:, 1:4], a[:, 4:7], fix, outages, source=str(folder), receiver=str(meta.get("receiver", "")))


def from_reference(t_frames: np.ndarray, lla_imu: np.ndarray, receiver: str, outages: list[tuple[float, float]],
                   rate_hz: float = 1.0, seed: int = 0) -> GNSSFixes:
    """A receiver's fixes made from a reference track (the OXTS unit's lat/lon/alt per frame):
    white plus first-order Gauss-Markov noise of ``receiver`` (RECEIVER_NOISE), at the frames
    nearest each tick of ``rate_hz``, none inside ``outages`` (s from the first frame). The error
    process is drawn for every fix from the seed alone, then the outages are cut out."""
    if receiver not in RECEIVER_NOISE:
        raise DatasetError(f"[gnss] from_reference must be one of {sorted(RECEIVER_NOISE)} (or empty), got {receiver!r}")
    from pymap3d import enu2geodetic, geodetic2enu

    t_frames = np.asarray(t_frames, dtype=float)
    ticks = np.arange(0.0, t_frames[-1] + 1e-9, 1.0 / rate_hz)
    k = np.unique([int(np.argmin(np.abs(t_frames - x))) for x in ticks])
    t = t_frames[k]
    wh, gh, wu, gu, tau = RECEIVER_NOISE[receiver]
    rng = np.random.default_rng([int(seed), 17, sorted(RECEIVER_NOISE).index(receiver)])
    n = len(k)
    white = rng.standard_normal((n, 3)) * [wh, wh, wu]
    w = rng.standard_normal((n, 3))
    s_gm = np.array([gh, gh, gu])
    gm = np.empty((n, 3))
    gm[0] = w[0] * s_gm
    for i in range(1, n):  # first-order Gauss-Markov, exact for uneven steps (filterpy/scipy have no sampler)
        a = math.exp(-(t[i] - t[i - 1]) / tau)
        gm[i] = a * gm[i - 1] + math.sqrt(1.0 - a * a) * s_gm * w[i]
    lat0, lon0, alt0 = lla_imu[0]
    e, nn, u = geodetic2enu(lla_imu[k, 0], lla_imu[k, 1], lla_imu[k, 2], lat0, lon0, alt0)
    enu = np.stack([e, nn, u], axis=1) + white + gm
    lat, lon, alt = enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, alt0)
    keep = np.ones(n, dtype=bool)
    for a, b in outages:
        keep &= ~((t >= a) & (t < b))
    sig = np.array([math.hypot(wh, gh), math.hypot(wh, gh), math.hypot(wu, gu)])
    lla = np.stack([lat, lon, alt], axis=1)[keep]
    return GNSSFixes(t[keep], lla, np.tile(sig, (int(keep.sum()), 1)), [receiver] * int(keep.sum()),
                     [tuple(map(float, w)) for w in outages], source=f"the reference with {receiver} noise added (seed {seed})",
                     receiver=receiver)  # fmt: skip
