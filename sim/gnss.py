"""Simulated GNSS receivers: a noisy position stream written beside the OXTS truth, never in its place.

A drive's ``gnss/`` folder holds what a receiver on the car would have reported::

    gnss/timestamps.txt   KITTI date-time lines, one per fix (the same clock as image_00/timestamps.txt)
    gnss/data.csv         t, lat, lon, alt, sigma_e, sigma_n, sigma_u, fix
                          (t: seconds from the drive's first frame; WGS84 degrees and metres of the
                          OXTS unit's origin, i.e. the IMU frame the reference describes, plus the
                          receiver's error; sigma_*: the accuracy the receiver REPORTS, m, east/north/up;
                          fix: rtk | dgps | single)
    gnss/meta.json        receiver, rate, seed, the outage and degraded windows (seconds), and a note
                          that this is a simulated measurement, not the reference (that is oxts/)

The receiver's error is the sum of white noise, a first-order Gauss-Markov process (the slowly
wandering error of satellite geometry and atmosphere; ``x_k+1 = a x_k + sqrt(1 - a^2) sigma w``,
``a = exp(-dt / tau)``) and, for the standard receiver and in degraded stretches, multipath jumps
(Poisson arrivals, a constant horizontal offset for a few seconds) that the receiver does NOT
report in its sigmas. The whole error process is drawn for every fix of the drive from the seed
alone, then the outages are cut out of it: the same seed gives the same errors wherever GNSS is
available, whatever the outages.

Outages (total loss: no fix) and degraded stretches (an urban canyon: sigmas scaled, fixes
dropped at random, multipath more frequent) are time windows or stretches of the route (metres
along it, converted to times with the driven distance of ``ground_truth/vehicle.csv``).

:func:`add_gnss` writes the stream into an existing drive from its OXTS packets (``simulate``
calls it after the last frame; a benchmark can add a stream to a copy of a cached drive without
rendering again). Numbers of the receivers: :data:`RECEIVERS`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pymap3d

#: CEP (50 % circle) of a circular 2-D Gaussian is 1.1774 sigma (sqrt(2 ln 2)).
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))


@dataclass(frozen=True)
class ReceiverModel:
    """One receiver's error budget (per axis, metres) and what it reports."""

    name: str
    fix: str  # the fix type it reports
    white_h: float  # white noise, east and north (each)
    white_u: float
    gm_h: float  # steady-state sigma of the Gauss-Markov error, east and north (each)
    gm_u: float
    tau: float  # s, correlation time of the Gauss-Markov error
    multipath_rate: float = 0.0  # jumps per second in open sky
    multipath_m: tuple[float, float] = (5.0, 20.0)  # horizontal size of a jump, uniform in this range
    multipath_s: tuple[float, float] = (2.0, 8.0)  # duration of a jump, uniform in this range

    @property
    def sigma_h(self) -> float:
        """The per-axis horizontal sigma the receiver reports (white and Gauss-Markov together)."""
        return math.hypot(self.white_h, self.gm_h)

    @property
    def sigma_u(self) -> float:
        return math.hypot(self.white_u, self.gm_u)


#: RTK: ~2 cm; DGPS: the KITTI car's OXTS RT3003 in its DGPS mode, 0.4 m CEP (sigma 0.34 m per
#: axis); standard: a single-frequency receiver, 2-3 m (2.5 m 2-D RMS) with a one-minute
#: Gauss-Markov error and a multipath jump about every five minutes of open sky.
RECEIVERS: dict[str, ReceiverModel] = {
    "rtk": ReceiverModel("rtk", "rtk", white_h=0.01, white_u=0.015, gm_h=0.015, gm_u=0.025, tau=30.0),
    "dgps": ReceiverModel("dgps", "dgps", white_h=0.10, white_u=0.15, gm_h=math.sqrt((0.4 / CEP_PER_SIGMA) ** 2 - 0.10**2),
                          gm_u=0.5, tau=30.0),  # fmt: skip
    "standard": ReceiverModel("standard", "single", white_h=0.5, white_u=0.8, gm_h=1.7, gm_u=3.0, tau=60.0,
                              multipath_rate=1.0 / 300.0),  # fmt: skip
}


@dataclass(frozen=True)
class GNSSSpec:
    """A scenario's ``[gnss]`` table (sim/README.md, scenarios/README.md)."""

    receiver: str = "dgps"
    rate_hz: float = 1.0
    seed: int | None = None  # default: the scenario's seed
    outages: tuple[tuple[float, float], ...] = ()  # s from the first frame, no fix at all
    outage_stretches: tuple[tuple[float, float], ...] = ()  # m along the route
    degraded: tuple[tuple[float, float], ...] = ()  # s, an urban canyon
    degraded_stretches: tuple[tuple[float, float], ...] = ()  # m
    degraded_sigma_scale: float = 4.0  # noise (and the reported sigmas) times this
    degraded_availability: float = 0.6  # fraction of the fixes that come
    degraded_multipath_rate: float = 1.0 / 20.0  # jumps per second in the canyon


