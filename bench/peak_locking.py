"""Sub-pixel peak-locking: do the tracker's sub-pixel positions lean towards whole pixels?

A matcher that locks onto the pixel grid (a correlation peak fitted too narrowly, an interpolation
too smooth) makes the fractional parts of its measured disparities crowd towards 0 (or 0.5) where
a scene's disparities, spread over tens of pixels, give a uniform fractional part; its disparity
errors then swing with that fractional part by a fraction of a pixel, a depth error eq. 2 turns
into motion error. KLT iterates a bilinear interpolation, which may do it mildly.

Measured here on every stereo track the front end uses (the current pair's left-right disparity,
both ends from KLT, and the left image's flow where it moves by more than 3 px), on the real
extracts and on the rendered twins of raw 0039 (clean and kitti profile). The locking index is
|mean(exp(2 pi i f))| of the fractional parts f: 0 for uniform f, 1 for all on one phase; its
phase says where they crowd (0: whole pixels, 0.5: half pixels). Under uniform f its expected
size is about sqrt(pi / (4 n)) (n tracks; the same feature over several epochs is counted each
time, so this floor is optimistic). The amplitude of the pull is read from the density's first
harmonic: a density 1 + 2 L cos(2 pi (f - phase)) has index L.

Writes results/kitti/peak_locking.md, .json and .png.

    python -m bench.peak_locking [--kitti-root ../shared/kitti] [--no-twins]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import argument_parser, extract_paths, twin_drives, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.datasets.base import stream
from stereovo.odometry import StereoOdometry

#: flow shorter than this has a fractional part the scene itself makes non-uniform
MIN_FLOW_PX = 3.0
BINS = 20


def fractional_parts(ds) -> dict[str, np.ndarray]:
    """Fractional parts of the disparities and of the longer flows of every epoch's stereo tracks."""
    vo = StereoOdometry(ds.rig, Config(), overlap=False)
    disp, flow = [], []
    for frame in stream(ds):
        vo.step(frame)
        tr = vo.last_tracks
        if tr is None or len(tr) == 0:
            continue
        disp.append(tr.cur_left[:, 0].astype(float) - tr.cur_right[:, 0])
        f = (tr.cur_left - tr.prev_left).astype(float).ravel()
        flow.append(f[np.abs(f) > MIN_FLOW_PX])
    return {"disparity": np.mod(np.concatenate(disp), 1.0), "flow": np.mod(np.concatenate(flow), 1.0)}


def locking(f: np.ndarray) -> dict:
    """The locking index, its phase (where the parts crowd), the uniform floor, and the histogram."""
    z = np.exp(2j * np.pi * f).mean()
    return {"n": int(f.size), "index": float(abs(z)), "phase": float(np.mod(np.angle(z) / (2 * np.pi), 1.0)),
            "uniform_floor": float(np.sqrt(np.pi / (4 * max(f.size, 1)))),
            "histogram": np.histogram(f, bins=BINS, range=(0.0, 1.0))[0].tolist()}  # fmt: skip


def figure(path: Path, res: dict) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    centres = (np.arange(BINS) + 0.5) / BINS
    for ax, kind in zip(axes, ("disparity", "flow")):
        for label, r in res.items():
            h = np.asarray(r[kind]["histogram"], float)
            ax.plot(centres, h / h.mean(), marker=".", label=f"{label} (index {r[kind]['index']:.3f})")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel(f"fractional part of the {kind} (px)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("density / uniform")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--no-twins", action="store_true", help="the real extracts only")
    args = ap.parse_args()
    drives = dict(extract_paths(args.kitti_root))
    if not args.no_twins:
        drives |= twin_drives(args.kitti_root)
    if not drives:
        raise SystemExit(f"no KITTI extract under {args.kitti_root} and no twins: nothing to measure")
    res = {}
    for label, path in drives.items():
        print(f"{label}: {path}", flush=True)
        parts = fractional_parts(open_dataset(path))
        res[label] = {"drive": path.name, **{k: locking(v) for k, v in parts.items()}}
    text = ["# Sub-pixel peak-locking of the tracker", "",
            "Written by `python -m bench.peak_locking` (module docstring: method). Fractional parts of the "
            "stereo disparities and of the left image's flows longer than 3 px, over every epoch's stereo tracks. "
            "Index |mean(exp(2 pi i f))|: 0 uniform, 1 locked; phase 0 = whole pixels, 0.5 = half pixels; "
            "floor: the index's expected size for uniform parts (n counts a feature once per epoch).", "",
            "| drive | disparity: n | index | phase | floor | flow: n | index | phase | floor |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for label, r in res.items():
        d, f = r["disparity"], r["flow"]
        text.append(f"| {label} | {d['n']} | {d['index']:.4f} | {d['phase']:.2f} | {d['uniform_floor']:.4f} | "
                    f"{f['n']} | {f['index']:.4f} | {f['phase']:.2f} | {f['uniform_floor']:.4f} |")  # fmt: skip
    text += ["", "![histograms](peak_locking.png)"]
    args.out.mkdir(parents=True, exist_ok=True)
    figure(args.out / "peak_locking.png", res)
    write_results(args.out, "peak_locking", res, "\n".join(text) + "\n")


if __name__ == "__main__":
    main()
