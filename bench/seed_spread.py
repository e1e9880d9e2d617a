"""How much one run on a real extract says: VO's and VO+NHC's scores over RANSAC seeds.

The motion fit draws its RANSAC samples from ``[motion] seed``; a different draw can keep a
different inlier set in a few epochs, and the tracker's predictions carry that into the epochs after
it, so a single run's horizontal RMS / distance is one sample of a spread. For each shared extract
and each configuration (the default, and any TOML files given), VO over ``--seeds`` seeds, each
scored against the soundest reference (``bench.extracts``: the OXTS rates dead-reckoned with their
heading turned onto the record's velocity on raw drives, the ground truth from its first measured
frame turned by its raw drive's record on 00): mean, standard deviation and range, and the ratio of
each configuration's mean to the default's with the standard error of that ratio. A change whose
effect is within that error is not measured by one run.

Writes results/kitti/seed_spread.md and .json (each atomically).

    python -m bench.seed_spread [--seeds 6] [CONFIG.toml ...] [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import ANCHORS, argument_parser, extract_paths, sound_reference, turn_onto_velocity, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.evaluation import drive_metrics
from stereovo.geometry import inv_T
from stereovo.io import read_pose_file
from stereovo.pipeline import run, run_vo

ESTIMATORS = ("VO", "VO+NHC")


def one_run(path: Path, name: str, cfg: Config, kitti_root: Path) -> dict[str, float]:
    """VO and VO+NHC horizontal RMS / distance (%) of one run against the soundest reference."""
    ds = open_dataset(path)
    motions, _ = run_vo(ds, cfg, progress=False)
    first = sound_reference(ds)
    part = ds.limit(first) if first else ds
    turn_onto_velocity(name, part, kitti_root, first)
    r = run(part, cfg, progress=False, motions=motions[first:])
    ref = part.reference.T_enu_cam0
    out = {"VO": drive_metrics(r.T_enu_vo, ref).relative_horizontal_error_pct,
           "VO+NHC": drive_metrics(r.T_enu_vo_nhc, ref).relative_horizontal_error_pct}
    lib = kitti_root / "anchors" / "libviso2" / ANCHORS[name]
    if lib.is_file():  # libviso2's poses on the same frames, against the same reference (deterministic)
        T_lib = read_pose_file(lib)[0]
        out["libviso2"] = drive_metrics(ref[0] @ inv_T(T_lib[first]) @ T_lib[first:], ref).relative_horizontal_error_pct
    return out


def spread(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)), "min": float(v.min()), "max": float(v.max()), "runs": v.tolist()}


def ratio(a: dict, b: dict, n: int) -> tuple[float, float]:
    """mean_a / mean_b and its standard error (first order, the two sets of seeds independent)."""
    r = a["mean"] / b["mean"]
    return r, r * float(np.hypot(a["std"] / a["mean"], b["std"] / b["mean"])) / np.sqrt(n)


def markdown(rows: dict, seeds: int) -> str:
    L = ["# How much one run says: scores over RANSAC seeds", "",
         f"Written by `python -m bench.seed_spread` (module docstring: method). {seeds} seeds (`[motion] seed` 0-{seeds - 1}) per "
         "extract and configuration; horizontal RMS / distance (%) against the soundest reference (raw drives: OXTS rates "
         "dead-reckoned, heading turned onto the record's velocity; 00: ground truth from its first measured frame, turned); "
         "mean, standard deviation (range); then each configuration's mean over the default's, +- its standard error, and "
         "VO's mean over libviso2's on the same frames and reference.", "",
         "| extract | configuration | VO | VO+NHC | VO / default | VO+NHC / default | libviso2 | VO / libviso2 |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for drive, per_cfg in rows.items():
        base = per_cfg["default"]
        for cname, st in per_cfg.items():
            cells = [f"{st[e]['mean']:.3f} +- {st[e]['std']:.3f} ({st[e]['min']:.3f}-{st[e]['max']:.3f})" for e in ESTIMATORS]
            rel = ["" if cname == "default" else "{:.2f} +- {:.2f}".format(*ratio(st[e], base[e], seeds)) for e in ESTIMATORS]
            lib = st.get("libviso2")
            libs = ["n/a", "n/a"] if lib is None else [f"{lib:.3f}", f"{st['VO']['mean'] / lib:.2f}"]
            L.append(f"| {drive} | {cname} | {cells[0]} | {cells[1]} | {rel[0]} | {rel[1]} | {libs[0]} | {libs[1]} |")
    return "\n".join(L) + "\n"


def main() -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("configs", nargs="*", type=Path, help="TOML configurations to measure beside the default")
    args = ap.parse_args()
    if args.seeds < 2:
        raise SystemExit("--seeds must be at least 2 (a spread needs two runs)")
    configs = {"default": Config()} | {str(p): Config.from_toml(p) for p in args.configs}  # checked before any run
    paths = extract_paths(args.kitti_root)
    if not paths:
        raise SystemExit(f"no extracts under {args.kitti_root}")
    rows: dict = {}
    for name, path in paths.items():
        for cname, cfg in configs.items():
            runs = []
            for seed in range(args.seeds):
                cfg.motion.seed = seed
                runs.append(one_run(path, name, cfg, args.kitti_root))
            rows.setdefault(name, {})[cname] = {e: spread([r[e] for r in runs]) for e in ESTIMATORS}
            if "libviso2" in runs[0]:
                rows[name][cname]["libviso2"] = runs[0]["libviso2"]
            print(f"{name}, {cname}: VO {rows[name][cname]['VO']['mean']:.3f} +- {rows[name][cname]['VO']['std']:.3f} %", flush=True)
    write_results(args.out, "seed_spread", {"seeds": args.seeds, "extracts": rows}, markdown(rows, args.seeds))


if __name__ == "__main__":
    main()