GNSS_KEYS = {f for f in GNSSSpec.__dataclass_fields__}


def parse_gnss_table(t: Any, err: Callable[[str], Exception]) -> GNSSSpec:
    """Check a ``[gnss]`` table; ``err(message)`` makes the caller's error (it names the file)."""
    if not isinstance(t, dict):
        raise err("[gnss] must be a table")
    unknown = set(t) - GNSS_KEYS
    if unknown:
        raise err(f"[gnss] has unknown keys {sorted(unknown)} (allowed: {sorted(GNSS_KEYS)})")

    def num(key: str, lo: float, hi: float, default: float) -> float:
        v = t.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise err(f"[gnss] {key} must be a number in [{lo}, {hi}], got {v!r}")
        return float(v)

    def windows(key: str) -> tuple[tuple[float, float], ...]:
        v = t.get(key, [])
        out = []
        if not isinstance(v, list):
            raise err(f"[gnss] {key} must be a list of [start, end] pairs")
        for i, w in enumerate(v):
            ok = isinstance(w, list) and len(w) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in w)
            if not ok or not 0 <= w[0] < w[1]:
                raise err(f"[gnss] {key}[{i}] = {w!r} must be [start, end] with 0 <= start < end")
            out.append((float(w[0]), float(w[1])))
        return tuple(sorted(out))

    receiver = t.get("receiver", GNSSSpec.receiver)
    if receiver not in RECEIVERS:
        raise err(f"[gnss] receiver must be one of {sorted(RECEIVERS)}, got {receiver!r}")
    seed = t.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise err(f"[gnss] seed must be a whole number >= 0, got {seed!r}")
    d = GNSSSpec()
    return GNSSSpec(
        receiver=receiver, rate_hz=num("rate_hz", 0.1, 100.0, d.rate_hz), seed=seed,
        outages=windows("outages"), outage_stretches=windows("outage_stretches"),
        degraded=windows("degraded"), degraded_stretches=windows("degraded_stretches"),
        degraded_sigma_scale=num("degraded_sigma_scale", 1.0, 50.0, d.degraded_sigma_scale),
        degraded_availability=num("degraded_availability", 0.0, 1.0, d.degraded_availability),
        degraded_multipath_rate=num("degraded_multipath_rate", 0.0, 10.0, d.degraded_multipath_rate),
    )  # fmt: skip


