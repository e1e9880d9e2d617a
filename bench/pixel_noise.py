"""How the tracker's pixel errors are correlated, and what weighting the fit by that correlation
changes (``[motion] weighting = "tracking"``, stereovo/pixel_noise.py).

1. On the real KITTI extracts and the rendered twins of each (clean and kitti profile): the
   default fit's inlier residuals, the correlation of each point's uL and uR residuals and their
   variance ratio, measured and as each pixel-noise model predicts them for the same points
   (stereovo/pixel_noise.py): independent, equally noisy pixels (eq. 4 and the default
   triangulation weighting) or the tracking chain (``[motion] weighting = "tracking"``); and the
   chain's variances solved from the moments.
2. NEES of the motions under R_pnp against exact truth (6 if consistent), default and tracking
   weighting: on the twins, and on the long KITTI-like and clean routes at 1242x375 where ``stereovo
   bench --sim`` left their motion streams (runs/bench-sim/<route>-<profile>-1242x375[-tracking_weighting]).

Writes results/kitti/pixel_noise.md and pixel_noise.json.

    python -m bench.pixel_noise [--kitti-root ../shared/kitti] [--out results/kitti] [--runs runs/bench-sim]
"""

from __future__ import annotations

from pathlib import Path
from unittest import mock

import numpy as np

from bench.extracts import REPO, argument_parser, extract_paths, write_results
from bench.front_end_option import TWINS
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import NEES_BAND_6DOF, motion_errors
from stereovo.io import load_motions
from stereovo.motion import MotionEstimator
from stereovo.pipeline import run_vo
from stereovo.pixel_noise import ResidualMoments
from stereovo.simulated import complete_drive

ROUTES = ("residential_1", "residential_2", "residential_3")


def run(path: Path, weighting: str) -> tuple[list, ResidualMoments, np.ndarray]:
    """VO over a drive with the weighting (:func:`stereovo.pipeline.run_vo`, every fit's inliers
    recorded on the way); the residual moments of its fits and the reference's poses."""
    cfg = Config()
    cfg.motion.weighting = weighting
    ds = open_dataset(path)
    seen = ResidualMoments()
    estimate = MotionEstimator.estimate

    def recording(self, X_p, obs, init=None, prev_obs=None, row_sigmas=None):
        est = estimate(self, X_p, obs, init, prev_obs, row_sigmas)
        if not isinstance(est, str):
            inl = est.inliers
            seen.add_fit(est.params, X_p[inl], obs[inl], prev_obs[inl], self.rig)
        return est

    with mock.patch.object(MotionEstimator, "estimate", recording):
        motions, _ = run_vo(ds, cfg, progress=False)
    return motions, seen, ds.reference.T_enu_cam0


def nees_summary(motions: list, T_ref: np.ndarray) -> dict:
    z = motion_errors(motions, T_ref)
    lo, hi = NEES_BAND_6DOF
    return {"epochs": len(z["nees"]), "nees_mean": float(z["nees"].mean()), "nees_median": float(np.median(z["nees"])),
            "in_band": float(np.mean((z["nees"] > lo) & (z["nees"] < hi)))}  # fmt: skip


def drive_entry(path: Path, exact: bool) -> dict:
    out = {}
    for weighting in ("triangulation", "tracking"):
        motions, seen, T_ref = run(path, weighting)
        (c, q), (c_i, q_i), (c_p, q_p) = seen.measured(), seen.independent(), seen.pure_chain()
        t2, a2, m2 = seen.variances()
        entry = {"corr_uL_uR": c, "var_ratio_uR_uL": q, "independent_predicts": [c_i, q_i], "pure_chain_predicts": [c_p, q_p],
                 "sd_uL_px": float(np.sqrt(seen.mean_square()[0, 0])), "t_px": float(np.sqrt(max(t2, 0.0))),
                 "a_px": float(np.sqrt(max(a2, 0.0))), "m_px": float(np.sqrt(max(m2, 0.0)))}  # fmt: skip
        if exact:
            entry.update(nees_summary(motions, T_ref))
        out[weighting] = entry
    return out


