"""One-factor-at-a-time sweep of the VO front end's defaults on the real KITTI extracts, held out.

Each setting changes one key from the default; the front end runs on every extract and VO alone is
scored against the sounder of its references (``bench.extracts.sound_reference``; the recorded one
beside it) in horizontal RMS / distance and final error / distance, the project's metrics. A setting is chosen on the CHOOSE extracts (geometric mean of the RMS ratio to the
default) and reported on the HELD_OUT one, which plays no part in choosing: a change is worth a
default only where it helps on both (and on the simulated drives, checked separately). Each
extract and setting runs over ``--seeds`` RANSAC seeds (``[motion] seed``) and is scored by their mean:
one run's score spreads by 2 % on 0039 and 00 (``bench.seed_spread``), as much as most settings move
it, so each ratio carries its standard error over the seeds.

Writes results/kitti/sweep_vo.md and sweep_vo.json.

    python -m bench.sweep_vo_real [--seeds 3] [--kitti-root ../shared/kitti]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import argument_parser, extract_paths, sound_reference, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.evaluation import drive_metrics
from stereovo.odometry import accumulate
from stereovo.pipeline import run_vo

CHOOSE = ("raw 0039", "odometry 00")
HELD_OUT = ("raw 0005",)
SETTINGS: dict[str, tuple[str, str, object]] = {
    "default": ("", "", None),
    "klt_window 9": ("tracking", "klt_window", 9),
    "klt_window 15": ("tracking", "klt_window", 15),
    "klt_window 21": ("tracking", "klt_window", 21),
    "inlier_threshold 0.7 px": ("motion", "inlier_threshold", 0.7),
    "inlier_threshold 1.5 px": ("motion", "inlier_threshold", 1.5),
    "inlier_threshold 2 px": ("motion", "inlier_threshold", 2.0),
    "max_depth 40 m": ("motion", "max_depth", 40.0),
    "max_depth 200 m": ("motion", "max_depth", 200.0),
    "max_features 1500": ("tracking", "max_features", 1500),
    "circular_threshold 0.5 px": ("tracking", "circular_threshold", 0.5),
    "weighting identity": ("motion", "weighting", "identity"),
}


def score(path: Path, cfg: Config, seeds: int = 1) -> dict:
    """VO against the recorded reference and against the sounder one (``bench.extracts.sound_reference``):
    the mean over ``seeds`` RANSAC seeds of each figure, and ``rms_sd``, the sounder RMS's spread."""
    runs = []
    for seed in range(seeds):
        cfg.motion.seed = seed
        runs.append(one_score(path, cfg))
    out = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
    out["rms_sd"] = float(np.std([r["rms_pct"] for r in runs], ddof=1)) if seeds > 1 else float("nan")
    return out


def one_score(path: Path, cfg: Config) -> dict:
    ds = open_dataset(path)
    motions, _ = run_vo(ds, cfg, progress=False)
    ref = ds.reference.T_enu_cam0
    m = drive_metrics(accumulate(ref[0], motions[1:]), ref)
    first = sound_reference(ds)
    sound = ds.reference.T_enu_cam0[first:]
    s = drive_metrics(accumulate(sound[0], motions[first + 1:]), sound)
    return {"rms_pct": s.relative_horizontal_error_pct, "final_pct": s.final_horizontal_error_pct,
            "recorded_rms_pct": m.relative_horizontal_error_pct, "recorded_final_pct": m.final_horizontal_error_pct}


def geo(values: list[float]) -> float:
    return float(np.exp(np.mean(np.log(values))))


def ratio_se(rows: dict, setting: str, names: tuple[str, ...], seeds: int) -> float:
    """Standard error of the geometric-mean RMS ratio over ``names`` (first order; seeds independent)."""
    r, b = rows[setting], rows["default"]
    terms = [(r[n]["rms_sd"] / r[n]["rms_pct"]) ** 2 + (b[n]["rms_sd"] / b[n]["rms_pct"]) ** 2 for n in names if n in r]
    return float(np.sqrt(np.sum(terms) / seeds) / max(len(terms), 1)) if terms else float("nan")


def markdown(rows: dict[str, dict], names: list[str], seeds: int = 1) -> str:
    out = ["# VO front end: one-factor sweep on the real extracts", "",
           f"Written by `python -m bench.sweep_vo_real`. Chosen on {', '.join(CHOOSE)}; held out: {', '.join(HELD_OUT)}.",
           "Per extract: VO horizontal RMS / final error, per cent of the distance, against the sounder reference (raw "
           "drives: the OXTS rates dead-reckoned; odometry: from the first measured frame; `results/kitti/reference_error.md`), "
           "then in brackets the RMS against the recorded poses; ratios: sounder RMS over the default's"
           + (f"; every figure the mean over {seeds} RANSAC seeds, each ratio +- its standard error over them (a ratio within "
              "two of them of 1 is not a measured change)." if seeds > 1 else "."), "",
           "| setting | " + " | ".join(names) + " | chosen-on ratio | held-out ratio |",
           "| --- | " + " | ".join("---:" for _ in names) + " | ---: | ---: |"]
    base = rows["default"]
    for setting, r in rows.items():
        choose = geo([r[n]["rms_pct"] / base[n]["rms_pct"] for n in CHOOSE if n in r])
        held = geo([r[n]["rms_pct"] / base[n]["rms_pct"] for n in HELD_OUT if n in r])
        err = (lambda ns: "" if setting == "default" or seeds < 2 else f" +- {ratio_se(rows, setting, ns, seeds):.3f}")
        out.append(f"| {setting} | " + " | ".join(f"{r[n]['rms_pct']:.3f} / {r[n]['final_pct']:.3f} ({r[n]['recorded_rms_pct']:.3f})" for n in names)
                   + f" | {choose:.3f}{err(CHOOSE)} | {held:.3f}{err(HELD_OUT)} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--seeds", type=int, default=3, help="RANSAC seeds per extract and setting (their mean is scored)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("--seeds must be at least 1")
    paths = extract_paths(args.kitti_root)
    if not all(n in paths for n in CHOOSE + HELD_OUT):
        raise SystemExit(f"the sweep needs all three extracts under {args.kitti_root}")
    rows = {}
    for setting, (section, key, value) in SETTINGS.items():
        cfg = Config()
        if section:
            setattr(getattr(cfg, section), key, value)
        rows[setting] = {n: score(p, cfg, args.seeds) for n, p in paths.items()}
        print(setting, {n: round(v["rms_pct"], 3) for n, v in rows[setting].items()}, flush=True)
    write_results(args.out, "sweep_vo", {"seeds": args.seeds, "settings": rows}, markdown(rows, list(paths), args.seeds))


if __name__ == "__main__":
    main()
