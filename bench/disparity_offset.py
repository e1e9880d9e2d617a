"""The stereo disparity offset on the real KITTI extracts and their twins: found, and what it changes.

For each extract (the three real ones, their clean and kitti-profile twins from the fidelity cache,
and the clean scenario drives the suite rendered) the front end runs once with the offset fixed at
zero, keeping every epoch's tracks; then, on those tracks:

1. the whole drive's estimate, no prior, no reference: the information-weighted mean of every epoch's
   own maximum-likelihood offset (stereovo.disparity_offset.two_view_offset), from the zero-offset
   motions;
2. the sensitivity: VO's horizontal RMS and final error / distance against the reference with the
   offset fixed at -0.3 ... +0.3 px (what the reference says the offset is worth);
3. where the points are: each epoch fitted again from the left or right half of the image, or from
   near, middle or far points alone, its yaw rate against the whole fit's (the search that led here);
4. the online estimate (``[motion] estimate_disparity_offset``, the default): the front end run
   again with it, its value at the end with its standard error and the value applied (beyond the
   0.03 px floor), VO's errors, and libviso2's on the same frames (real extracts), by the same
   evaluator.

Writes results/kitti/disparity_offset.md, .json and .png.

    python -m bench.disparity_offset [--kitti-root ../shared/kitti] [--no-twins]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import EXTRACTS, argument_parser, extract_paths, scenario_drives, write_results
from bench.fidelity import DRIVES as FIDELITY_DRIVES
from bench.vo_real import EXTRACTS as VO_REAL_EXTRACTS
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.datasets.base import stream
from stereovo.evaluation import drive_metrics
from stereovo.odometry import StereoOdometry, accumulate
from stereovo.simulated import cache_root
from stereovo.disparity_offset import epoch_offset

FIXED = (-0.3, -0.15, 0.0, 0.15, 0.3)
#: per extract (bench.extracts' names): libviso2's pose file (bench.vo_real) and the twin's scenario
#: (bench.fidelity), matched by the extract's path under the KITTI root
LIBVISO2 = {name: anchor for name, rel in EXTRACTS.items() for r, anchor in VO_REAL_EXTRACTS.values() if r == rel}
TWINS = {name: scenario for name, rel in EXTRACTS.items() for _, r, scenario in FIDELITY_DRIVES.values() if r == rel}


def config(estimate: bool, offset: float = 0.0) -> Config:
    cfg = Config()
    cfg.motion.estimate_disparity_offset = estimate
    cfg.motion.disparity_offset = offset
    return cfg


def front_end(ds, cfg: Config):
    """Motions and every epoch's tracks."""
    vo = StereoOdometry(ds.rig, cfg)
    motions, tracks = [], []
    for f in stream(ds):
        m = vo.step(f)
        motions.append(m)
        tracks.append(None if m.status.value == "bad_frame" else vo.last_tracks)
    vo.finish()  # the last epoch's fit joins the estimate
    return motions, tracks, vo


def errors(ds, motions) -> tuple[float, float]:
    ref = ds.reference.T_enu_cam0
    m = drive_metrics(accumulate(ref[0], motions[1:]), ref)
    return m.relative_horizontal_error_pct, m.final_horizontal_error_pct


def batch_estimate(ds, motions, tracks, cfg: Config) -> tuple[float, float]:
    """The whole drive's offset from the zero-offset run, no prior: the information-weighted mean of
    every epoch's own estimate (stereovo.disparity_offset.two_view_offset) and its standard error."""
    vo = StereoOdometry(ds.rig, cfg)
    num = den = 0.0
    for m, tr in zip(motions, tracks):
        if not m.ok or tr is None:
            continue
        X_p, obs, prev, which = vo.observations(tr)
        est = vo.estimator.estimate(X_p, obs, np.concatenate([m.angles, m.T]), prev)
        if isinstance(est, str):
            continue
        d, info = epoch_offset(est.params, tr, which[est.inliers], ds.rig, 0.0)
        if info > 0:
            num, den = num + info * d, den + info
    return (num / den, 1.0 / np.sqrt(den)) if den > 0 else (float("nan"), float("inf"))


def fixed_offsets(ds, tracks) -> dict[float, tuple[float, float]]:
    """VO's errors with the offset fixed at each of FIXED, on the same tracks."""
    out = {}
    for d in FIXED:
        vo = StereoOdometry(ds.rig, config(False, d))
        t = ds.timestamps
        motions = [vo.motion_from_tracks(tr, k, float(t[k])) if tr is not None else vo.skip(k, float(t[k]), "bad frame")
                   for k, tr in enumerate(tracks)]  # fmt: skip
        out[d] = errors(ds, motions)
    return out