def route_entries(drives: Path, runs: Path) -> dict:
    out = {}
    for profile in ("kitti", "clean"):
        for route in ROUTES:
            drive = complete_drive(drives / f"{route}-{profile}-1242x375")
            files = {w: runs / f"{route}-{profile}-1242x375{suffix}" / "motions.npz"
                     for w, suffix in (("triangulation", ""), ("tracking", "-tracking_weighting"))}  # fmt: skip
            if drive is None or not all(f.exists() for f in files.values()):
                print(f"{route} ({profile}): no drive or no motion streams under {runs}; skipped")
                continue
            T_ref = open_dataset(drive).reference.T_enu_cam0
            out[f"{route}, {profile}"] = {w: nees_summary(load_motions(f), T_ref) for w, f in files.items()}
    return out


def markdown(drives: dict, routes: dict) -> str:
    lines = ["# The tracker's pixel errors: correlated as its passes make them?", "",
             "Written by `python -m bench.pixel_noise` (module docstring: method). The default fit's inlier "
             "residuals (px): the correlation of a point's horizontal residuals in the two current images and "
             "their variance ratio, measured and as each model predicts them for the same points (stereovo/pixel_noise.py: "
             "independent pixels I + <G G^T>; the tracking chain with a = 0, m = t); t, a, m the chain's "
             "errors solved from the moments (a fit's residuals lose part of t to the motion, about 15 % on "
             "synthetic streets; m misses any match error a feature keeps from frame to frame).", "",
             "| drive | sd uL | corr(uL, uR) measured | independent predicts | chain predicts | var uR / var uL measured | independent predicts | chain predicts | t | a | m |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for name, e in drives.items():
        d = e["triangulation"]
        (ci, qi), (cp, qp) = d["independent_predicts"], d["pure_chain_predicts"]
        lines.append(f"| {name} | {d['sd_uL_px']:.3f} | {d['corr_uL_uR']:+.2f} | {ci:+.2f} | {cp:+.2f} | {d['var_ratio_uR_uL']:.2f} | "
                     f"{qi:.2f} | {qp:.2f} | {d['t_px']:.3f} | {d['a_px']:.3f} | {d['m_px']:.3f} |")  # fmt: skip
    lines += ["", "NEES of the motions under R_pnp against exact truth (mean 6 and 95 % of the epochs in "
              f"[{NEES_BAND_6DOF[0]:.2f}, {NEES_BAND_6DOF[1]:.2f}] if R_pnp is the motions' covariance):", "",
              "| drive | epochs | NEES mean, default | NEES mean, tracking | median, default / tracking | in band, default / tracking |",
              "| --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    exact = {n: e for n, e in drives.items() if "nees_mean" in e["triangulation"]} | routes
    for name, e in exact.items():
        d, t = e["triangulation"], e["tracking"]
        lines.append(f"| {name} | {d['epochs']} | {d['nees_mean']:.1f} | {t['nees_mean']:.1f} | {d['nees_median']:.1f} / "
                     f"{t['nees_median']:.1f} | {d['in_band']:.2f} / {t['in_band']:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "bench-sim")
    ap.add_argument("--drives-dir", type=Path, default=REPO / "drives")
    args = ap.parse_args(argv)
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    drives = {}
    for name, path in extract_paths(args.kitti_root).items():
        drives[name] = drive_entry(path, exact=False)
        print(f"{name}: {drives[name]}", flush=True)
    for scenario, label in TWINS.items():
        for profile in ("clean", "kitti"):
            path = render_twin(scenario, profile, args.kitti_root, cache_root() / "fidelity")
            drives[f"{label}, {profile}"] = drive_entry(path, exact=True)
            print(f"{label}, {profile}: {drives[f'{label}, {profile}']}", flush=True)
    routes = route_entries(args.drives_dir, args.runs)
    write_results(args.out, "pixel_noise", {"written_by": "python -m bench.pixel_noise", "drives": drives, "routes": routes},
                  markdown(drives, routes))


if __name__ == "__main__":
    main()
