"""Is VO's R_pnp the covariance of its motion errors, and where does its yaw-rate bias come from?

1. On the long simulated routes (the motion streams ``stereovo bench --sim`` left in
   runs/bench-sim/<route><variant>/motions.npz, against the drives' exact truth in
   drives/<route><variant>; the variants ``-kitti-1242x375`` and ``-clean-1242x375`` of ``--realism
   kitti|clean --size 1242x375``, and ``""`` of the default 1384x1032 world): each epoch's motion error,
   its NEES under R_pnp (mean 6 if R_pnp is right), per parameter the RMS error over the mean sigma,
   and the mean error (bias) with its standard error.
2. On synthetic streets (known points, exact projections, Gaussian pixel noise on every
   observation, no rotation): the mean motion error of the estimator on a street whose two sides
   are equally far, and on one whose near side is one side only (parked cars on the right, houses
   farther away on the left), with each weighting. A yaw bias that appears only in the asymmetric
   street is the triangulation-bias mechanism the README's known limits name.

Writes results/vo_consistency.md.

    python -m bench.vo_consistency [--drives-dir drives] [--runs runs/bench-sim] [--variant -kitti-1242x375 ...] [--trials 3000]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_errors
from stereovo.motion import MotionEstimator, predict
from stereovo.simulated import complete_drive
from stereovo.io import load_motions, write_text_atomic

REPO = Path(__file__).resolve().parents[1]
PARAMS = ["alpha", "beta", "gamma", "tx", "ty", "tz"]
ROUTES = ["residential_1", "residential_2", "residential_3"]


VARIANTS = ["-kitti-1242x375", "-clean-1242x375", ""]


def _shown(path: Path) -> str:
    """A path as the report shows it: relative to the repository where it lies inside it."""
    try:
        return str(Path(path).resolve().relative_to(REPO))
    except ValueError:
        return str(path)


def route_rows(drives_dir: Path, runs_dir: Path, variants: list[str]) -> tuple[list[str], list[str]]:
    """The table's rows, one per route and variant found, and one line per one not found (the
    report says which were missing instead of printing a shorter table as if it were whole)."""
    rows, missing = [], []
    for variant in variants:
        for name in ROUTES:
            key = name + variant
            drive = complete_drive(drives_dir / key)
            motions_file = runs_dir / key / "motions.npz"
            if drive is None or not motions_file.exists():
                why = f"no finished drive under {_shown(drives_dir / key)}" if drive is None else f"no {_shown(motions_file)}"
                print(f"{key}: {why}; skipped")
                missing.append(f"- {key}: {why}")
                continue
            ds = open_dataset(drive)
            z = motion_errors(load_motions(motions_file), ds.reference.T_enu_cam0)
            e, s = z["errors"], z["sigmas"]
            rms = np.sqrt(np.mean(e**2, axis=0))
            ratio = rms / s.mean(axis=0)
            bias, sem = e.mean(axis=0), e.std(axis=0) / np.sqrt(len(e))
            print(f"{key}: {len(e)} epochs, NEES mean {z['nees'].mean():.1f}, RMS/sigma {np.round(ratio, 2)}")
            rows.append(
                f"| {key} | {len(e)} | {z['nees'].mean():.1f} | {np.median(z['nees']):.1f} | "
                + " | ".join(f"{r:.2f}" for r in ratio)
                + f" | {1e6 * bias[1]:+.1f} +- {1e6 * sem[1]:.1f} | {1e6 * bias[3]:+.0f} +- {1e6 * sem[3]:.0f} |"
            )
    return rows, missing


def street(rng: np.random.Generator, n: int, asymmetric: bool) -> np.ndarray:
    """Points on two facades along a straight street, 4-60 m ahead (camera frame: x right, y down)."""
    x_left, x_right = (-8.0, 4.0) if asymmetric else (-6.0, 6.0)
    z = rng.uniform(4.0, 60.0, n)
    x = np.where(rng.random(n) < 0.5, x_left, x_right) + rng.normal(0.0, 0.3, n)
    y = rng.uniform(-3.0, 1.5, n)
    return np.stack([x, y, z], axis=1)


def synthetic_bias(asymmetric: bool, weighting: str, trials: int, noise_px: float = 0.3, seed: int = 0) -> np.ndarray:
    """Motion errors (trials, 6) of the estimator for 0.8 m straight ahead, no rotation."""
    rig = StereoRig(721.5377, 721.5377, 691.5, 515.5, 0.54, 1384, 1032)
    rng = np.random.default_rng(seed)
    est = MotionEstimator(rig, MotionConfig(weighting=weighting))
    p_true = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.8])
    errors = []
    for _ in range(trials):
        X = street(rng, 300, asymmetric)
        prev = predict(np.zeros(6), X, rig, jacobian=False)[0]
        cur = predict(p_true, X, rig, jacobian=False)[0]
        seen = (prev[:, 0] > 0) & (prev[:, 0] < rig.width) & (cur[:, 0] > 0) & (cur[:, 0] < rig.width)
        seen &= (cur[:, 1] > 0) & (cur[:, 1] < rig.height)
        prev = prev[seen] + rng.normal(0.0, noise_px, (seen.sum(), 4))
        cur = cur[seen] + rng.normal(0.0, noise_px, (seen.sum(), 4))
        prev[:, 3], cur[:, 3] = prev[:, 1], cur[:, 1]  # rectified: one row per stereo match
        X_p = rig.triangulate(prev[:, :2], prev[:, 2])
        errors.append(est.estimate(X_p, cur, None, prev[:, :3]).params - p_true)
    return np.asarray(errors)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drives-dir", type=Path, default=REPO / "drives")
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "bench-sim")
    ap.add_argument("--variant", action="append", default=None,
                    help=f"route folder suffix (repeatable; default: {' '.join(repr(v) for v in VARIANTS)})")
    ap.add_argument("--trials", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=REPO / "results" / "vo_consistency.md")
    args = ap.parse_args()
    rows, missing = route_rows(args.drives_dir, args.runs, args.variant or VARIANTS)
    if not rows:
        raise SystemExit(f"bench.vo_consistency: no long route with its motions under {args.drives_dir} and {args.runs}:\n"
                         + "\n".join(missing) + "\nrun stereovo bench --sim first (the module docstring names the folders)")

    lines = [
        "# VO motion errors: consistency with R_pnp, and the yaw-rate bias",
        "",
        "Written by `python -m bench.vo_consistency`.",
        "",
        "## Long simulated routes (default configuration, exact truth; route + world variant: -kitti-1242x375 the KITTI-like "
        "sensor at KITTI's geometry, -clean-1242x375 the clean world there, no suffix the clean world at 1384x1032)",
        "",
        "NEES = e^T R_pnp^-1 e per epoch (6 if R_pnp is the covariance of the motion error e); RMS error "
        "over the mean sigma per parameter (1 if consistent); mean error of beta (the yaw angle per epoch, "
        "1e-6 rad) and tx (the lateral translation, 1e-6 m) with its standard error.",
        "",
        "| route | epochs | NEES mean | NEES median | " + " | ".join(f"RMS/sigma {p}" for p in PARAMS) + " | mean beta error | mean tx error |",
        "| --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in PARAMS) + " | ---: | ---: |",
    ]
    lines += rows
    if missing:
        lines += ["", "Not found (not in the table):", *missing]
    lines += [
        "",
        f"## Synthetic streets ({args.trials} trials each, 0.3 px noise on every observation, 0.8 m straight ahead)",
        "",
        "Mean motion error with its standard error (beta in 1e-6 rad, tx in 1e-6 m); the true motion has no "
        "rotation and no lateral translation.",
        "",
        "| street | weighting | mean beta error | mean tx error | RMS beta error |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for asymmetric in (False, True):
        for weighting in ("triangulation", "identity"):
            e = synthetic_bias(asymmetric, weighting, args.trials)
            m, s = e.mean(axis=0), e.std(axis=0) / np.sqrt(len(e))
            kind = "near side on the right only" if asymmetric else "both sides equally far"
            print(f"{kind:28s} {weighting:13s} beta {1e6 * m[1]:+.1f} +- {1e6 * s[1]:.1f}  tx {1e6 * m[3]:+.0f} +- {1e6 * s[3]:.0f}")
            lines.append(f"| {kind} | {weighting} | {1e6 * m[1]:+.1f} +- {1e6 * s[1]:.1f} | {1e6 * m[3]:+.0f} +- {1e6 * s[3]:.0f} | "
                         f"{1e6 * np.sqrt(np.mean(e[:, 1] ** 2)):.1f} |")  # fmt: skip
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