SUBSETS = {
    "left half": lambda X, prev, rig: prev[:, 0] < rig.u0,
    "right half": lambda X, prev, rig: prev[:, 0] >= rig.u0,
    "Z < 12 m": lambda X, prev, rig: X[:, 2] < 12.0,
    "12-25 m": lambda X, prev, rig: (X[:, 2] >= 12.0) & (X[:, 2] < 25.0),
    "Z > 25 m": lambda X, prev, rig: X[:, 2] >= 25.0,
}


def yaw_rate_by_subset(ds, motions, tracks, cfg: Config) -> dict[str, tuple[float, float, int]]:
    """Each epoch's motion fitted again from a subset of its points alone (left or right half of the
    image, near, middle or far), the offset as in the run: the subset's yaw rate minus the whole
    fit's (mrad/s, camera yaw about the down axis; mean, standard error, epochs). Unbiased subsets of
    one rigid scene agree; a disagreement is a bias that depends on where the points are."""
    from scipy.spatial.transform import Rotation

    from stereovo.motion import MotionEstimator, motion_from_estimate

    vo = StereoOdometry(ds.rig, cfg)
    out: dict[str, list[float]] = {k: [] for k in SUBSETS}
    for m, tr in zip(motions, tracks):
        if not m.ok or tr is None:
            continue
        X_p, obs, prev, _ = vo.observations(tr)
        whole = Rotation.from_matrix(m.T_c_p[:3, :3]).as_rotvec()[1]
        for name, select in SUBSETS.items():
            keep = select(X_p, prev, ds.rig)
            if keep.sum() < 15:
                continue
            est = MotionEstimator(ds.rig, cfg.motion).estimate(X_p[keep], obs[keep], None, prev[keep])
            if isinstance(est, str):
                continue
            part = Rotation.from_matrix(motion_from_estimate(0, 0.0, m.dt, est, 0).T_c_p[:3, :3]).as_rotvec()[1]
            out[name].append(-(part - whole) / m.dt * 1e3)  # the points' rotation is the camera's inverse
    return {k: (float(np.mean(v)), float(np.std(v) / np.sqrt(len(v))), len(v)) if v else (float("nan"),) * 2 + (0,)
            for k, v in out.items()}  # fmt: skip


def measure(label: str, path: Path, kitti_root: Path | None) -> dict:
    print(f"{label}: {path}")
    ds = open_dataset(path)
    off_motions, tracks, _ = front_end(ds, config(False))
    on_motions, _, vo = front_end(ds, config(True))
    res = {"drive": path.name, "frames": len(ds),
           "batch": batch_estimate(ds, off_motions, tracks, config(False)),
           "subsets": yaw_rate_by_subset(ds, off_motions, tracks, config(False)),
           "fixed": {str(d): e for d, e in fixed_offsets(ds, tracks).items()},
           "off": errors(ds, off_motions), "on": errors(ds, on_motions),
           "applied": [m.disparity_offset for m in on_motions[1:]],
           "final": vo.disparity_offset.estimate, "final_applied": vo.disparity_offset.delta,
           "sigma": vo.disparity_offset.sigma}  # fmt: skip
    if kitti_root is not None and label in LIBVISO2:
        from stereovo.scoring import eval_pose_file

        anchor = kitti_root / "anchors" / "libviso2" / LIBVISO2[label]
        if anchor.is_file():
            m = eval_pose_file(anchor, path)["estimate"]
            res["libviso2"] = (m.relative_horizontal_error_pct, m.final_horizontal_error_pct)
    return res


def cached_twin(scenario: str, profile: str) -> Path | None:
    """The newest twin drive the fidelity benchmark rendered (bench.fidelity), if any."""
    hits = sorted((cache_root() / "fidelity").glob(f"{scenario}-{profile}-*/*/*_sync"), key=lambda p: p.stat().st_mtime)
    return hits[-1] if hits else None


