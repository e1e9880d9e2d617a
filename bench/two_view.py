"""Is what is left of VO's error the triangulation of eq. 2, or R_pnp's form? The two-view fit beside the front end's.

The front end estimates each motion by RANSAC + Gauss-Newton on points triangulated from the
previous pair (eq. 3), with the triangulation weighting, and R_pnp by eq. 4. The maximum-likelihood
alternative fits both stereo pairs at once with every point free (the disparity offset's fit with
the offset held, ``stereovo.disparity_offset.two_view_motion``): no triangulation bias, both pairs'
noise, and its own covariance (the points marginalised). Here the front end runs once per drive;
each epoch's inliers are fitted again by the two-view fit from the front end's motion, and the
drive is scored three ways: the front end's motions with R_pnp, the front end's motions with the
two-view covariance, and the two-view motions with their covariance. Horizontal RMS / distance and
final error (% of the distance) on every drive; the NEES (6 where the covariance is right) where
the truth is exact (the twins of raw 0039, clean and kitti profile, from the fidelity cache or
rendered).

Writes results/kitti/two_view.md and two_view.json.

    python -m bench.two_view [--kitti-root ../shared/kitti] [--no-twins]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import stereovo.odometry as odometry
from bench.extracts import argument_parser, extract_paths, twin_drives, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.datasets.base import stream
from stereovo.diagnostics import motion_errors
from stereovo.disparity_offset import epoch_pixels, two_view_motion
from stereovo.evaluation import drive_metrics
from stereovo.odometry import StereoOdometry, accumulate
from stereovo.types import Motion

def front_end_and_two_view(ds) -> tuple[list[Motion], list[Motion], list[Motion]]:
    """The front end's motions; the same motions with the two-view covariance as R_pnp; the
    two-view motions with it. The inliers and the offset of each epoch are the front end's (read
    where the front end hands them to the offset's fit)."""
    seen: dict = {}
    fit = odometry.epoch_offset

    def spy(params, tracks, inliers, rig, delta):
        seen["epoch"] = (params.copy(), tracks, inliers.copy())
        return fit(params, tracks, inliers, rig, delta)

    odometry.epoch_offset = spy
    try:
        vo = StereoOdometry(ds.rig, Config(), overlap=False)
        front, same_cov, two_view = [], [], []
        for frame in stream(ds):
            seen.clear()
            m = vo.step(frame)
            front.append(m)
            if not (m.ok and "epoch" in seen):
                same_cov.append(m)
                two_view.append(m)
                continue
            params, tr, i = seen["epoch"]
            p, cov = two_view_motion(params, *epoch_pixels(tr, i), ds.rig, m.disparity_offset)
            same_cov.append(Motion(m.index, m.t, m.dt, angles=m.angles, T=m.T, R_pnp=cov, inliers=m.inliers, tracks=m.tracks))
            two_view.append(Motion(m.index, m.t, m.dt, angles=p[:3], T=p[3:], R_pnp=cov, inliers=m.inliers, tracks=m.tracks))
    finally:
        odometry.epoch_offset = fit
    return front, same_cov, two_view


def score(ds, motions: list[Motion], exact: bool) -> dict:
    ref = ds.reference.T_enu_cam0
    m = drive_metrics(accumulate(ref[0], motions[1:]), ref)
    out = {"rms_pct": m.relative_horizontal_error_pct, "final_pct": m.final_horizontal_error_pct}
    if exact:
        e = motion_errors(motions, ref)
        out |= {"nees_mean": float(e["nees"].mean()), "nees_median": float(np.median(e["nees"])),
                "rms_over_sigma": (np.sqrt(np.mean(e["errors"] ** 2, axis=0)) / np.mean(e["sigmas"], axis=0)).tolist()}  # fmt: skip
    return out


LABELS = {"front": "front end, R_pnp (eq. 3-4)", "same_cov": "front end's motion, two-view covariance",
          "two_view": "two-view motion and covariance"}  # fmt: skip


def main() -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--no-twins", action="store_true", help="the real extracts only")
    args = ap.parse_args()
    drives: dict[str, tuple[Path, bool]] = {k: (p, False) for k, p in extract_paths(args.kitti_root).items()}
    if not args.no_twins:
        drives |= {label: (path, True) for label, path in twin_drives(args.kitti_root).items()}
    if not drives:
        raise SystemExit(f"no KITTI extract under {args.kitti_root} and no twins: nothing to measure")
    res = {}
    for label, (path, exact) in drives.items():
        print(f"{label}: {path}", flush=True)
        ds = open_dataset(path)
        runs = dict(zip(LABELS, front_end_and_two_view(ds)))
        res[label] = {"drive": path.name, "frames": len(ds), **{k: score(ds, ms, exact) for k, ms in runs.items()}}
    text = ["# VO's motion: the front end's estimate beside the two-view maximum-likelihood fit", "",
            "Written by `python -m bench.two_view` (module docstring: method). Horizontal RMS and final error as % of the "
            "distance, against OXTS (raw), the poses (odometry) or the exact truth (twins); NEES mean (6 where the "
            "covariance is right) and, per parameter (alpha, beta, gamma, tx, ty, tz), the RMS error over the mean sigma.", "",
            "| drive | estimate | RMS (%) | final (%) | NEES mean | RMS / sigma |", "| --- | --- | ---: | ---: | ---: | --- |"]  # fmt: skip
    for label, r in res.items():
        for key, name in LABELS.items():
            s = r[key]
            nees = f"{s['nees_mean']:.1f}" if "nees_mean" in s else "-"
            ratio = " ".join(f"{x:.2f}" for x in s["rms_over_sigma"]) if "rms_over_sigma" in s else "-"
            text.append(f"| {label} | {name} | {s['rms_pct']:.3f} | {s['final_pct']:.3f} | {nees} | {ratio} |")
    write_results(args.out, "two_view", res, "\n".join(text) + "\n")


if __name__ == "__main__":
    main()
