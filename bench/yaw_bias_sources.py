"""Where VO's yaw-rate bias on a rendered straight comes from: the kitti profile's effects one by one.

On the long rendered routes at KITTI's size VO's yaw rate runs left of the truth on the straights
(results/sim-kitti/results.md: -0.09 to -0.17 mrad/s with the kitti profile, -0.04 to -0.13 with
clean images), the same sign as on every real 2011_09_26 drive. This benchmark renders one 900 m
straight at 9.4 m/s (KITTI's rectified 1242x375, one world seed) with the clean images, the kitti
profile, the kitti profile with one group of its effects switched off each, and the clean and kitti
images with each pixel integrated over its area (``supersample = 2``); runs the front end
with its defaults (and with the KLT window at 7 and 21 px on the clean and kitti images); and gives
VO's per-epoch rate errors against the exact truth (epochs 20 on): mean +- standard error (the
epochs' errors taken as independent; tracks live over several epochs, so the real uncertainty is
larger), spread, and the NEES of the motion under R_pnp.

    python -m bench.yaw_bias_sources [--drives drives/yaw-bias] [--out results]

Writes results/yaw_bias_sources.md and .json. Rendering takes about two minutes a variant here.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bench.extracts import REPO, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_error_statistics, motion_rates, pose_increment_rates
from stereovo.pipeline import run_vo

SIZE = "1242x375"
STRAIGHT = """name = "yaw_bias_straight"
description = "A 900 m straight at 9.4 m/s for bench.yaw_bias_sources"
seed = 41
drive = 41

[speed]
cruise = 9.4
initial = 9.4

[route]
segments = [
  { straight = 900 },
]

[realism]
"""
INTEGRATED = "%s, pixels integrated (2x2)"
#: variant -> [realism] lines (sim/sensor.py's fields)
VARIANTS: dict[str, list[str]] = {
    "clean": ['profile = "clean"'],
    "kitti": ['profile = "kitti"'],
    "kitti, no calibration error": ['profile = "kitti"', "right_rotation_mrad = [0.0, 0.0, 0.0]", "vertical_disparity_px = 0.0",
                                    "vertical_disparity_xy_px = 0.0"],
    "kitti, no rectification field": ['profile = "kitti"', "vertical_disparity_xy_px = 0.0"],
    "kitti, no shadows": ['profile = "kitti"', "shadows = false"],
    "kitti, no defocus": ['profile = "kitti"', "defocus_sigma_px = 0.0"],
    "kitti, no sensor noise": ['profile = "kitti"', "shot_noise = 0.0", "read_noise = 0.0", "prnu = 0.0", "dsnu = 0.0"],
    "kitti, no vignetting or gain mismatch": ['profile = "kitti"', "vignetting = 0.0", "gain_mismatch = 0.0"],
    "kitti, contrast 1": ['profile = "kitti"', "contrast = 1.0"],
    # not an effect off but one added: each pixel the mean of a 2x2 block rendered at twice the size
    # (sim/sensor.py, supersample), which takes the tracker's lock onto the pixel grid away
    INTEGRATED % "clean": ['profile = "clean"', "supersample = 2"],
    INTEGRATED % "kitti": ['profile = "kitti"', "supersample = 2"],
}
WINDOWS = {"clean": (7, 21), "kitti": (7, 21), INTEGRATED % "clean": (7, 21), INTEGRATED % "kitti": (7, 21)}
FIRST_EPOCH = 20
QUANTITIES = {"yaw_rate": 1e3, "pitch_rate": 1e3, "roll_rate": 1e3, "lateral_velocity": 1e3, "forward_speed": 1e3}


def render(variant: str, drives: Path) -> Path:
    """The variant's drive, rendered once into DRIVES/<slug> (kept between runs)."""
    slug = variant.replace(", ", "-").replace(" ", "_")
    root = drives / slug
    found = sorted(root.glob("*/*_sync"))
    if found:
        return found[0]
    root.mkdir(parents=True, exist_ok=True)
    scenario = root / "scenario.toml"
    scenario.write_text(STRAIGHT + "\n".join(VARIANTS[variant]) + "\n")
    print(f"rendering {variant} ...", flush=True)
    subprocess.run([sys.executable, "-m", "sim", str(scenario), "--out", str(root), "--size", SIZE, "--quiet"], check=True, cwd=REPO)
    return sorted(root.glob("*/*_sync"))[0]