# ---- the error process -----------------------------------------------------------------------
def fix_frames(t_frames: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the frames that carry a fix: the frame nearest each tick of ``rate_hz`` (a fix
    at a frame's own time, so the filter applies it at that epoch without interpolating)."""
    t_frames = np.asarray(t_frames, dtype=float)
    ticks = np.arange(0.0, t_frames[-1] + 1e-9, 1.0 / rate_hz)
    idx = np.clip(np.searchsorted(t_frames, ticks), 1, len(t_frames) - 1)
    nearer_left = np.abs(t_frames[idx - 1] - ticks) <= np.abs(t_frames[idx] - ticks)
    idx = np.where(nearer_left, idx - 1, idx)
    return np.unique(idx) if len(t_frames) > 1 else np.array([0])


def in_windows(x: np.ndarray, windows) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    mask = np.zeros(len(x), dtype=bool)
    for a, b in windows:
        mask |= (x >= a) & (x < b)
    return mask


def stretches_to_times(stretches, s_frames: np.ndarray, t_frames: np.ndarray) -> list[tuple[float, float]]:
    """Route stretches (m along the route) as time windows, with the driven distance per frame."""
    out = []
    for a, b in stretches:
        inside = (s_frames >= a) & (s_frames < b)
        if inside.any():
            k = np.flatnonzero(inside)
            t_end = float(t_frames[k[-1] + 1]) if k[-1] + 1 < len(t_frames) else float(t_frames[k[-1]]) + 1e-6
            out.append((float(t_frames[k[0]]), t_end))
    return out


@dataclass
class GNSSStream:
    """Fixes of one receiver: times, true and measured ENU positions, reported sigmas, fix types."""

    t: np.ndarray  # (M,) s
    enu_true: np.ndarray  # (M, 3)
    enu: np.ndarray  # (M, 3) measured
    sigma: np.ndarray  # (M, 3) reported, east/north/up
    fix: list[str]
    multipath: np.ndarray  # (M,) bool, a multipath jump in this fix (not reported by the receiver)
    outages: list[tuple[float, float]] = field(default_factory=list)
    degraded: list[tuple[float, float]] = field(default_factory=list)


def simulate_receiver(t: np.ndarray, enu_true: np.ndarray, model: ReceiverModel, seed: int, degraded_mask: np.ndarray,
                      outage_mask: np.ndarray, spec: GNSSSpec = GNSSSpec()) -> GNSSStream:
    """The receiver's fixes at times ``t`` (s) of the true positions ``enu_true``; fixes inside an
    outage are left out, fixes in a degraded stretch are noisier, some dropped, multipath likelier."""
    t = np.asarray(t, dtype=float)
    n = len(t)
    rng = np.random.default_rng([int(seed), 17, sorted(RECEIVERS).index(model.name)])
    white = rng.standard_normal((n, 3)) * [model.white_h, model.white_h, model.white_u]
    w_gm = rng.standard_normal((n, 3))
    gm = np.empty((n, 3))
    s_gm = np.array([model.gm_h, model.gm_h, model.gm_u])
    gm[0] = w_gm[0] * s_gm
    for k in range(1, n):  # first-order Gauss-Markov, exact discretisation for uneven steps
        a = math.exp(-(t[k] - t[k - 1]) / model.tau)
        gm[k] = a * gm[k - 1] + math.sqrt(1.0 - a * a) * s_gm * w_gm[k]
    scale = np.where(degraded_mask, spec.degraded_sigma_scale, 1.0)[:, None]
    err = (white + gm) * scale
    # multipath: Poisson arrivals over the drive (rate by stretch), each a constant offset for a while
    mp_offset = np.zeros((n, 3))
    multipath = np.zeros(n, dtype=bool)
    u_arrival = rng.uniform(size=n)
    jump = rng.uniform(size=(n, 4))
    busy_until = -np.inf
    for k in range(1, n):
        rate = spec.degraded_multipath_rate if degraded_mask[k] else model.multipath_rate
        if t[k] >= busy_until and rate > 0 and u_arrival[k] < 1.0 - math.exp(-rate * (t[k] - t[k - 1])):
            size = model.multipath_m[0] + jump[k, 0] * (model.multipath_m[1] - model.multipath_m[0])
            ang = 2 * math.pi * jump[k, 1]
            dur = model.multipath_s[0] + jump[k, 2] * (model.multipath_s[1] - model.multipath_s[0])
            off = np.array([size * math.cos(ang), size * math.sin(ang), 0.5 * size * (2 * jump[k, 3] - 1)])
            busy_until = t[k] + dur
            sel = (t >= t[k]) & (t < busy_until)
            mp_offset[sel] = off
            multipath[sel] = True
    reported = np.array([model.sigma_h, model.sigma_h, model.sigma_u])[None, :] * scale
    keep = ~outage_mask & ~(degraded_mask & (rng.uniform(size=n) >= spec.degraded_availability))
    fix = [model.fix] * n
    return GNSSStream(t[keep], enu_true[keep], (enu_true + err + mp_offset)[keep], np.broadcast_to(reported, (n, 3))[keep].copy(),
                      [f for f, k in zip(fix, keep) if k], multipath[keep])  # fmt: skip


# ---- a drive's files -------------------------------------------------------------------------
def _read_drive_truth(drive: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Frame times (s), OXTS lat/lon/alt (N, 3), driven distance s (m; None-free: 0 where unknown)
    and the raw timestamp lines of image_00."""
    stamps = [ln.strip() for ln in (drive / "image_00" / "timestamps.txt").read_text().splitlines() if ln.strip()]
    tt = np.array([np.datetime64(s.replace(" ", "T"), "ns") for s in stamps])
    t = (tt - tt[0]).astype(np.int64) * 1e-9
    files = sorted((drive / "oxts" / "data").glob("*.txt"))
    if len(files) != len(t):
        raise ValueError(f"{drive}: {len(files)} OXTS packets for {len(t)} frames")
    lla = np.array([[float(x) for x in f.read_text().split()[:3]] for f in files])
    s = np.zeros(len(t))
    vcsv = drive / "ground_truth" / "vehicle.csv"
    if vcsv.is_file():
        rows = list(csv.DictReader(io.StringIO(vcsv.read_text())))
        if len(rows) == len(t):
            s = np.array([float(r["s"]) for r in rows])
    if not vcsv.is_file() or not s.any():  # a real drive: the distance along the OXTS track
        e, nn, _ = pymap3d.geodetic2enu(lla[:, 0], lla[:, 1], lla[:, 2], *lla[0])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(e), np.diff(nn)))])
    return t, lla, s, stamps


def make_stream(drive: Path, spec: GNSSSpec, seed: int) -> GNSSStream:
    """The receiver's fixes for a drive on disk (from its OXTS packets and frame times)."""
    t_frames, lla, s_frames, _ = _read_drive_truth(drive)
    k = fix_frames(t_frames, spec.rate_hz)
    lat0, lon0, alt0 = lla[0]
    enu = np.stack(pymap3d.geodetic2enu(lla[k, 0], lla[k, 1], lla[k, 2], lat0, lon0, alt0), axis=1)
    outages = sorted(list(spec.outages) + stretches_to_times(spec.outage_stretches, s_frames, t_frames))
    degraded = sorted(list(spec.degraded) + stretches_to_times(spec.degraded_stretches, s_frames, t_frames))
    tk = t_frames[k]
    st = simulate_receiver(tk, enu, RECEIVERS[spec.receiver], seed, in_windows(tk, degraded), in_windows(tk, outages), spec)
    st.outages, st.degraded = outages, degraded
    return st


def _format_stamps(first_line: str, t: np.ndarray) -> str:
    t0 = np.datetime64(first_line.replace(" ", "T"), "ns")
    stamps = t0 + np.round(np.asarray(t) * 1e9).astype(np.int64).astype("timedelta64[ns]")
    return "".join(str(x).replace("T", " ") + "\n" for x in stamps)


def add_gnss(drive: Path | str, spec: GNSSSpec, seed: int, origin: str = "scenario") -> Path:
    """Write ``drive/gnss/`` (replacing an earlier stream whole) and return that folder."""
    drive = Path(drive)
    _, lla, _, stamps = _read_drive_truth(drive)
    st = make_stream(drive, spec, seed)
    lat0, lon0, alt0 = lla[0]
    lat, lon, alt = pymap3d.enu2geodetic(st.enu[:, 0], st.enu[:, 1], st.enu[:, 2], lat0, lon0, alt0)
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(["t", "lat", "lon", "alt", "sigma_e", "sigma_n", "sigma_u", "fix"])
    for i in range(len(st.t)):
        wr.writerow([f"{st.t[i]:.9f}", f"{lat[i]:.12f}", f"{lon[i]:.12f}", f"{alt[i]:.6f}",
                     *(f"{x:.6f}" for x in st.sigma[i]), st.fix[i]])  # fmt: skip
    model = RECEIVERS[spec.receiver]
    meta = {
        "what": "a SIMULATED GNSS receiver's fixes (noisy measurements); the reference (truth) is oxts/, not this",
        "position_of": "the OXTS unit's origin (the IMU frame of oxts/ and calib_imu_to_velo.txt)",
        "origin": origin, "receiver": spec.receiver, "model": asdict(model), "spec": asdict(spec), "seed": int(seed),
        "rate_hz": spec.rate_hz, "fixes": len(st.t), "multipath_fixes": int(st.multipath.sum()),
        "outages_s": [list(w) for w in st.outages], "degraded_s": [list(w) for w in st.degraded],
        "columns": "t (s from the first frame), lat, lon (deg), alt (m), sigma_e, sigma_n, sigma_u (m, reported), fix",
    }  # fmt: skip
    tmp = drive / ".gnss.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    (tmp / "data.csv").write_text(buf.getvalue())
    (tmp / "timestamps.txt").write_text(_format_stamps(stamps[0], st.t))
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    out = drive / "gnss"
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def remove_scenario_gnss(drive: Path) -> None:
    """Drop a stream an earlier version of the scenario wrote (its [gnss] table is gone)."""
    meta = drive / "gnss" / "meta.json"
    if meta.is_file():
        try:
            origin = json.loads(meta.read_text()).get("origin")
        except (OSError, ValueError):
            return
        if origin == "scenario":
            shutil.rmtree(drive / "gnss", ignore_errors=True)


def gnss_copy(drive: Path | str, out_root: Path | str, spec: GNSSSpec, seed: int) -> Path:
    """A copy of ``drive`` under ``out_root`` (same <date>/<drive> layout) with its own GNSS stream:
    the images, OXTS and ground truth are symbolic links to the original (nothing is rendered or
    copied but the calibration), ``gnss/`` is written anew. For benchmarks on cached drives."""
    drive = Path(drive).resolve()
    dest = Path(out_root) / drive.parent.name / drive.name
    dest.mkdir(parents=True, exist_ok=True)
    for f in drive.parent.glob("calib_*.txt"):
        shutil.copy2(f, dest.parent / f.name)
    for item in drive.iterdir():
        if item.name in ("gnss", ".gnss.tmp"):
            continue
        link = dest / item.name
        if link.is_symlink() or link.exists():
            if link.is_symlink() and link.resolve() == item.resolve():
                continue
            raise FileExistsError(f"{link} exists and is not a link to {item}")
        link.symlink_to(item)
    add_gnss(dest, spec, seed, origin="copy")
    return dest
