"""Replay scenarios: the car drives the path and the timing of a real KITTI drive, read from its
OXTS folder, and the world is generated around that path.

The OXTS positions (WGS84) become east/north in the local tangent plane at the drive's first
packet (so the simulated drive sits where the real one was, and its georeference is the real
one); samples taken while the car stands are left out of the path, which is smoothed along its
length and resampled. The timing reference is each packet's position along that path at its own
time stamp, so the simulated car passes the same places at the same times, stops included, and
the frames are taken on the real drive's exposure clock (:func:`exposure_clock`, a local line
through its stamps; the same count as the real drive).
Sharp turns of the real path get cross streets, as junction turns of scripted routes do.

A second source: an odometry sequence's camera-0 poses (KITTI pose format, in the frame of the first
camera: x right, y down, z forward) and its ``times.txt``. The camera path is turned into the
rear-axle path (the lever arm taken off along the path's heading), laid out heading east (or the
scenario's ``start_heading_deg``) at the scenario's georeference, and the speed is the path's own
derivative (the pose file has no velocities).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymap3d
from scipy.ndimage import gaussian_filter1d

from sim.profile import TimingProfile
from sim.route import DS, LABELS, Route, Strip

N_FIELDS = 30


class ReplayError(ValueError):
    """An OXTS folder that cannot be replayed; the message names the file and the frame."""


def read_oxts(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 30) packets from ``folder/data/*.txt`` and their times (s from the first) from
    ``folder/timestamps.txt``. Written here rather than taken from the estimator's reader, because
    the testbench never imports the estimator."""
    folder = Path(folder)
    files = sorted((folder / "data").glob("*.txt"))
    if not files:
        raise ReplayError(f"no OXTS packets in {folder / 'data'}")
    packets = np.empty((len(files), N_FIELDS))
    for k, f in enumerate(files):
        try:
            vals = [float(x) for x in f.read_text().split()]
        except (OSError, ValueError) as exc:
            raise ReplayError(f"OXTS packet {f} (frame {k}) does not parse: {exc}") from exc
        if len(vals) != N_FIELDS:
            raise ReplayError(f"OXTS packet {f} (frame {k}) has {len(vals)} fields, expected {N_FIELDS}")
        packets[k] = vals
    ts = folder / "timestamps.txt"
    if ts.is_file():
        lines = [ln.strip() for ln in ts.read_text().splitlines() if ln.strip()]
        if len(lines) != len(files):
            raise ReplayError(f"{ts} has {len(lines)} time stamps for {len(files)} packets")
        try:
            t = np.array([np.datetime64(ln.replace(" ", "T"), "ns") for ln in lines])
        except ValueError as exc:
            raise ReplayError(f"{ts} does not parse: {exc}") from exc
        sec = (t - t[0]).astype("timedelta64[ns]").astype(np.int64) * 1e-9
    else:
        sec = np.arange(len(files)) * 0.1
    if np.any(np.diff(sec) <= 0):
        k = int(np.argmax(np.diff(sec) <= 0)) + 1
        raise ReplayError(f"{ts}: time does not increase at frame {k}")
    return packets, sec


def read_pose_record(poses: Path, times: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 4) camera-0 poses and their times (s from the first) of an odometry sequence."""
    for f in (poses, times):
        if not f.is_file():
            raise ReplayError(f"{f} not found")
    try:
        P = np.loadtxt(poses, ndmin=2)
        t = np.loadtxt(times, ndmin=1)
    except ValueError as exc:
        raise ReplayError(f"{poses} or {times} does not parse: {exc}") from exc
    if P.shape[1] != 12:
        raise ReplayError(f"{poses}: {P.shape[1]} numbers a row, expected 12 (a 3x4 pose)")
    if len(t) < len(P):
        raise ReplayError(f"{times} has {len(t)} time stamps for {len(P)} poses in {poses}")
    t = t[: len(P)] - t[0]
    if np.any(np.diff(t) <= 0):
        raise ReplayError(f"{times}: time does not increase at frame {int(np.argmax(np.diff(t) <= 0)) + 1}")
    return P.reshape(-1, 3, 4), t


def pose_record_track(P: np.ndarray, t: np.ndarray, lever_arm, heading0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rear-axle (east, north) positions, altitude and speed (m/s) along a camera-0 pose record."""
    c = P[:, :, 3]  # camera-0 positions in the first camera's frame (x right, y down, z forward)
    fwd, left, up = c[:, 2], -c[:, 0], -c[:, 1]
    d = np.gradient(np.c_[fwd, left], axis=0)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    moving = np.hypot(*d.T) > 1e-3
    if moving.any():  # standing: keep the heading of the nearest moving sample
        idx = np.flatnonzero(moving)
        yaw = np.interp(np.arange(len(yaw)), idx, yaw[idx])
    ax, ay = float(lever_arm[0]), float(lever_arm[1])
    x = fwd - ax * np.cos(yaw) + ay * np.sin(yaw)
    y = left - ax * np.sin(yaw) - ay * np.cos(yaw)
    ch, sh = math.cos(heading0), math.sin(heading0)
    xy = np.c_[ch * x - sh * y, sh * x + ch * y]
    speed = np.hypot(*np.gradient(xy, t, axis=0).T)
    return xy, up, speed