def statistics(drive: Path, klt_window: int) -> dict:
    ds = open_dataset(drive)
    cfg = Config()
    cfg.tracking.klt_window = klt_window
    motions, _ = run_vo(ds, cfg, progress=False)
    rates, cov = motion_rates(motions)
    ref = pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps)
    s = motion_error_statistics(rates[FIRST_EPOCH:], ref[FIRST_EPOCH:], cov[FIRST_EPOCH:])
    out = {q: {k: s[q][k] * scale for k in ("mean", "sem", "std")} for q, scale in QUANTITIES.items()}
    out |= {"n": s["n"], "nees_mean": s["nees_mean"], "corr_lateral_yaw": s["corr_lateral_yaw"],
            "claimed_corr_lateral_yaw": s["claimed_corr_lateral_yaw"]}  # fmt: skip
    return out


def markdown(rows: dict[str, dict]) -> str:
    def pm(d):
        return f"{d['mean']:+.3f} +- {d['sem']:.3f}"

    lines = [
        "# VO's yaw-rate bias on a rendered straight: which part of the kitti profile makes it",
        "",
        "Written by `python -m bench.yaw_bias_sources` (module docstring: method). One 900 m straight at 9.4 m/s, 1242x375, "
        "world seed 41; VO's per-epoch rate errors against the exact truth from epoch 20 (mean +- standard error over the "
        "epochs; mrad/s, lateral velocity mm/s; yaw about the camera's down axis, + = right). The standard errors take the "
        "epochs as independent; a track lives over several epochs, so they understate the uncertainty (a 450 m straight "
        "of the same world seed, clean, gave -0.056 +- 0.030 mrad/s against +0.034 +- 0.021 over 900 m): differences "
        "between rows under about 0.05 mrad/s are not resolved.",
        "",
        "| images | KLT window (px) | yaw rate | pitch rate | roll rate | lateral velocity | yaw-rate std | NEES mean | lateral-yaw corr (R_pnp) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for key, r in rows.items():
        variant, window = key.rsplit(" @ ", 1)
        lines.append(f"| {variant} | {window} | {pm(r['yaw_rate'])} | {pm(r['pitch_rate'])} | {pm(r['roll_rate'])} | "
                     f"{pm(r['lateral_velocity'])} | {r['yaw_rate']['std']:.3f} | {r['nees_mean']:.1f} | "
                     f"{r['corr_lateral_yaw']:+.2f} ({r['claimed_corr_lateral_yaw']:+.2f}) |")  # fmt: skip
    base = {k.rsplit(" @ ", 1)[0]: v["yaw_rate"]["mean"] for k, v in rows.items() if k.endswith(f"@ {Config().tracking.klt_window}")}
    if "kitti" in base and "clean" in base:
        lines += ["", f"The kitti profile moves the yaw-rate bias by {base['kitti'] - base['clean']:+.3f} mrad/s against clean images. "
                  "Each row without one of its effects, against the full profile (+: that effect pushes the bias left):", ""]
        for v, b in base.items():
            if v.startswith("kitti, ") and v != INTEGRATED % "kitti":
                lines.append(f"- {v.removeprefix('kitti, ')}: {b - base['kitti']:+.3f} mrad/s")
    for profile in ("clean", "kitti"):
        if profile in base and INTEGRATED % profile in base:
            lines += ["", f"Integrating each pixel over a 2x2 block ({profile} images, supersample = 2, which takes away the "
                      f"tracker's lock onto the pixel grid) moves the bias by {base[INTEGRATED % profile] - base[profile]:+.3f} mrad/s."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=Path, default=REPO / "drives" / "yaw-bias", help="where the variants are rendered (kept)")
    ap.add_argument("--out", type=Path, default=REPO / "results")
    args = ap.parse_args(argv)
    default_window = Config().tracking.klt_window
    rows: dict[str, dict] = {}
    for variant in VARIANTS:
        drive = render(variant, args.drives)
        for window in (default_window, *WINDOWS.get(variant, ())):
            print(f"VO on {variant}, KLT window {window} px", flush=True)
            rows[f"{variant} @ {window}"] = statistics(drive, window)
    write_results(args.out, "yaw_bias_sources", rows, markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
