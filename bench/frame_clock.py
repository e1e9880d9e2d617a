"""When KITTI's frames were exposed: the recorded stamps against the frame clock (stereovo.clock).

A raw drive's ``image_00/timestamps.txt`` is stamped as each image arrives. If the exposures came at
those stamps, VO's translation per frame would follow their intervals and its speed (translation /
interval) would not; if they came evenly, the speed errs by -v / T per second of each interval's
deviation from the clock. Per raw extract, on one VO pass (default configuration; its geometry
does not use the frame times, only its rates do):

- the stamps: period, interval spread, lag-one correlation of the intervals (white arrival jitter:
  -0.5), offsets from the clock;
- VO's (and libviso2's) speed and yaw-rate errors against OXTS's velocities and gyros over the
  recorded intervals, one straight line through all stamps, and local lines of 11-81 frames (the
  window chosen on raw 0039, checked on raw 0005); the regression of the speed error on the
  recorded intervals' deviation from the clock (slope -v / T where the stamps are wrong, 0 where
  they are right), and on the right image's stamp minus the left's (``tau``) of the epoch's two
  pairs, which would show an exposure offset between the cameras;
- the OXTS reference's pose increments against its own velocities and gyros, divided by the image
  stamps' intervals (as before) and by the packets' own (``Reference.sample_times``);
- VO+NHC's horizontal RMS / distance against the sounder reference with the frames timed either way
  (VO's own trajectory does not depend on the clock);
- on the kitti-profile twins (``bench.fidelity``'s cache), whose stamps jitter about exposures the
  testbench knows: how near the clock comes to them, and VO's speed error against exact truth.

Writes results/kitti/frame_clock.md, .json and .png (each atomically).

    python -m bench.frame_clock [--no-twins] [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from bench.extracts import ANCHORS, argument_parser, extract_paths, write_results
from bench.vo_real import oxts_rates
from stereovo.clock import CLOCK_WINDOW, clock_jitter, frame_clock
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_rates, pose_increment_rates
from stereovo.evaluation import drive_metrics
from stereovo.io import read_pose_file, write_atomic
from stereovo.pipeline import run, run_vo

WINDOWS = (11, 21, 41, 81)
CHOSEN_ON, CHECKED_ON = "raw 0039", "raw 0005"


def clocks(recorded: np.ndarray) -> dict[str, np.ndarray]:
    """The candidate frame times: as recorded, one line through all, local lines of each window."""
    k = np.arange(len(recorded))
    out = {"recorded": recorded, "one line": np.polyval(np.polyfit(k, recorded, 1), k)}
    return out | {f"local line, {w} frames": frame_clock(recorded, w) for w in WINDOWS}


def retimed(motions: list, t: np.ndarray) -> list:
    """The same motions with their frame times (and so their rates) taken from ``t``."""
    return [dataclasses.replace(m, t=float(t[k]), dt=float(t[k] - t[k - 1]) if k else m.dt) for k, m in enumerate(motions)]


def fit(e: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients of e on [1, X] and their standard errors (finite rows only)."""
    ok = np.isfinite(e) & np.all(np.isfinite(X), axis=1)
    A = np.column_stack([np.ones(ok.sum()), X[ok]])
    c, *_ = np.linalg.lstsq(A, e[ok], rcond=None)
    r = e[ok] - A @ c
    cov = (r @ r / (ok.sum() - A.shape[1])) * np.linalg.inv(A.T @ A)
    return c, np.sqrt(np.diag(cov))


def stamp_statistics(t: np.ndarray) -> dict[str, float]:
    d = np.diff(t)
    x = d - d.mean()
    return {"period_ms": 1e3 * float(np.median(d)), "interval_std_ms": 1e3 * float(d.std()),
            "interval_range_ms": [1e3 * float(d.min()), 1e3 * float(d.max())], "lag1_correlation": float(x[1:] @ x[:-1] / (x @ x))}  # fmt: skip


