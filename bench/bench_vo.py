"""Speed and memory of the VO front end plus motion estimation (tracking + RANSAC/Gauss-Newton).

Counts PNG decoding. Runs on a KITTI extract at its own size (1241x376 / 1242x375) and on
1384x1032 frames: a simulated drive if one is given (``--sim-drive``), else the KITTI frames
resized to 1384x1032 with the rig scaled to match. Writes the ``vo`` section of
results/performance.md.

    python -m bench.bench_vo [--kitti ROOT] [--sim-drive DIR [--sim-frames 400]] [--laps 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from bench.perf_report import machine, peak_rss_mib, update_section
from stereovo.config import Config
from stereovo.datasets import StereoDataset, open_dataset
from stereovo.datasets.base import stream
from stereovo.errors import ImageError
from stereovo.odometry import StereoOdometry


def current_rss_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def one_pass(ds: StereoDataset, prefetch: int, cfg: Config | None, overlap: bool,
             opencv_threads: int | None = None) -> tuple[float, int]:  # fmt: skip
    """Seconds per frame of one pass over the dataset (a fresh odometry), and its failed epochs."""
    vo = StereoOdometry(ds.rig, cfg or Config(), overlap=overlap, opencv_threads=opencv_threads)
    failed = 0
    t0 = time.perf_counter()
    for item in stream(ds, prefetch=prefetch):
        if isinstance(item, ImageError):
            failed += 1
            continue
        m = vo.step(item)
        failed += m.status.value not in ("ok", "first")
    return (time.perf_counter() - t0) / len(ds), failed


def run_modes(ds: StereoDataset, laps: int, modes: list[tuple[int, Config | None, bool, int | None]]) -> list[dict]:
    """Frames/s of each mode (prefetch, configuration, overlap, OpenCV's pool while overlapping) over ``laps`` passes, the modes taken
    in turn within each lap so that a shared machine's drifting speed weighs on all alike; RSS after
    each pass."""
    times: list[list[float]] = [[] for _ in modes]
    rss: list[list[float]] = [[] for _ in modes]
    failed = [0] * len(modes)
    for _ in range(laps):
        for i, (prefetch, cfg, overlap, cv_threads) in enumerate(modes):
            t, f = one_pass(ds, prefetch, cfg, overlap, cv_threads)
            times[i].append(t)
            rss[i].append(current_rss_mib())
            failed[i] += f
    out = []
    for t, r, f in zip(times, rss, failed):
        per_frame = float(np.median(t))
        out.append({"frames": len(ds) * laps, "ms_per_frame": 1e3 * per_frame, "ms_range": (1e3 * min(t), 1e3 * max(t)),
                    "fps": 1.0 / per_frame, "rss_mib": r, "failed": f})  # fmt: skip
    return out


def stage_times(ds: StereoDataset, cfg: Config, frames: int = 100) -> dict[str, float]:
    """Where a frame's time goes (ms per frame, one pass, decoding inline, one thread): PNG decoding of
    the pair, Shi-Tomasi corners, the KLT passes, RANSAC + Gauss-Newton, the disparity offset's fit,
    and the rest (bucketing, checks, triangulation)."""
    import stereovo.odometry

    vo = StereoOdometry(ds.rig, cfg, overlap=False)
    spent = {"decode": 0.0, "corners": 0.0, "klt": 0.0, "motion": 0.0, "offset": 0.0}

    def timed(key, fn):
        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t

        return wrapper

    vo.tracker._detect = timed("corners", vo.tracker._detect)
    vo.tracker._klt = timed("klt", vo.tracker._klt)
    vo.estimator.estimate = timed("motion", vo.estimator.estimate)
    fit = stereovo.odometry.epoch_offset
    stereovo.odometry.epoch_offset = timed("offset", fit)
    n = min(frames, len(ds))
    t_all = time.perf_counter()
    try:
        for i in range(n):
            t = time.perf_counter()
            frame = ds[i]
            spent["decode"] += time.perf_counter() - t
            vo.step(frame)
    finally:
        stereovo.odometry.epoch_offset = fit
    total = time.perf_counter() - t_all
    out = {k: 1e3 * v / n for k, v in spent.items()}
    out["other"] = 1e3 * total / n - sum(out.values())
    out["total"] = 1e3 * total / n
    return out


def resized_copy(ds: StereoDataset, size: tuple[int, int], out: Path, frames: int) -> StereoDataset:
    """The first ``frames`` pairs resized to ``size`` and written as PNG, with the rig scaled to match."""
    w, h = size
    sx, sy = w / ds.rig.width, h / ds.rig.height
    left, right = [], []
    for i in range(min(frames, len(ds))):
        f = ds[i]
        for img, side, lst in ((f.left, "l", left), (f.right, "r", right)):
            p = out / f"{side}{i:06d}.png"
            cv2.imwrite(str(p), cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR))
            lst.append(p)
    rig = replace(ds.rig, fx=ds.rig.fx * sx, fy=ds.rig.fy * sy, u0=(ds.rig.u0 + 0.5) * sx - 0.5, v0=(ds.rig.v0 + 0.5) * sy - 0.5, width=w, height=h)
    return StereoDataset(out, rig, left, right, ds.timestamps[: len(left)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kitti", type=Path, default=Path(os.environ.get("STEREOVO_KITTI", Path(__file__).resolve().parents[2] / "shared" / "kitti")))
    ap.add_argument("--sim-drive", type=Path, default=None, help="a simulated drive (KITTI raw layout) at 1384x1032")
    ap.add_argument("--sim-frames", type=int, default=400, help="frames of the simulated drive to use (from its start)")
    ap.add_argument("--laps", type=int, default=3, help="passes over each sequence (memory must stay flat)")
    ap.add_argument("--no-write", action="store_true", help="print only; leave results/performance.md alone")
    args = ap.parse_args()

    load0 = os.getloadavg()[0]
    rows = []
    kitti_seq = args.kitti / "odometry" / "sequences" / "00"
    kitti_raw = args.kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0005_sync"
    sources = [("KITTI odometry 00", kitti_seq), ("KITTI raw 2011_09_26_drive_0005", kitti_raw)]
    datasets = [(name, open_dataset(p)) for name, p in sources if p.exists()]
    with tempfile.TemporaryDirectory() as tmp:
        if args.sim_drive is not None:
            sim = open_dataset(args.sim_drive)
            datasets.append(("simulated drive", sim.limit(0, min(args.sim_frames, len(sim)))))
        elif datasets:
            name, ds = datasets[0]
            datasets.append((f"{name} resized", resized_copy(ds, (1384, 1032), Path(tmp), 100)))
        whole = Config()
        whole.tracking.detect_in_free_cells_only = False
        centre = Config()
        centre.motion.rotation_from = "centre"
        stages = []
        for name, ds in datasets:
            size = f"{ds.rig.width}x{ds.rig.height}"
            pool = f"OpenCV's pool left at its {cv2.getNumThreads()} threads"
            modes = [(0, None, False, None, "decode inline, one thread"), (4, None, False, None, "decode on a prefetch thread"),
                     (4, None, True, None, f"prefetch; new corners found during the motion estimate; {pool} (default)"),
                     (4, None, True, 1, "the same with OpenCV's pool one thread while a step overlaps (opencv_threads = 1)"),
                     (4, whole, True, None, "default; corners searched over the whole image"),
                     (4, centre, True, None, 'default with [motion] rotation_from = "centre"')]  # fmt: skip
            for (*_, mode), r in zip(modes, run_modes(ds, args.laps, [m[:4] for m in modes])):
                rows.append((name, size, mode, r))
                print(f"{name:38s} {size:>10s} {mode:36s} {r['ms_per_frame']:7.1f} ms/frame {r['fps']:6.1f} frames/s "
                      f"RSS per lap {', '.join(f'{x:.0f}' for x in r['rss_mib'])} MiB  failed epochs {r['failed']}")
            st = stage_times(ds, Config())
            stages.append((name, size, st))
            print(f"{name:38s} {size:>10s} stages (ms/frame): " + ", ".join(f"{k} {v:.1f}" for k, v in st.items()))
    peak = peak_rss_mib()
    print(f"peak RSS {peak:.0f} MiB")
    if args.no_write:
        return
    lines = [
        "## VO front end + motion estimation (`python -m bench.bench_vo`)",
        "",
        f"Machine: {machine()}; load average at the start {load0:.2f} (the 2 cores may be shared). One process; PNG "
        f"decoding counted; median over {args.laps} passes of each sequence, the modes taken in turn in each pass.",
        "",
        "| sequence | size | threads | ms/frame | passes: fastest-slowest (ms) | frames/s | RSS after each pass (MiB) |",
        "| --- | --- | --- | ---: | ---: | ---: | --- |",
    ]
    for name, size, mode, r in rows:
        lo, hi = r["ms_range"]
        lines.append(f"| {name} | {size} | {mode} | {r['ms_per_frame']:.1f} | {lo:.1f}-{hi:.1f} | {r['fps']:.1f} | "
                     f"{', '.join(f'{x:.0f}' for x in r['rss_mib'])} |")  # fmt: skip
    lines += [
        "",
        "Where the time goes, default configuration, one pass with decoding inline on one thread (ms per frame):",
        "",
        "| sequence | size | PNG decoding (2 images) | Shi-Tomasi corners | KLT (4 passes) | RANSAC + Gauss-Newton | disparity-offset fit | other | total |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, size, st in stages:
        lines.append(f"| {name} | {size} | {st['decode']:.1f} | {st['corners']:.1f} | {st['klt']:.1f} | {st['motion']:.1f} | "
                     f"{st['offset']:.1f} | {st['other']:.1f} | {st['total']:.1f} |")  # fmt: skip
    lines += ["", f"Peak RSS of the benchmark process: {peak:.0f} MiB. Targets: >= 45 frames/s at KITTI size (the issue's: the speed before the "
              "disparity offset), >= 10 frames/s at 1384x1032; "
              "libviso2 measured on these machines: 35 ms/frame at 1242x375 with PNG decoding, 106 ms at 1384x1032."]
    print(f"wrote {update_section('vo', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