def replay_path(xy: np.ndarray, moving: np.ndarray, smooth: float) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed path (samples every DS) through the positions where the car moved; returns
    (path_xy, raw arc length of every packet along the raw path)."""
    step = np.hypot(*np.diff(xy, axis=0).T)
    step[~(moving[1:] | moving[:-1])] = 0.0  # standing: GNSS jitter is not distance
    s_raw = np.r_[0.0, np.cumsum(step)]
    keep = np.r_[True, step > 1e-3]
    s_k, xy_k = s_raw[keep], xy[keep]
    n = max(2, math.ceil(s_k[-1] / DS) + 1)
    s = np.linspace(0.0, s_k[-1], n)
    path = np.c_[np.interp(s, s_k, xy_k[:, 0]), np.interp(s, s_k, xy_k[:, 1])]
    if smooth > 0:
        path = gaussian_filter1d(path, sigma=smooth / DS, axis=0, mode="nearest")
    return path, s_raw


def _junction_stubs(xy: np.ndarray, heading: np.ndarray, kappa: np.ndarray, lane_offset: float, hw: float) -> list[Strip]:
    """Cross streets at sharp turns (over 50 degrees within a stretch of curvature above 1/40 m)."""
    out = []
    sharp = np.abs(kappa) > 1 / 40.0
    idx = np.flatnonzero(sharp)
    if idx.size == 0:
        return out
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 8) + 1)
    for run in runs:
        i0, i1 = max(0, run[0] - 4), min(len(xy) - 1, run[-1] + 4)
        turn = heading[i1] - heading[i0]
        if abs(turn) < math.radians(50) or abs(turn) > math.radians(130):
            continue
        d_in = np.array([math.cos(heading[i0]), math.sin(heading[i0])])
        d_out = np.array([math.cos(heading[i1]), math.sin(heading[i1])])
        a_in = xy[i0] + lane_offset * np.array([-d_in[1], d_in[0]])
        a_out = xy[i1] + lane_offset * np.array([-d_out[1], d_out[0]])
        A = np.c_[d_in, -d_out]
        if abs(np.linalg.det(A)) < 1e-6:
            continue
        corner = a_in + np.linalg.solve(A, a_out - a_in)[0] * d_in
        for d in (d_in, -d_out):
            pts = corner[None, :] + np.linspace(0.0, 35.0, 18)[:, None] * d[None, :]
            out.append(Strip(np.c_[pts, np.zeros(len(pts))], hw))
    return out


def _project_in_order(path: np.ndarray, xy: np.ndarray, back: int = 8, ahead: int = 400) -> np.ndarray:
    """Index of the path sample nearest each position, searched just ahead of the previous one
    (a drive that comes back past its own start must not jump there)."""
    out = np.empty(len(xy), dtype=int)
    j = int(np.argmin(np.sum((path[:ahead] - xy[0]) ** 2, axis=1)))
    for k, p in enumerate(xy):
        lo, hi = max(0, j - back), min(len(path), j + ahead)
        j = max(j, lo + int(np.argmin(np.sum((path[lo:hi] - p) ** 2, axis=1))))
        out[k] = j
    return out


def _window(sc, r: dict, n: int, where: Path) -> tuple[int, int]:
    first = r["first"]
    count = r["count"] or (n - first)
    if first + count > n or count < 2:
        raise ReplayError(f"scenario {sc.source}: packets {first}..{first + count} out of range for {n} in {where}")
    return first, count


def build_replay(sc, seed: int):
    """Route, timing, frame times and georeference of a replay scenario."""
    r = sc.route
    if "poses" in r:
        P, times = read_pose_record(Path(sc.kitti_root) / r["poses"], Path(sc.kitti_root) / r["times"])
        first, count = _window(sc, r, len(P), Path(sc.kitti_root) / r["poses"])
        P, times = P[first : first + count], times[first : first + count] - times[first]
        xy, u, speed = pose_record_track(P, times, sc.camera.lever_arm, math.radians(sc.start_heading_deg))
        xy, u = xy - xy[0], u - u[0]
        georef = sc.georef
    else:
        folder = Path(sc.kitti_root) / r["oxts"]
        if not folder.is_dir():
            raise ReplayError(f"scenario {sc.source}: OXTS folder {folder} not found (KITTI root {sc.kitti_root})")
        packets, times = read_oxts(folder)
        first, count = _window(sc, r, len(packets), folder)
        packets, times = packets[first : first + count], times[first : first + count] - times[first]
        lat, lon, alt = packets[:, 0], packets[:, 1], packets[:, 2]
        georef = (float(lat[0]), float(lon[0]), float(alt[0]))
        e, n, u = pymap3d.geodetic2enu(lat, lon, alt, *georef)
        xy = np.c_[e, n]
        speed = np.hypot(packets[:, 8], packets[:, 9])
    path, _ = replay_path(xy, speed > 0.15, r["smooth"])
    # run-out: the road (and the reference) go on straight beyond the end
    d_end = path[-1] - path[-2]
    d_end /= max(np.linalg.norm(d_end), 1e-9)
    ext = path[-1] + np.arange(1, int(80 / DS) + 1)[:, None] * DS * d_end
    full = np.vstack([path, ext])
    seg = np.hypot(*np.diff(full, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    d = np.gradient(full, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = gaussian_filter1d(np.gradient(heading) / np.maximum(np.gradient(s), 1e-6), sigma=2.0 / DS)
    heading = (heading + math.pi) % (2 * math.pi) - math.pi
    if r["elevation"]:
        z_raw = np.interp(s, np.linspace(0, s[len(path) - 1], len(u)), gaussian_filter1d(u, 30.0))
        z = gaussian_filter1d(z_raw, sigma=20.0 / DS, mode="nearest")
    else:
        z = np.zeros(len(s))
    label = np.where(np.abs(kappa) > 1 / 60.0, LABELS.index("turn"), LABELS.index("straight")).astype(np.int8)
    route = Route(s, full, heading, kappa, z, label, float(s[len(path) - 1]))
    lo, hw = r["lane_offset"], 0.5 * r["road_width"]
    left = np.c_[-np.sin(heading), np.cos(heading)]
    axis = full + lo * left
    lead = axis[0] - np.linspace(60.0, 0.0, 31)[:, None] * np.array([math.cos(heading[0]), math.sin(heading[0])])
    route.strips = [Strip(np.c_[lead, np.full(len(lead), z[0])], hw), Strip(np.c_[axis[::4], z[::4]], hw)]
    route.strips += _junction_stubs(full[: len(path)], np.unwrap(heading[: len(path)]), kappa[: len(path)], lo, hw)
    # timing: every packet's position projected onto the smoothed path, at its own time
    # (real_time = false: the packets are taken as evenly spaced at the scenario's rate)
    sampled = times.astype(float) if r["real_time"] else np.arange(count) / sc.rate_hz
    # the frames are exposed on the cameras' even clock, not at the record's stamps (a sync drive's
    # packets are the 100 Hz record's nearest to each image's arrival stamp: 2.9 ms RMS off the exposure)
    frame_times = exposure_clock(sampled) if r["real_time"] else sampled
    s_pos = s[_project_in_order(path, xy)]
    # OXTS positions jump now and then (2011_09_30_drive_0028 has a 2 m jump at packet 1006) while its
    # velocities stay smooth: integrate the speed and pull it to the positions only slowly
    # (complementary filter, 15 s), so a jump becomes a gentle drift instead of a 30 m/s spike
    s_vel = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(sampled))]
    dt = float(np.median(np.diff(sampled)))
    pull = gaussian_filter1d(s_pos - s_vel, sigma=15.0 / dt, mode="nearest")
    s_ref = np.maximum.accumulate(np.clip(s_vel + pull, 0.0, None))
    v_ref = np.clip(speed + np.gradient(pull, sampled), 0.0, None)
    # the profile's knots on the frames' clock, its values interpolated from the packets' instants (with
    # knots at the packets instead, a twin's travel between frames against its speeds was the same, one-off;
    # the 42 mm/s kink there came from the physics step, fixed in sim/controller.py run_physics)
    timing = TimingProfile(frame_times, np.interp(frame_times, sampled, s_ref), np.interp(frame_times, sampled, v_ref))
    return route, timing, frame_times, georef


def exposure_clock(stamps: np.ndarray) -> np.ndarray:
    """The even exposure instants behind a real record's stamps: one straight line through them over
    the frame numbers (a dropped frame, an interval of two, counted). KITTI's cameras are triggered
    once per turn of the laser scanner, and the images themselves say their exposures came evenly
    (``results/kitti/frame_clock.md``: on raw 0039 VO's speed error spread is 59.3 mm/s on this line,
    57.4 on a 21-frame local line, 97.8 on the stamps). A line, not the estimator's local line
    (``stereovo.clock``), so that a drive written with these instants as its stamps gives that fit
    nothing to change (a local line fitted twice moves such a clock by up to 0.8 ms). Starts at the
    first stamp."""
    t = np.asarray(stamps, dtype=float)
    if len(t) < 2:
        return t.copy()
    d = np.diff(t)
    k = np.r_[0, np.cumsum(np.maximum(np.rint(d / np.median(d)), 1))]
    period, start = np.polyfit(k, t, 1)
    return t[0] + period * k