def drive_row(name: str, path: Path, kitti_root: Path) -> dict:
    ds = open_dataset(path)
    rec, clk = ds.recorded_timestamps, ds.timestamps
    motions, _ = run_vo(ds, Config(), progress=False)
    ref = oxts_rates(ds)
    lib_T = read_pose_file(kitti_root / "anchors" / "libviso2" / ANCHORS[name])[0]
    right = path / "image_01" / "timestamps.txt"
    from stereovo.datasets.base import read_first_datetime, read_seconds

    tau = read_seconds(right, len(ds), "timestamps", read_first_datetime(path / "image_00" / "timestamps.txt")) - rec
    deviation = np.diff(rec, prepend=np.nan) - np.diff(clk, prepend=np.nan)
    X_dev = deviation[:, None]
    X_tau = np.column_stack([tau, np.roll(tau, 1)])  # the epoch's current and previous pair
    X_tau[0] = np.nan
    v = float(np.nanmean(ref[1:, 2]))
    row: dict = {"frames": len(ds), "mean_speed": v, "stamps": stamp_statistics(rec), "jitter": clock_jitter(rec, clk),
                 "right_minus_left_ms": [1e3 * float(tau.mean()), 1e3 * float(tau.std())], "clocks": {}}  # fmt: skip
    for cname, t in clocks(rec).items():
        ours = motion_rates(retimed(motions, t))[0]
        lib = pose_increment_rates(lib_T, t)
        entry = {}
        for who, est in (("ours", ours), ("libviso2", lib)):
            e = est - ref
            c_dev, s_dev = fit(e[:, 2], X_dev)
            c_tau, s_tau = fit(e[:, 2], X_tau)
            y_tau, ys_tau = fit(e[:, 4], X_tau)
            entry[who] = {"speed_mean": float(np.nanmean(e[:, 2])), "speed_std": float(np.nanstd(e[:, 2])),
                          "yaw_rate_std": float(np.nanstd(e[:, 4])),
                          "speed_on_deviation": [float(c_dev[1]), float(s_dev[1])],
                          "speed_on_tau": [[float(c_tau[i]), float(s_tau[i])] for i in (1, 2)],
                          "yaw_on_tau": [[float(y_tau[i]), float(ys_tau[i])] for i in (1, 2)]}  # fmt: skip
        row["clocks"][cname] = entry
    row["expected_slope"] = -v / float(np.median(np.diff(clk)))
    for label, t in (("image stamps' intervals", rec), ("packets' own intervals", ds.reference_timestamps)):
        e = pose_increment_rates(ds.reference.T_enu_cam0, t) - ref
        row.setdefault("reference", {})[label] = {q: float(np.nanstd(e[:, i])) for q, i in (("speed", 2), ("yaw_rate", 4), ("lateral", 0))}
    ds.use_reference("rates")
    for label, kind in (("recorded", "recorded"), ("clock", "smoothed")):
        ds.use_clock(kind)
        r = run(ds, Config(), progress=False, motions=retimed(motions, ds.timestamps))
        row.setdefault("vo_nhc_rms_pct", {})[label] = drive_metrics(r.T_enu_vo_nhc, ds.reference.T_enu_cam0).relative_horizontal_error_pct
        row.setdefault("vo_rms_pct", {})[label] = drive_metrics(r.T_enu_vo, ds.reference.T_enu_cam0).relative_horizontal_error_pct
    row["_series"] = {"offset_ms": (1e3 * (rec - clk)).tolist()}
    return row


TWINS = ("twin_2011_09_26_drive_0039", "twin_2011_09_26_drive_0005", "twin_odometry_00")


