"""Fidelity benchmark: the same image, feature and VO statistics on the real KITTI extracts and on
their digital twins (clean and with the ``kitti`` realism profile), side by side with their ratios.

Drives: the three shared extracts (raw 2011_09_26_drive_0005: 154 frames, raw 2011_09_26_drive_0039:
188 frames, odometry 00: frames 0-99) and their twins (``scenarios/twin_*.toml``: the same motion, in
the same rectified geometry, all frames), rendered into ``$STEREOVO_CACHE/fidelity`` (resumable).

- image (every 5th left image): grey mean and spread; gradient-magnitude percentiles (Sobel, 3x3,
  /8: grey levels per pixel); a robust high-pass noise estimate (Immerkaer's Laplacian difference
  kernel, median absolute response * 1.4826 / 6, robust to edges); saturated fraction (>= 254); the
  radially averaged power spectrum of 128x128 Hann windows: the share of power above 0.25 cycles/px
  (sharpness) and its log-log slope over 0.02-0.25 cycles/px;
- features (every frame, the project's tracker settings, stereovo.config.TrackingConfig):
  Shi-Tomasi corners per frame (cv2.goodFeaturesToTrack, no cap), 8x6 grid coverage, fraction below
  the horizon (row > v0); the tracker's tracks that survive the circular check per epoch, their
  lifetimes (frames a feature id lives), RANSAC inlier ratio, reprojection residual RMS and the
  inliers' depth (median, share < 10 m and > 40 m), from stereovo's own StereoOdometry (its motion
  estimator's result of each epoch is kept as it passes, nothing is re-implemented), the residual
  vertical disparity of the tracker's stereo matches (right row - left row: mean, slope along u, and
  the coefficient of x y in a + b x + c y + e x y over the normalised coordinates, the field that
  grows towards the corners),
  and the borders against the centre: the inliers' horizontal residual (uL, uR) RMS in the outer
  tenth of the columns on either side over that in the central fifth, and the outer tenth's mean
  residual outward from the centre; and how far nearby inliers share their pixel errors: the
  correlation of two inliers' uL residuals within 50 and within 200 px in the same epoch
  (stereovo.diagnostics.neighbour_correlation); the horizontal residual RMS of the inliers whose left
  image moved less than 3 px between the pairs and of those that moved more than 8 px; and where the street's walls stand: the median lateral
  distance of the inliers more than 1 m above the camera and 4-30 m ahead, left and right (the twins'
  road width and lane offset are set from the real drive's, so these rows are marked set); the
  inliers' mean column ((uL - u0) / u0); the right image's column scale that each epoch's two stereo
  pairs say, with the offset and a quadratic column term free, information-weighted over the drive
  (stereovo.disparity_offset.column_terms_over_epochs; bench.right_scale);
- VO (default configuration): per-epoch errors of forward speed, yaw rate and lateral velocity
  (stereovo.evaluation.motion_error_statistics: mean = bias, std = spread) against OXTS's velocities
  and gyros on the raw drives (bench.vo_real.oxts_rates), the ground-truth pose increments on
  odometry 00, and the exact OXTS truth on the twins; VO's own spread (``*_error_std_own``): on a real
  drive the three-cornered hat of our VO, libviso2 (its poses under anchors/libviso2) and that
  reference, which takes the reference's noise out (stereovo.diagnostics.three_cornered_hat, with a
  moving-block bootstrap interval), on a twin its spread against exact truth; and the horizontal RMS /
  distance of VO, against the recorded reference and (``*_turned``) against the soundest one: a real
  extract's sounder reference with its heading turned onto its OXTS record's velocity (bench.extracts),
  a twin's exact truth over the same frames.

Ratio = twin / real; met when 0.67 <= ratio <= 1.5 (the issue's target, on the kitti twin).

Writes results/fidelity.md, results/fidelity.json and results/fidelity.png.

    python -m bench.fidelity [--kitti-root ../shared/kitti] [--profiles clean kitti] [--drives raw0005 ...]
    python -m bench.fidelity --realism-table scenarios/realism/kitti_2011_09_26_lens.toml --stem fidelity_lens
        (the twins with the real lenses and rectification, sim/lens.py; --set KEY=VALUE for one strength more)
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from bench.vo_real import EXTRACTS as VO_REAL_EXTRACTS
from bench.vo_real import HAT_BLOCK, oxts_rates
from stereovo.bench import portable_path
from stereovo.io import write_text_atomic
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.disparity_offset import column_terms_over_epochs, epoch_pixels
from stereovo.diagnostics import (MOTION_QUANTITIES, hat_intervals, motion_error_statistics, motion_rates, pose_increment_rates,
                                  neighbour_correlation, three_cornered_hat)
from stereovo.evaluation import drive_metrics
from stereovo.motion import predict
from stereovo.odometry import StereoOdometry
from stereovo.pipeline import run as run_pipeline
from stereovo.types import Motion, MotionStatus

REPO = Path(__file__).resolve().parents[1]
#: key -> (label, extract under the KITTI root, twin scenario)
DRIVES = {
    "raw0005": ("raw 2011_09_26_drive_0005", "raw/2011_09_26/2011_09_26_drive_0005_sync", "twin_2011_09_26_drive_0005"),
    "raw0039": ("raw 2011_09_26_drive_0039", "raw/2011_09_26/2011_09_26_drive_0039_sync", "twin_2011_09_26_drive_0039"),
    "odo00": ("odometry 00 (frames 0-99)", "odometry/sequences/00", "twin_odometry_00"),
}
#: key -> the extract's name in bench.extracts (whose turn_onto_velocity reads it)
EXTRACT_NAMES = {"raw0005": "raw 0005", "raw0039": "raw 0039", "odo00": "odometry 00"}
MET = (0.67, 1.5)
IMAGE_EVERY = 5
#: |uL - u0| / u0 beyond which a point is at the border, and below which it is in the centre
BORDER, CENTRE = 0.8, 0.2
#: px of image motion between the pairs below which an inlier is slow, above which it is fast
SLOW_FLOW_PX, FAST_FLOW_PX = 3.0, 8.0
#: m above the camera (camera y points down) above which an inlier counts as the street's walls (cars are lower)
STREET_ABOVE_M = 1.0
#: row groups whose twin values were set from the real drive's (shown, not counted as met or not)
SET_GROUPS = ("street",)


# ---- image statistics -----------------------------------------------------------------------
def noise_sigma(img: np.ndarray) -> float:
    """Immerkaer (1996) high-pass noise estimate, made robust to edges: the kernel
    [1 -2 1; -2 4 -2; 1 -2 1] cancels smooth shading, and its response to white noise of sigma s
    has mean absolute value sqrt(2/pi) 6 s; averaged over the flatter half of the image (Sobel
    gradient below its median), so edges and texture count little. (A median of the response would
    be robust too, but on 8-bit images it moves in steps of a quarter grey level.)"""
    x = img.astype(np.float32)
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = np.abs(cv2.filter2D(x, -1, k, borderType=cv2.BORDER_REFLECT))[1:-1, 1:-1]
    g = cv2.magnitude(cv2.Sobel(x, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(x, cv2.CV_32F, 0, 1, ksize=3))[1:-1, 1:-1]
    flat = g <= np.median(g)
    return float(np.sqrt(np.pi / 2.0) * r[flat].mean() / 6.0)


def power_spectrum(img: np.ndarray, win: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Radially averaged power spectrum (frequencies in cycles/px, power) over Hann windows tiling the image."""
    x = img.astype(np.float32)
    hann = np.outer(np.hanning(win), np.hanning(win)).astype(np.float32)
    acc = np.zeros((win, win))
    n = 0
    for r0 in range(0, x.shape[0] - win + 1, win):
        for c0 in range(0, x.shape[1] - win + 1, win):
            p = x[r0 : r0 + win, c0 : c0 + win]
            acc += np.abs(np.fft.fft2((p - p.mean()) * hann)) ** 2
            n += 1
    acc /= max(n, 1)
    f = np.fft.fftfreq(win)
    fr = np.hypot(*np.meshgrid(f, f))
    bins = np.arange(1, win // 2 + 1) / win
    idx = np.digitize(fr.ravel(), bins)
    power = np.bincount(idx, acc.ravel(), minlength=len(bins) + 1)[1 : len(bins)] / np.maximum(
        np.bincount(idx, minlength=len(bins) + 1)[1 : len(bins)], 1
    )
    return 0.5 * (bins[:-1] + bins[1:]), power


def centre_and_borders(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The image's centre fifth of the columns, and its outer tenths on both sides side by side."""
    w = img.shape[1]
    return img[:, int(0.4 * w) : int(0.6 * w)], np.hstack([img[:, : int(0.1 * w)], img[:, int(0.9 * w) :]])


#: cycles/px: the high-frequency band's lower edge (the high_frequency_power_share row and the borders' sharpness)
HIGH_FREQUENCY_CUT = 0.25


def share_above_cut(f: np.ndarray, p: np.ndarray) -> float:
    """Share of a power spectrum's power above ``HIGH_FREQUENCY_CUT``."""
    return float(p[f > HIGH_FREQUENCY_CUT].sum() / p.sum())


def high_frequency_share(img: np.ndarray, win: int = 128) -> float:
    """:func:`share_above_cut` of one image's :func:`power_spectrum`."""
    return share_above_cut(*power_spectrum(img, win))


def border_ratios(images: list[np.ndarray]) -> dict[str, float]:
    """How sharpness and noise fall off towards the left and right borders: the high-frequency power
    share (64 px windows) and the noise estimate of the outer tenths of the columns over the centre
    fifth's, each the ratio of the means over the images. A rectified image resampled from a lens with
    barrel distortion is shrunk about 1.36 times at its centre and near 1:1 at its borders (sim/lens.py),
    so its borders are the softer: real KITTI 0.47-0.48."""
    parts = [centre_and_borders(img) for img in images]
    hf = np.array([[high_frequency_share(c, 64), high_frequency_share(b, 64)] for c, b in parts])
    ns = np.array([[noise_sigma(c), noise_sigma(b)] for c, b in parts])
    return {"border_sharpness_ratio": float(hf[:, 1].mean() / hf[:, 0].mean()),
            "border_noise_ratio": float(ns[:, 1].mean() / ns[:, 0].mean())}  # fmt: skip


def image_statistics(images: list[np.ndarray]) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    g = np.stack(images).astype(np.float32)
    grads = []
    for img in images:
        gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        grads.append(cv2.magnitude(gx, gy).ravel())
    grad = np.concatenate(grads)
    specs = [power_spectrum(img) for img in images]
    f, p = specs[0][0], np.mean([s[1] for s in specs], axis=0)
    band = (f >= 0.02) & (f <= 0.25)
    slope = float(np.polyfit(np.log(f[band]), np.log(p[band]), 1)[0])
    out = {
        "grey_mean": float(g.mean()),
        "grey_std": float(g.std()),
        "gradient_p50": float(np.percentile(grad, 50)),
        "gradient_p90": float(np.percentile(grad, 90)),
        "gradient_p99": float(np.percentile(grad, 99)),
        "noise_sigma": float(np.median([noise_sigma(img) for img in images])),
        "saturated_fraction": float((g >= 254).mean()),
        "high_frequency_power_share": share_above_cut(f, p),
        "spectrum_slope": slope,
        **border_ratios(images),
    }
    return out, f, p


# ---- features and VO ------------------------------------------------------------------------
def corner_statistics(img: np.ndarray, cfg, v0: float) -> tuple[int, float, float]:
    c = cv2.goodFeaturesToTrack(img, 0, cfg.quality_level, cfg.min_distance, blockSize=cfg.block_size)
    if c is None:
        return 0, 0.0, 0.0
    c = c[:, 0]
    h, w = img.shape
    cells = np.unique((np.minimum(c[:, 1] * 6 // h, 5) * 8 + np.minimum(c[:, 0] * 8 // w, 7)).astype(int))
    return len(c), len(cells) / 48.0, float((c[:, 1] > v0).mean())


def vertical_disparity_terms(x: np.ndarray, y: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """(a, b, c, e) of the stereo matches' right - left rows dv fitted as a + b x + c y + e x y over
    the normalised image coordinates (x, y) of the left point: a vertical shift, a roll of the right
    camera (b = fx rz), and the rectification's residual field that grows towards the image's
    corners with opposite signs in its two diagonals (sim.sensor's ``vertical_disparity_xy_px``)."""
    A = np.column_stack([np.ones_like(x), x, y, x * y])
    return np.linalg.lstsq(A, dv, rcond=None)[0]


def vertical_disparity_xy(x: np.ndarray, y: np.ndarray, dv: np.ndarray) -> float:
    """e of :func:`vertical_disparity_terms`."""
    return float(vertical_disparity_terms(x, y, dv)[3])


def record_offset_epochs(vo: StereoOdometry) -> list:
    """A list that fills, as ``vo`` runs, with each epoch's (params, prev, cur, delta): its inlier pixels
    as its disparity-offset fit takes them (stereovo.disparity_offset.column_terms_over_epochs reads
    them); observed, not changed: the same call is made."""
    epochs: list = []
    start = vo._start_offset_fit

    def recorded(params, tracks, inliers):
        epochs.append((params.copy(), *epoch_pixels(tracks, inliers), vo.disparity_offset.delta))
        start(params, tracks, inliers)

    vo._start_offset_fit = recorded
    return epochs


def track_drive(ds, frames: int | None = None) -> dict:
    """One pass of stereovo's VO; the motion estimator's result of each epoch is kept as it passes."""
    cfg = Config()
    vo = StereoOdometry(ds.rig, cfg)
    kept: list = []
    estimate = vo.estimator.estimate

    def keep(X_p, obs, *args, **kwargs):
        r = estimate(X_p, obs, *args, **kwargs)
        kept.append((X_p, r, obs))
        return r

    vo.estimator.estimate = keep  # observe, not change: the same call, its result recorded
    offset_epochs = record_offset_epochs(vo)
    n = len(ds) if frames is None else min(frames, len(ds))
    motions: list[Motion] = []
    corners, coverage, below, tracks, inlier_ratio, resid, depths = [], [], [], [], [], [], []
    life: dict[int, int] = {}
    images, dv, du, dy = [], [], [], []
    border_x, border_r = [], []  # the inliers' (uL - u0) / u0 and horizontal residuals (uL, uR rows)
    field = []  # the inliers' (uL, vL) and uL residual per epoch
    points = []  # the inliers' triangulated points (camera 0 of the previous pair)
    flows = []  # the inliers' image motion in the left camera (px)
    for i in range(n):
        fr = ds[i]
        k0 = len(kept)
        m = vo.step(fr)
        motions.append(m)
        nc, cov, bl = corner_statistics(fr.left, cfg.tracking, ds.rig.v0)
        corners.append(nc), coverage.append(cov), below.append(bl)
        for fid in vo.tracker.features.ids:
            life[int(fid)] = life.get(int(fid), 0) + 1
        if i % IMAGE_EVERY == 0:
            images.append(fr.left)
        if m.status is MotionStatus.FIRST or vo.last_tracks is None:
            continue
        tracks.append(len(vo.last_tracks))
        t = vo.last_tracks  # the tracker's own stereo matches: right row - left row
        dv.append(t.cur_right[:, 1] - t.cur_left[:, 1]), du.append(t.cur_left[:, 0] - ds.rig.u0)
        dy.append(t.cur_left[:, 1] - ds.rig.v0)
        if len(kept) > k0 and not isinstance(kept[-1][1], str):
            X_p, r, obs = kept[-1]
            inlier_ratio.append(float(np.mean(r.inliers)))
            resid.append(float(r.residual_rms))
            depths.append(X_p[r.inliers, 2])
            points.append(X_p[r.inliers])
            pred = predict(r.params, X_p[r.inliers], ds.rig, jacobian=False, rows=[0, 2])[0]
            border_x.append((obs[r.inliers, 0] - ds.rig.u0) / ds.rig.u0)
            border_r.append(obs[r.inliers][:, [0, 2]] - pred)
            field.append((obs[r.inliers, :2], border_r[-1][:, 0]))
            flows.append(np.linalg.norm(obs[r.inliers, :2] - ds.rig.project(X_p[r.inliers]), axis=1))
    life_v = np.array(list(life.values()))
    dep = np.concatenate(depths) if depths else np.empty(0)
    dv, du, dy = (np.concatenate(dv), np.concatenate(du), np.concatenate(dy)) if dv else (np.zeros(4), np.arange(4.0), np.arange(4.0) ** 2)
    slope = float(np.polyfit(du, dv, 1)[0])
    saddle = vertical_disparity_xy(du / ds.rig.fx, dy / ds.rig.fy, dv)
    bx = np.concatenate(border_x) if border_x else np.zeros(0)
    br = np.concatenate(border_r) if border_r else np.zeros((0, 2))
    outer, centre = np.abs(bx) > BORDER, np.abs(bx) < CENTRE
    rms = lambda m: float(np.sqrt(np.mean(br[m] ** 2))) if m.any() else float("nan")  # noqa: E731
    fl = np.concatenate(flows) if flows else np.zeros(0)
    try:  # the right image's column scale the two stereo pairs of each epoch say (bench.right_scale)
        right_scale = float(column_terms_over_epochs(offset_epochs, ds.rig, ("scale", "quadratic"))[0][1])
    except ValueError:
        right_scale = float("nan")
    slow, fast = fl < SLOW_FLOW_PX, fl > FAST_FLOW_PX
    feats = {
        "vertical_disparity_mean_px": float(dv.mean()),
        "vertical_disparity_slope_per_px": slope,
        "vertical_disparity_xy_px": saddle,
        "corners_per_frame": float(np.median(corners)),
        "grid_coverage_8x6": float(np.median(coverage)),
        "fraction_below_horizon": float(np.median(below)),
        "tracks_circular_check": float(np.median(tracks)) if tracks else 0.0,
        "track_lifetime_mean": float(life_v.mean()) if len(life_v) else 0.0,
        "track_lifetime_p90": float(np.percentile(life_v, 90)) if len(life_v) else 0.0,
        "ransac_inlier_ratio": float(np.median(inlier_ratio)) if inlier_ratio else 0.0,
        "residual_rms_px": float(np.median(resid)) if resid else float("nan"),
        "inlier_depth_median_m": float(np.median(dep)) if len(dep) else float("nan"),
        "inlier_depth_share_below_10m": float((dep < 10).mean()) if len(dep) else float("nan"),
        "inlier_depth_share_above_40m": float((dep > 40).mean()) if len(dep) else float("nan"),
        # the image borders against the centre (what libviso2's reweighting and [motion] rotation_from =
        # "centre" act on): horizontal residual RMS of the outer tenth of the columns over the central
        # fifth's, and the outer tenth's mean residual outward from the centre (px)
        "border_residual_rms_ratio": rms(outer) / rms(centre) if outer.any() and centre.any() else float("nan"),
        "border_residual_outward_px": float(np.mean(np.sign(bx[outer])[:, None] * br[outer])) if outer.any() else float("nan"),
        # how far the pixel errors are shared by nearby points (stereovo/error_field.py): the correlation
        # of two inliers' uL residuals within 50 and within 200 px of each other in the same epoch
        "residual_neighbour_corr_50px": neighbour_correlation(field, 50.0),
        "residual_neighbour_corr_200px": neighbour_correlation(field, 200.0),
        # how the pixel errors grow with the image motion: the horizontal residual RMS of the inliers
        # that moved less than SLOW_FLOW_PX between the pairs and of those that moved more than FAST_FLOW_PX
        "residual_rms_slow_px": rms(slow),
        "residual_rms_fast_px": rms(fast),
        # where the inliers sit across the image: their mean column, (uL - u0) / u0 (0: balanced left and right)
        "inlier_column_mean": float(bx.mean()) if len(bx) else float("nan"),
        # the right image's column scale from each epoch's two stereo pairs alone, with the offset and a
        # quadratic column term free (stereovo.disparity_offset.column_terms_over_epochs)
        "two_view_right_scale": right_scale,
    }
    return {"motions": motions, "features": feats, "street": street_cross_section(points), "images": images, "frames": n, "depths": dep}


def street_cross_section(points: list[np.ndarray]) -> dict[str, float]:
    """Where the street's walls stand: the median lateral distance (m, camera x) of the RANSAC inliers
    that lie more than ``STREET_ABOVE_M`` above the camera (facades, trees, poles; not cars or the road)
    and 4-30 m ahead, on the left and on the right. The twins' road width and lane offset are set from
    the real drive's (scenarios/twin_*.toml), so these rows are set, not checked."""
    P = np.concatenate(points) if points else np.zeros((0, 3))
    up = (P[:, 1] < -STREET_ABOVE_M) & (P[:, 2] > 4.0) & (P[:, 2] < 30.0)
    left, right = -P[up & (P[:, 0] < 0), 0], P[up & (P[:, 0] > 0), 0]
    med = lambda x: float(np.median(x)) if len(x) else float("nan")  # noqa: E731
    return {"wall_left_m": med(left), "wall_right_m": med(right)}


#: the VO statistics' quantities (stereovo.diagnostics.MOTION_QUANTITIES) and their names in the table
VO_QUANTITIES = (("forward_speed", "speed"), ("yaw_rate", "yaw_rate"), ("lateral_velocity", "lateral_velocity"))


def vo_statistics(ds, motions: list[Motion], libviso2_poses: np.ndarray | None = None,
                  exact_reference: bool = False) -> dict[str, float]:  # fmt: skip
    """VO's per-epoch errors against the drive's reference; with ``libviso2_poses`` (a real drive)
    also VO's own spread with the reference's noise taken out (``*_error_std_own``: the
    three-cornered hat of ours, libviso2 and the reference, stereovo.diagnostics); with
    ``exact_reference`` (a twin) that is the spread itself."""
    t = np.asarray(ds.timestamps, float)[: len(motions)]
    ours, _ = motion_rates(motions)
    if getattr(ds, "oxts", None) is not None:
        ref, against = oxts_rates(ds)[: len(motions)], "OXTS velocities and gyros"
    else:
        ref, against = pose_increment_rates(ds.reference.T_enu_cam0[: len(motions)], ds.reference_timestamps[: len(motions)]), "ground-truth pose increments"
    s = motion_error_statistics(ours, ref)
    res = run_pipeline(ds.limit(0, len(motions)) if len(motions) < len(ds) else ds, Config(), progress=False, motions=motions)
    metrics = drive_metrics(res.T_enu_vo, ds.reference.T_enu_cam0[: len(motions)])
    out = {"against": against, "epochs": int(s["n"])}
    for q, name in VO_QUANTITIES:
        out[f"{name}_error_mean"] = s[q]["mean"]
        out[f"{name}_error_std"] = s[q]["std"]
    if exact_reference:  # exact truth: the spread is VO's own
        for q, name in VO_QUANTITIES:
            out[f"{name}_error_std_own"] = s[q]["std"]
    elif libviso2_poses is not None:
        lib = pose_increment_rates(np.asarray(libviso2_poses)[: len(motions)], t)
        hat, iv = three_cornered_hat(ours, lib, ref), hat_intervals(ours, lib, ref, block=HAT_BLOCK)
        out["own_spread_interval"] = {}
        for q, name in VO_QUANTITIES:
            i = MOTION_QUANTITIES[q]
            # a variance below zero: not resolved (None, "n/a" in the table; its interval says how small)
            out[f"{name}_error_std_own"] = float(np.sqrt(hat["a"][i, i])) if hat["a"][i, i] > 0 else None
            out["own_spread_interval"][name] = [float(x) for x in iv["a"][i]]
    out["horizontal_rms_per_distance_pct"] = metrics.relative_horizontal_error_pct
    out["distance_m"] = metrics.distance_m
    if getattr(ds, "oxts", None) is not None:  # what the reference cannot resolve: its two halves disagree this much
        both = motion_error_statistics(pose_increment_rates(ds.reference.T_enu_cam0[: len(motions)], ds.reference_timestamps[: len(motions)]), ref)
        out["reference_disagreement_std"] = {name: both[q]["std"] for q, name in VO_QUANTITIES}
    return out


# ---- the twins --------------------------------------------------------------------------------
def render_twin(scenario: str, profile: str, kitti_root: Path, cache: Path, overrides: dict | None = None) -> Path:
    """The twin ``scenario`` rendered with the realism ``profile`` (and ``overrides`` of its strengths,
    e.g. ``{"supersample": 2}``) into ``cache``, once: the folder is named by what it renders."""
    import hashlib
    from dataclasses import replace

    from sim.drive import simulate, simulator_version
    from sim.scenario import load_scenario
    from sim.sensor import describe, realism_from

    base = load_scenario(REPO / "scenarios" / f"{scenario}.toml", kitti_root)
    sc = replace(base, realism={**base.realism, "profile": profile, **(overrides or {})})
    strengths = json.dumps(describe(realism_from(sc.realism)), sort_keys=True)
    out = cache / f"{scenario}-{profile}-{hashlib.sha256((base.fingerprint() + strengths + simulator_version()).encode()).hexdigest()[:12]}"
    t0 = time.perf_counter()
    drive = simulate(sc, out, progress=False, kitti_root=kitti_root)
    print(f"  {scenario} ({profile}): {drive} ({time.perf_counter() - t0:.0f} s)")
    return drive


def turned_rms(path: Path, motions: list[Motion], name: str | None, kitti_root: Path, first: int | None = None) -> tuple[float, int]:
    """VO's horizontal RMS / distance (%) against the soundest reference, and the frame it starts at: a
    real extract's sounder reference with its heading turned onto its OXTS record's velocity
    (bench.extracts: the recorded poses' own errors are half of 0005's and 00's VO error there), from
    its first measured frame; a twin's exact truth from ``first`` (the real drive's)."""
    from bench.extracts import sound_reference, turn_onto_velocity

    ds = open_dataset(path)
    if first is None:
        first = sound_reference(ds)
        part = ds.limit(first)
        if name is None or not turn_onto_velocity(name, part, kitti_root, first):
            return float("nan"), first
    else:
        part = ds.limit(first)
    res = run_pipeline(part, Config(), progress=False, motions=motions[first:])
    return drive_metrics(res.T_enu_vo, part.reference.T_enu_cam0).relative_horizontal_error_pct, first


def measure(path: Path, libviso2_poses: Path | None = None, twin: bool = False, name: str | None = None,
            kitti_root: Path | None = None, first: int | None = None) -> dict:
    """Every statistic of one drive: a real extract (with libviso2's poses on it, where they exist) or
    a twin (exact truth); with ``kitti_root``, VO's RMS against the soundest reference too
    (:func:`turned_rms`: ``name`` the real extract's, ``first`` the frame a twin is scored from)."""
    ds = open_dataset(path)
    lib = None
    if libviso2_poses is not None and libviso2_poses.is_file():
        from stereovo.io import read_pose_file

        lib = read_pose_file(libviso2_poses)[0]
    tr = track_drive(ds)
    img, f, p = image_statistics(tr["images"])
    vo = vo_statistics(ds, tr["motions"], lib, exact_reference=twin)
    if kitti_root is not None:
        vo["horizontal_rms_per_distance_pct_turned"], vo["turned_first"] = turned_rms(path, tr["motions"], name, kitti_root, first)
    return {"path": portable_path(path), "frames": tr["frames"], "image": img, "features": tr["features"], "street": tr["street"],
            "vo": vo, "spectrum": {"f": f.tolist(), "power": p.tolist()},
            "depth_hist": np.histogram(np.clip(tr["depths"], 0, 80), bins=40, range=(0, 80))[0].tolist()}  # fmt: skip


# ---- the table ------------------------------------------------------------------------------
def ratio(sim: float | None, real: float | None) -> float | None:
    if sim is None or real is None or not np.isfinite(sim) or not np.isfinite(real) or real == 0:
        return None
    return float(sim / real)


def verdict(r: float | None) -> str:
    if r is None:
        return "n/a"
    return "met" if MET[0] <= r <= MET[1] else "not met"


def rows_of(entry: dict) -> dict[str, float]:
    out = {}
    for group in ("image", "features", "vo", *SET_GROUPS):
        for k, v in entry.get(group, {}).items():
            if (isinstance(v, (int, float)) or (v is None and k.endswith("_own"))) and k not in ("epochs", "distance_m", "turned_first"):
                out[f"{group}.{k}"] = v
    return out


def markdown(results: dict, profiles: list[str]) -> str:
    lines = ["# Fidelity: real KITTI extracts against their digital twins", "",
             "Written by `python -m bench.fidelity` (module docstring: method). Ratio = twin / real; **met** when "
             f"{MET[0]} <= ratio <= {MET[1]} (issue 13's target, for the kitti twin). The twins replay the real motion in the "
             "real rectified geometry; their world is the generated residential one, not the real street, with the street's "
             "cross-section (road width, lane offset) set from the real drive's `street.*` rows (marked set: not counted).", ""]
    summary = []
    for key, res in results.items():
        real = res["real"]
        lines += [f"## {res['label']}", "",
                  f"Frames: real {real['frames']}" + "".join(f", {p} twin {res[p]['frames']}" for p in profiles if p in res)
                  + f"; image statistics on every {IMAGE_EVERY}th left image; VO errors against {real['vo']['against']} "
                  "(real) and the exact OXTS truth (twins).", ""]
        head = "| statistic | real | " + " | ".join(f"{p} twin | ratio | " for p in profiles if p in res) + "\n"
        head = head.replace("|  |", "|").rstrip() + "\n"
        cols = [p for p in profiles if p in res]
        lines.append("| statistic | real | " + " | ".join(f"{p} twin | ratio" for p in cols) + " | " + " | ".join(f"{p}" for p in cols) + " |")
        lines.append("| --- | ---: | " + " | ".join("---: | ---:" for _ in cols) + " | " + " | ".join("---" for _ in cols) + " |")
        r_real = rows_of(real)
        for name, v in r_real.items():
            cells, verdicts = [], []
            for p in cols:
                s = rows_of(res[p]).get(name)
                r = ratio(s, v)
                cells.append(f"{_fmt(s)} | {_fmt(r, ratio=True)}")
                v_r = "set" if name.split(".")[0] in SET_GROUPS else verdict(r)
                verdicts.append(v_r)
                summary.append((key, p, name, v_r))
            lines.append(f"| {name} | {_fmt(v)} | " + " | ".join(cells) + " | " + " | ".join(verdicts) + " |")
        dis = real["vo"].get("reference_disagreement_std")
        if dis:
            lines += ["", "For scale, the real drive's two references disagree by (standard deviation of OXTS pose increments minus "
                      "OXTS velocities and gyros): speed "
                      f"{dis['speed']:.3g} m/s, yaw rate {dis['yaw_rate']:.3g} rad/s, lateral velocity {dis['lateral_velocity']:.3g} m/s; "
                      "the real VO rows above include the velocity/gyro reference's own noise (at most this much), the twins' "
                      "reference is exact."]
        own = real["vo"].get("own_spread_interval")
        if own:
            lines += ["", "`*_error_std_own`: the real VO's own spread, the reference's noise taken out by the three-cornered hat "
                      "of our VO, libviso2 and that reference (`stereovo.diagnostics.three_cornered_hat`; a lower bound where the two "
                      "VOs err alike); its 95 % interval (moving-block bootstrap, `hat_intervals`): "
                      + ", ".join(f"{name} {lo:.3g}-{hi:.3g}" for name, (lo, hi) in own.items())
                      + ". The twins' rows are their spread against exact truth."]
        lines.append("")
    lines += ["## Summary: statistics within the target", "", "| twin | " + " | ".join(results) + " |",
              "| --- | " + " | ".join("---:" for _ in results) + " |"]
    for p in profiles:
        cells = []
        for key in results:
            v = [s[3] for s in summary if s[0] == key and s[1] == p and s[3] not in ("n/a", "set")]
            cells.append(f"{sum(x == 'met' for x in v)} / {len(v)}" if v else "n/a")
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def _fmt(v, ratio: bool = False) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    if ratio:
        return f"{v:.2f}"
    a = abs(v)
    return f"{v:.3g}" if a >= 1e-3 or a == 0 else f"{v:.2e}"


def figure(path: Path, results: dict, profiles: list[str]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.4 * len(results)), layout="constrained")
    axes = fig.subplots(len(results), 2, squeeze=False)
    for row, res in zip(axes, results.values()):
        for who, colour in [("real", "black")] + list(zip(profiles, ("tab:blue", "tab:orange", "tab:green"))):
            if who not in res:
                continue
            e = res[who]
            row[0].loglog(e["spectrum"]["f"], e["spectrum"]["power"], color=colour, label=who)
            h = np.asarray(e["depth_hist"], float)
            row[1].step(np.arange(40) * 2 + 1, h / max(h.sum(), 1), color=colour, label=who, where="mid")
        row[0].set(title=f"{res['label']}: radially averaged power spectrum", xlabel="cycles / px", ylabel="power")
        row[1].set(title=f"{res['label']}: depth of RANSAC inliers", xlabel="m", ylabel="share")
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
    FigureCanvasAgg(fig)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=80)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kitti-root", type=Path, default=Path(os.environ.get("STEREOVO_KITTI", REPO.parent / "shared" / "kitti")))
    ap.add_argument("--out", type=Path, default=REPO / "results")
    ap.add_argument("--profiles", nargs="+", default=["clean", "kitti"])
    ap.add_argument("--drives", nargs="+", default=list(DRIVES), choices=list(DRIVES))
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("STEREOVO_CACHE", Path.home() / ".cache" / "stereovo")) / "fidelity")
    ap.add_argument("--stem", default="fidelity", help="output file names (results/STEM.md, .json, .png)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a realism strength of the twins' profiles other than clean, e.g. supersample=2 or "
                         "'lens_focal_ratio=[1.36, 1.37]' (the value in JSON; repeatable)")
    ap.add_argument("--realism-table", type=Path, help="a TOML [realism] table (its profile and strengths) for the twins' "
                    "profiles other than clean, e.g. scenarios/realism/kitti_2011_09_26_lens.toml (--set applies after it)")
    args = ap.parse_args(argv)
    overrides = {}
    if args.realism_table is not None:
        import tomllib

        from sim.sensor import realism_from

        try:
            overrides = tomllib.loads(args.realism_table.read_text())
            realism_from(overrides)
        except (OSError, tomllib.TOMLDecodeError, ValueError) as exc:
            raise SystemExit(f"--realism-table {args.realism_table}: {exc}") from None
        args.profiles = [p if p == "clean" else overrides.get("profile", p) for p in args.profiles]
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        try:
            overrides[key.strip()] = json.loads(value)
        except json.JSONDecodeError as exc:
            raise SystemExit(f"--set {item!r}: the value is not JSON ({exc})") from None
    results = {}
    for key in args.drives:
        label, rel, scenario = DRIVES[key]
        path = args.kitti_root / rel
        if not path.is_dir():
            print(f"{label}: {path} not found; skipped")
            continue
        print(f"{label}: measuring the real extract")
        anchor = args.kitti_root / "anchors" / "libviso2" / VO_REAL_EXTRACTS[label][1]
        real = measure(path, anchor, name=EXTRACT_NAMES[key], kitti_root=args.kitti_root)
        res = {"label": label, "scenario": f"scenarios/{scenario}.toml", "real": real}
        for p in args.profiles:
            twin = render_twin(scenario, p, args.kitti_root, args.cache, overrides if p != "clean" else None)
            res[p] = measure(twin, twin=True, kitti_root=args.kitti_root,
                             first=real["vo"]["turned_first"])  # fmt: skip
        results[key] = res
    if not results:
        raise SystemExit(f"no extract under {args.kitti_root}")
    text = markdown(results, args.profiles) + f"\n![spectra and inlier depths]({args.stem}.png)\n"
    write_text_atomic(args.out / f"{args.stem}.json", json.dumps({"written_by": "python -m bench.fidelity", "met_band": MET,
                                                                  "results": results}, indent=1, default=float))  # fmt: skip
    write_text_atomic(args.out / f"{args.stem}.md", text)
    figure(args.out / f"{args.stem}.png", results, args.profiles)
    print(text)


if __name__ == "__main__":
    main()
