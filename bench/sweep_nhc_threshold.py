"""Sweep NHC's yaw-rate gate threshold over Motion streams with references.

Without arguments: synthetic residential drives from ``stereovo.synthetic`` with a camera 1.1 m
ahead of the rear axle and a small white slip, so that NHC is violated in turns as on a car. With
arguments: cached Motion streams of rendered and KITTI drives with their references (the folders
that ``stereovo run`` and ``stereovo bench`` write); docs/filter.md holds both sweeps::

    PYTHONPATH=. python bench/sweep_nhc_threshold.py                      # synthetic
    PYTHONPATH=. python bench/sweep_nhc_threshold.py run1.pkl run2.pkl    # cached streams
    PYTHONPATH=. python bench/sweep_nhc_threshold.py runs/bench-sim/*      # `stereovo run` folders

A cached stream is a pickle of ``(name, motions, reference)``: ``motions`` a list of
``stereovo.types.Motion`` (one per frame, FIRST at frame 0; or one per frame after the first) and
``reference`` a ``stereovo.reference.Reference`` of the same drive. The filter starts at the
reference's first pose (the paper assumes it known). Prints relative horizontal error (horizontal
RMS / distance, the paper's Table 4 metric) per threshold, for VO alone and VO+NHC.
"""

from __future__ import annotations

import argparse
import copy
import math
import pickle
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stereovo.config import Config
from stereovo.filter import run_filter
from stereovo.reference import Reference
from stereovo.synthetic import CAMERA_HEIGHT, VONoise, horizontal_errors, make_drive, rms, straight, turn
from stereovo.types import Motion

DEFAULT_THRESHOLDS = (0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2, 0.3, math.inf)
Stream = tuple[str, list[Motion], Reference]


def residential_route(variant: int) -> list:
    """Straights, 90-degree junction turns and gentle curves, about 1.3 km."""
    sign = 1.0 if variant % 2 == 0 else -1.0
    return [
        straight(150, 10), turn(sign * np.pi / 2, 0.30, 6), straight(200, 11), turn(0.4, 0.03, 10),
        straight(100, 9), turn(-sign * np.pi / 2, 0.25, 6), straight(250, 12), turn(-0.3, 0.06, 10),
        straight(150, 10), turn(sign * np.pi / 2, 0.35, 5), straight(100, 8), turn(0.2, 0.015, 9),
        straight(120, 10),
    ]  # fmt: skip


def synthetic_streams(seeds: Sequence[int] = (0, 1, 2), camera_forward: float = 1.1, slip_sigma: float = 0.02) -> list[Stream]:
    out = []
    for s in seeds:
        d = make_drive(residential_route(s), VONoise(sigma_px=1.0, seed=s), camera_forward=camera_forward,
                       slip_sigma=slip_sigma, wobble=0.005)  # fmt: skip
        out.append((f"synthetic-{s}", d.motions, d.reference))
    return out


def load_stream(path: Path) -> Stream:
    """A pickled stream, or a results folder of ``stereovo run`` (motions.npz + metrics.json naming the drive)."""
    if path.is_dir():
        import json

        from stereovo.datasets import open_dataset
        from stereovo.io import load_motions

        try:
            drive = json.loads((path / "metrics.json").read_text())["meta"]["drive"]
        except (OSError, KeyError, ValueError) as exc:
            raise SystemExit(f"{path}: not a results folder of `stereovo run` ({exc})") from exc
        return path.name, load_motions(path / "motions.npz"), open_dataset(drive).reference
    try:
        name, motions, reference = pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, ValueError, TypeError) as exc:
        raise SystemExit(f"{path}: not a pickled (name, motions, reference) stream: {exc}") from exc
    return name, motions, reference