def twin_row(scenario: str, kitti_root: Path) -> dict:
    """A kitti-profile twin (``bench.fidelity``'s cache): its stamps jitter about exposures the testbench
    knows (its OXTS stamps, on one line): how near the clock comes to them, and VO's speed error
    spread against its exact truth on the stamps and on the clock."""
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    ds = open_dataset(render_twin(scenario, "kitti", kitti_root, cache_root() / "fidelity"))
    rec, clk, true = ds.recorded_timestamps, ds.timestamps, ds.oxts_timestamps
    motions, _ = run_vo(ds, Config(), progress=False)
    truth = pose_increment_rates(ds.reference.T_enu_cam0, true)
    out = {"frames": len(ds), "stamp_error_ms": 1e3 * float(np.std(rec - true)), "clock_error_ms": 1e3 * float(np.std(clk - true)),
           "stamp_interval_error_ms": 1e3 * float(np.std(np.diff(rec - true))), "clock_interval_error_ms": 1e3 * float(np.std(np.diff(clk - true)))}  # fmt: skip
    for label, t in (("recorded", rec), ("clock", clk), ("exposures", true)):
        out[f"speed_std_{label}"] = float(np.nanstd(motion_rates(retimed(motions, t))[0][:, 2] - truth[:, 2]))
    return out