def markdown(results: dict) -> str:
    out = ["# The stereo disparity offset on the real KITTI extracts and the simulated drives", "",
           "Written by `python -m bench.disparity_offset` (module docstring: method; stereovo/disparity_offset.py: the estimator).",
           "The offset delta (px) is added to every right-image column before eq. 2 triangulates: a right camera yawed by psi",
           "against its calibration needs delta = fx psi (0.1 px = 0.14 mrad on KITTI). Errors: VO horizontal RMS / final",
           "horizontal error, per cent of the distance, against each drive's reference (OXTS poses, the odometry pose file,",
           "exact truth in simulation).", "",
           "## What the images say and what the reference says", "",
           "`whole drive`: every epoch's own estimate, information-weighted, no prior (+- its standard error; no reference); "
           "`online`: the default's running estimate at the end of the drive, and the value applied then (the estimate beyond "
           "the 0.03 px floor, else 0); then VO with the offset fixed at 0 (the previous default) and with the default, and "
           "libviso2 on the same frames.", "",
           "| drive | frames | whole drive (px) | online (px) | applied (px) | VO, offset 0 | VO, default | RMS ratio | libviso2 |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for label, r in results.items():
        lib = f"{r['libviso2'][0]:.3f} / {r['libviso2'][1]:.3f}" if "libviso2" in r else "n/a"
        out.append(f"| {label} | {r['frames']} | {r['batch'][0]:+.3f} +- {r['batch'][1]:.3f} | {r['final']:+.3f} +- {r['sigma']:.3f} | {r['final_applied']:+.3f} | "
                   f"{r['off'][0]:.3f} / {r['off'][1]:.3f} | {r['on'][0]:.3f} / {r['on'][1]:.3f} | {r['on'][0] / r['off'][0]:.2f} | {lib} |")  # fmt: skip
    out += ["", "## Sensitivity: VO with the offset fixed (RMS / final, per cent)", "",
            "| drive | " + " | ".join(f"{d:+.2f} px" for d in FIXED) + " |", "| --- | " + " | ".join("---:" for _ in FIXED) + " |"]
    for label, r in results.items():
        out.append(f"| {label} | " + " | ".join(f"{r['fixed'][str(d)][0]:.3f} / {r['fixed'][str(d)][1]:.3f}" for d in FIXED) + " |")
    out += ["", "## Where the points are: each epoch fitted from a subset of its points alone (offset 0)", "",
            "The subset's yaw rate minus the whole fit's, mrad/s (camera yaw about the down axis, + = right), mean +- standard "
            "error over the epochs. Subsets of one rigid scene seen without bias agree.", "",
            "| drive | " + " | ".join(SUBSETS) + " |", "| --- | " + " | ".join("---:" for _ in SUBSETS) + " |"]
    for label, r in results.items():
        out.append(f"| {label} | " + " | ".join(f"{r['subsets'][k][0]:+.2f} +- {r['subsets'][k][1]:.2f}" for k in SUBSETS) + " |")
    out += ["", "![the online estimate over each drive; RMS against a fixed offset](disparity_offset.png)", ""]
    return "\n".join(out)


def figure(path: Path, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for label, r in results.items():
        style = "-" if not label.startswith(("twin", "sim")) else ":"
        line, = a.plot(r["applied"], style, label=label)
        b.plot(FIXED, [r["fixed"][str(d)][0] / r["fixed"]["0.0"][0] for d in FIXED], style, color=line.get_color(),
               marker="o", label=label)  # fmt: skip
    a.set(xlabel="epoch", ylabel="disparity offset applied (px)", title="the default's offset over each drive")
    b.set(xlabel="fixed disparity offset (px)", ylabel="VO horizontal RMS / RMS at 0", title="what the reference says")
    a.grid(alpha=0.3), b.grid(alpha=0.3), b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--no-twins", action="store_true", help="leave out the twins and the scenario drives")
    args = ap.parse_args(argv)
    results = {}
    for label, path in extract_paths(args.kitti_root).items():
        results[label] = measure(label, path, args.kitti_root)
    if not args.no_twins:
        for label in list(results):
            for profile in ("clean", "kitti"):
                twin = cached_twin(TWINS[label], profile)
                if twin is not None:
                    results[f"twin of {label} ({profile})"] = measure(f"twin of {label}", twin, None)
        for label, path in scenario_drives().items():
            results[label] = measure(label, path, None)
    if not results:
        raise SystemExit(f"no extract under {args.kitti_root} and no cached drive")
    args.out.mkdir(parents=True, exist_ok=True)
    figure(args.out / "disparity_offset.png", results)
    write_results(args.out, "disparity_offset", {"written_by": "python -m bench.disparity_offset", "results": results},
                  markdown(results))  # fmt: skip


if __name__ == "__main__":
    main()