def distance(reference: Reference) -> float:
    p = reference.T_enu_cam0[:, :2, 3]
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def relative_errors(stream: Stream, cfg: Config) -> tuple[float, float, float]:
    """(VO, VO+NHC) horizontal RMS / distance in %, and the fraction of epochs NHC was applied."""
    name, motions, ref = stream
    run = run_filter(ref.T_ecef_cam0[0], motions, cfg)
    T_vo, T_nhc = run.T_ecef_cam0_vo, run.T_ecef_cam0_vo_nhc
    if len(T_vo) == len(ref) - 1:  # no FIRST motion: prepend the start
        T_vo = np.concatenate([ref.T_ecef_cam0[:1], T_vo])
        T_nhc = np.concatenate([ref.T_ecef_cam0[:1], T_nhc])
    if len(T_vo) != len(ref):
        raise SystemExit(f"{name}: {len(motions)} motions for {len(ref)} reference poses")
    dist = distance(ref)
    return (100 * rms(horizontal_errors(T_vo, ref)) / dist, 100 * rms(horizontal_errors(T_nhc, ref)) / dist,
            float(np.mean(run.nhc_applied)))  # fmt: skip


def sweep(streams: Sequence[Stream], thresholds: Sequence[float] = DEFAULT_THRESHOLDS, base: Config | None = None) -> list[dict]:
    """One row per threshold: mean relative horizontal error over the streams, VO and VO+NHC."""
    rows = []
    for thr in thresholds:
        cfg = copy.deepcopy(base or Config())
        cfg.nhc.yaw_rate_threshold = thr
        res = np.array([relative_errors(s, cfg) for s in streams])
        rows.append({"threshold": thr, "vo": res[:, 0].mean(), "vo_nhc": res[:, 1].mean(), "nhc_on": res[:, 2].mean(),
                     "per_stream": res[:, 1].tolist()})  # fmt: skip
    return rows


def table(rows: list[dict], title: str) -> str:
    lines = [f"### {title}", "", "| threshold (rad/s) | VO (%) | VO+NHC (%) | NHC applied |", "| --- | --- | --- | --- |"]
    best = min(rows, key=lambda r: r["vo_nhc"])
    for r in rows:
        mark = " **best**" if r is best else ""
        lines.append(f"| {r['threshold']:g} | {r['vo']:.3f} | {r['vo_nhc']:.3f}{mark} | {100 * r['nhc_on']:.0f} % |")
    return "\n".join(lines)


SYNTHETIC_SCENARIOS = {  # name: (camera ahead of the rear axle (m), white lateral slip (m/s))
    "NHC exact on straights (camera at the rear axle, no slip)": (0.0, 0.0),
    "camera 1.1 m ahead of the rear axle": (1.1, 0.0),
    "camera 1.1 m ahead, white slip 0.02 m/s": (1.1, 0.02),
}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("streams", nargs="*", type=Path, help="pickled (name, motions, reference) streams or `stereovo run` folders")
    ap.add_argument("--thresholds", type=float, nargs="*", default=list(DEFAULT_THRESHOLDS))
    ap.add_argument("--seeds", type=int, default=4, help="synthetic drives per scenario")
    ap.add_argument("--rear-axle", action="store_true", help="also sweep NHC at the rear axle, mid-interval")
    ap.add_argument("--lever-arm", type=float, nargs=3, default=None,
                    help="camera -> rear axle (camera frame, m) for --rear-axle with cached streams")
    args = ap.parse_args(argv)
    if args.streams:
        sets = {"cached streams": ([load_stream(p) for p in args.streams], tuple(args.lever_arm or (0.0, 1.65, -1.1)))}
    else:
        sets = {name: (synthetic_streams(range(args.seeds), fw, slip), (0.0, CAMERA_HEIGHT, -fw))
                for name, (fw, slip) in SYNTHETIC_SCENARIOS.items()}  # fmt: skip
    for name, (streams, lever_arm) in sets.items():
        print(table(sweep(streams, args.thresholds), f"{name}: paper's NHC at the camera ({len(streams)} drives)"))
        print()
        if args.rear_axle:
            cfg = Config()
            cfg.nhc.lever_arm = lever_arm
            cfg.nhc.mid_interval = True
            cfg.nhc.gate_previous = True
            print(table(sweep(streams, args.thresholds, cfg),
                        f"{name}: NHC at the rear axle, mid-interval, gate on the previous epoch (beyond the paper)"))
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