def markdown(rows: dict[str, dict], twins: dict[str, dict] | None = None) -> str:
    L = ["# When KITTI's frames were exposed: recorded stamps against the frame clock", "",
         "Written by `python -m bench.frame_clock` (module docstring: method). One VO pass per raw extract (default "
         "configuration); its rates over each candidate clock against OXTS's velocities and gyros (`bench.vo_real`'s "
         f"`oxts_rates`). The clock's window is chosen on {CHOSEN_ON}, checked on {CHECKED_ON} "
         f"(`stereovo.clock.CLOCK_WINDOW` = {CLOCK_WINDOW} frames).", "",
         "## The stamps", "",
         "| extract | frames | mean speed (m/s) | period (ms) | interval sd (ms) | range (ms) | lag-1 corr. | stamp - clock sd / max (ms) | right - left stamp, mean / sd (ms) |",
         "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]  # fmt: skip
    for n, r in rows.items():
        s, j = r["stamps"], r["jitter"]
        L.append(f"| {n} | {r['frames']} | {r['mean_speed']:.2f} | {s['period_ms']:.2f} | {s['interval_std_ms']:.2f} | "
                 f"{s['interval_range_ms'][0]:.1f}-{s['interval_range_ms'][1]:.1f} | {s['lag1_correlation']:+.2f} | "
                 f"{1e3 * j['offset_std']:.2f} / {1e3 * j['offset_max']:.2f} | {r['right_minus_left_ms'][0]:+.2f} / {r['right_minus_left_ms'][1]:.2f} |")  # fmt: skip
    L += ["", "## VO's rates on each clock", "",
          "Speed error against OXTS's velocities: mean and standard deviation (mm/s); yaw-rate error sd (mrad/s); the speed "
          "error regressed on each recorded interval's deviation from the clock (mm/s per ms; -v / T, the stamps' own "
          "error, in the header), and on the right image's stamp minus the left's of the epoch's current and previous pair "
          "(mm/s per ms; an exposure offset between the cameras would move the speed with it).", ""]
    for n, r in rows.items():
        L += [f"### {n} (-v / T = {r['expected_slope']:+.1f} mm/s per ms)", "",
              "| clock | estimator | speed mean | speed sd | yaw-rate sd | speed on interval deviation | speed on tau (current, previous) | yaw rate on tau (mrad/s per ms) |",
              "| --- | --- | ---: | ---: | ---: | ---: | --- | --- |"]  # fmt: skip
        for c, entry in r["clocks"].items():
            for who, e in entry.items():
                dv, tv, yv = e["speed_on_deviation"], e["speed_on_tau"], e["yaw_on_tau"]
                L.append(f"| {c} | {who} | {1e3 * e['speed_mean']:+.1f} | {1e3 * e['speed_std']:.1f} | {1e3 * e['yaw_rate_std']:.2f} | "
                         f"{dv[0]:+.1f} +- {dv[1]:.1f} | {tv[0][0]:+.1f} +- {tv[0][1]:.1f}, {tv[1][0]:+.1f} +- {tv[1][1]:.1f} | "
                         f"{yv[0][0]:+.2f} +- {yv[0][1]:.2f}, {yv[1][0]:+.2f} +- {yv[1][1]:.2f} |")  # fmt: skip
        L.append("")
    L += ["## The OXTS reference's pose increments against its own velocities and gyros", "",
          "Standard deviation of the difference per epoch: the increments divided by the image stamps' intervals (as every "
          "table before this one did) and by the packets' own (`Reference.sample_times`, "
          "`StereoDataset.reference_timestamps`).", "",
          "| extract | divided by | speed (mm/s) | yaw rate (mrad/s) | lateral velocity (mm/s) |", "| --- | --- | ---: | ---: | ---: |"]
    for n, r in rows.items():
        for label, s in r["reference"].items():
            L.append(f"| {n} | {label} | {1e3 * s['speed']:.1f} | {1e3 * s['yaw_rate']:.2f} | {1e3 * s['lateral']:.1f} |")
    L += ["", "## Positions", "",
          "Horizontal RMS / distance (%) against the OXTS rates dead-reckoned, frames timed by the recorded stamps and by the "
          "clock (the same motions).", "", "| extract | VO, recorded | VO, clock | VO+NHC, recorded | VO+NHC, clock |",
          "| --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for n, r in rows.items():
        a, b = r["vo_rms_pct"], r["vo_nhc_rms_pct"]
        L.append(f"| {n} | {a['recorded']:.3f} | {a['clock']:.3f} | {b['recorded']:.3f} | {b['clock']:.3f} |")
    if twins:
        L += ["", "## The kitti twins: stamps jittered about known exposures", "",
              "The testbench exposes a twin's frames evenly and writes their instants to its OXTS stamps; the kitti profile "
              "jitters the image stamps about them (`timestamp_jitter_s`). Standard deviation of stamps and clock from the "
              "exposures (ms), of their intervals' errors, and VO's speed error spread against the exact truth (mm/s) over "
              "the stamps' intervals, the clock's and the exposures' own.", "",
              "| twin | frames | stamps - exposures | clock - exposures | interval error: stamps | clock | VO speed sd: stamps | clock | exposures |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
        for n, t in twins.items():
            L.append(f"| {n} | {t['frames']} | {t['stamp_error_ms']:.2f} | {t['clock_error_ms']:.2f} | {t['stamp_interval_error_ms']:.2f} | "
                     f"{t['clock_interval_error_ms']:.2f} | {1e3 * t['speed_std_recorded']:.1f} | {1e3 * t['speed_std_clock']:.1f} | "
                     f"{1e3 * t['speed_std_exposures']:.1f} |")  # fmt: skip
    return "\n".join(L) + "\n"


def figure(rows: dict[str, dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for n, r in rows.items():
        axes[0].plot(r["_series"]["offset_ms"], lw=0.9, label=n)
        names = list(r["clocks"])
        axes[1].plot(range(len(names)), [1e3 * r["clocks"][c]["ours"]["speed_std"] for c in names], "o-", label=n)
    axes[0].set(xlabel="frame", ylabel="recorded stamp - clock (ms)", title="arrival jitter of the left image's stamps")
    axes[1].set_xticks(range(len(names)), [c.replace("local line, ", "") for c in names], rotation=20, fontsize=8)
    axes[1].set(ylabel="VO speed error sd vs OXTS (mm/s)", title="VO's speed error on each clock")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    write_atomic(out / "frame_clock.png", lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)


def main() -> None:
    ap = argument_parser(__doc__)
    ap.add_argument("--no-twins", action="store_true", help="leave out the kitti twins (rendered on first use)")
    args = ap.parse_args()
    paths = {n: p for n, p in extract_paths(args.kitti_root).items() if n.startswith("raw")}
    if not paths:
        raise SystemExit(f"no raw extracts under {args.kitti_root}")
    rows = {n: drive_row(n, p, args.kitti_root) for n, p in sorted(paths.items(), key=lambda kv: kv[0] != CHOSEN_ON)}
    twins = {}
    if not args.no_twins:
        twins = {t: twin_row(t, args.kitti_root) for t in TWINS}
    figure(rows, args.out)
    payload = {n: {k: v for k, v in r.items() if k != "_series"} for n, r in rows.items()} | {"twins": twins}
    write_results(args.out, "frame_clock", payload, markdown(rows, twins))


if __name__ == "__main__":
    main()
