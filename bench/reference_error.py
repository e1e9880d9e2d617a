"""How much of the score on the real extracts is the reference's own error, and the scores without it.

On 70-190 m the errors being scored (ours and libviso2's, 0.5-2.5 % of the distance) are the size of
the reference's own. Two references are checked against what the same record or drive says itself:

- raw drives: the delay of the OXTS record's rates against the images (and its own poses), then
  the record's positions and heading against its own velocities and gyros, taken that late and
  dead-reckoned (``stereovo.reference.oxts_consistency``); both VOs are then scored against the
  recorded poses (the project's reference) and against the dead-reckoned one
  (``Reference.from_oxts_rates``);
- odometry sequence 00: a start of the ground truth at constant velocity
  (``stereovo.reference.constant_velocity_prefix``), set against the whole drive's OXTS velocities
  (``reference/oxts/2011_10_03_drive_0027`` in the KITTI folder, where present: sequence 00 is that
  raw drive from its first frame); both VOs scored from frame 0 and from the first measured frame.

Writes results/kitti/reference_error.md, .json and .png.

    python -m bench.reference_error [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import ODOMETRY_RAW, argument_parser, extracts_with_libviso2, write_results
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.evaluation import drive_metrics
from stereovo.geometry import inv_T
from stereovo.io import read_pose_file
from stereovo.odometry import accumulate
from stereovo.pipeline import run_filter_enu, run_vo, start_velocity
from stereovo.reference import (OXTS_FIELDS, OXTS_RATE_DELAY, Reference, constant_velocity_prefix,
                                first_measured_frame, oxts_consistency, read_oxts_folder, velocity_heading_offset)  # fmt: skip



def started_on(ref: Reference, t: np.ndarray, motions: list, T_lib: np.ndarray | None = None,
               first: int = 0) -> tuple[Reference, dict[str, np.ndarray]]:  # fmt: skip
    """The reference from frame ``first`` on, and VO, VO+NHC (and libviso2, given its poses) started
    on its pose there, VO+NHC at its velocity there."""
    part = Reference(ref.T_enu_cam0[first:], ref.lla0, ref.source)
    v0, w0 = start_velocity(part, t[first:])
    kept = motions[first:]
    T = {"VO": accumulate(part.T_enu_cam0[0], kept[1:]), "VO+NHC": run_filter_enu(kept, part, v0, w0, Config())[0]}
    if T_lib is not None:
        T["libviso2"] = part.T_enu_cam0[0] @ inv_T(T_lib[first]) @ T_lib[first:]
    return part, T


def scores(ref: Reference, t: np.ndarray, motions: list, T_lib: np.ndarray, first: int = 0) -> dict[str, dict]:
    """VO, VO+NHC and libviso2 against ``ref`` from frame ``first`` on (:func:`started_on`): horizontal
    RMS and final error, per cent of the distance."""
    part, T = started_on(ref, t, motions, T_lib, first)
    out = {}
    for name, T_name in T.items():
        m = drive_metrics(T_name, part.T_enu_cam0)
        out[name] = {"rms_pct": m.relative_horizontal_error_pct, "final_pct": m.final_horizontal_error_pct,
                     "distance_m": m.distance_m}  # fmt: skip
    return out


#: s: the delays tried between the OXTS gyro and the images' heading rate
DELAYS = np.round(np.arange(-0.1, 0.1001, 0.005), 3)


def rate_delay(t: np.ndarray, rates: dict[str, np.ndarray], wu: np.ndarray, first: int = 0) -> dict[str, dict]:
    """For each heading-rate series (intervals of t), the delay of the gyro's up rate ``wu`` (per
    packet) that fits it best: the RMS of rate minus wu at the interval's midpoint plus the delay
    (and that RMS at every delay of DELAYS, for the figure)."""
    mid = 0.5 * (t[1:] + t[:-1])[first:]
    out = {}
    for name, r in rates.items():
        rms = np.array([np.sqrt(np.mean((r[first:] - np.interp(mid + d, t, wu)) ** 2)) for d in DELAYS])
        out[name] = {"best_delay_s": float(DELAYS[int(np.argmin(rms))]), "rms_at_best_mrad_s": 1e3 * float(rms.min()),
                     "rms_at_zero_mrad_s": 1e3 * float(rms[np.argmin(np.abs(DELAYS))]),
                     "rms_mrad_s": [1e3 * float(v) for v in rms]}  # fmt: skip
    return out


def heading(T: np.ndarray) -> np.ndarray:
    """Camera 0's heading (rad, unwrapped): its z axis in the ENU plane, from east."""
    z = T[:, :3, 2]
    return np.unwrap(np.arctan2(z[:, 1], z[:, 0]))


def heading_rates(T: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each interval's mean rate (rad/s) of camera 0's heading."""
    return np.diff(heading(T)) / np.diff(t)


def speeds(T: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / np.diff(t)


def raw_row(name: str, path: Path, lib_path: Path) -> dict:
    ds = open_dataset(path)
    t = np.asarray(ds.recorded_timestamps, float)  # the references' clock (stereovo.clock: not VO's)
    motions, _ = run_vo(ds, Config(), progress=False)
    T_lib = read_pose_file(lib_path)[0]
    dr = Reference.from_oxts_rates(ds.oxts, t, ds.T_cam0_imu, delay=ds.oxts_rate_delay)
    rec = ds.reference.T_enu_cam0
    on = {ref_name: (R, accumulate(R[0], motions[1:]), R[0] @ T_lib)  # reference, our VO and libviso2 started on it
          for ref_name, R in (("recorded", rec), ("dead-reckoned", dr.T_enu_cam0))}
    _, T_vo, T_l = on["recorded"]
    series = {"our VO": heading_rates(T_vo, t), "libviso2": heading_rates(T_l, t), "recorded heading": heading_rates(rec, t)}
    against = {"recorded poses": scores(ds.reference, t, motions, T_lib),
               "record's rates, dead-reckoned": scores(dr, t, motions, T_lib)}
    slip = velocity_heading_offset(ds.oxts)
    if slip is not None:
        against[f"rates, heading turned onto the velocity ({np.degrees(slip[0]):+.2f} deg)"] = scores(dr.turned(slip[0]), t, motions, T_lib)
    return {"frames": len(ds), "consistency": oxts_consistency(ds.oxts, t, ds.oxts_rate_delay),
            "rate_delay": rate_delay(t, series, ds.oxts[:, OXTS_FIELDS.index("wu")]),
            "velocity_from_heading": None if slip is None else {"deg": float(np.degrees(slip[0])), "epochs": slip[2]},
            "against": against,
            "_plot": {"recorded": rec[:, :2, 3], "dead-reckoned": dr.T_enu_cam0[:, :2, 3],
                      "VO": on["dead-reckoned"][1][:, :2, 3]},
            "_heading": {f"{who} vs {ref_name}": 1e3 * (heading(T) - heading(R))
                         for ref_name, (R, T_vo_r, T_l_r) in on.items()
                         for who, T in (("our VO", T_vo_r), ("libviso2", T_l_r))}}  # fmt: skip


def odometry_row(name: str, path: Path, lib_path: Path, oxts_dir: Path | None) -> dict:
    ds = open_dataset(path)
    t = np.asarray(ds.recorded_timestamps, float)  # the references' clock (stereovo.clock: not VO's)
    motions, _ = run_vo(ds, Config(), progress=False)
    T_lib = read_pose_file(lib_path)[0]
    T_ref = ds.reference.T_enu_cam0
    n = constant_velocity_prefix(T_ref, t)
    first = first_measured_frame(T_ref, t)  # increments 0..n-1 extrapolated: frame n is the first measured pose
    row = {"frames": len(ds), "constant_velocity_increments": n, "first_measured_frame": first,
           "against": {"ground truth from frame 0": scores(ds.reference, t, motions, T_lib)}}
    if first:
        row["against"][f"ground truth from frame {first}"] = scores(ds.reference, t, motions, T_lib, first)
    plot = {"ground truth": speeds(T_ref, t), "VO": speeds(accumulate(T_ref[0], motions[1:]), t),
            "libviso2": speeds(T_lib, t)}
    if oxts_dir is not None and oxts_dir.is_dir():
        pk = read_oxts_folder(oxts_dir)[: len(ds)]
        v = np.linalg.norm(pk[:, [OXTS_FIELDS.index(k) for k in ("ve", "vn", "vu")]], axis=1)
        v_mid = 0.5 * (v[1:] + v[:-1])  # each interval's mean, as the pose increments
        gt = plot["ground truth"]
        row["oxts"] = {"drive": oxts_dir.name,
                       "gt_minus_oxts_speed_prefix_mps": float(np.mean(gt[:n] - v_mid[:n])) if first else None,
                       "gt_minus_oxts_speed_rest_mps": float(np.mean(gt[n:] - v_mid[n:])),
                       "vo_minus_oxts_speed_prefix_mps": float(np.mean(plot["VO"][:n] - v_mid[:n])) if first else None,
                       "gt_path_m": float(np.sum(gt * np.diff(t))), "oxts_path_m": float(np.sum(v_mid * np.diff(t)))}  # fmt: skip
        plot["OXTS velocity"] = v_mid
        series = {"our VO": heading_rates(accumulate(T_ref[0], motions[1:]), t),
                  "libviso2": heading_rates(T_ref[0] @ T_lib, t), "ground truth": heading_rates(T_ref, t)}  # fmt: skip
        row["rate_delay"] = rate_delay(t, series, pk[:, OXTS_FIELDS.index("wu")], first)  # after the extrapolated start
        # the ground truth is the OXTS poses through the day's calibration: its heading carries the
        # record's, which over these frames points away from the record's own velocity (a car does not
        # crab): the ground truth turned by that angle, from the first measured frame
        slip = velocity_heading_offset(pk[first:])
        row["velocity_from_heading"] = None if slip is None else {"deg": float(np.degrees(slip[0])), "epochs": slip[2]}
        if slip is not None:
            row["against"][f"ground truth from frame {first}, heading turned onto the velocity ({np.degrees(slip[0]):+.2f} deg)"] = \
                scores(ds.reference.turned(slip[0]), t, motions, T_lib, first)
    row["_plot"] = plot
    return row


def markdown(rows: dict[str, dict]) -> str:
    out = ["# The references' own error on the real extracts", "",
           "Written by `python -m bench.reference_error`. Per cent of the reference's distance: horizontal RMS / final "
           "horizontal error, each estimator started on the reference's pose (VO+NHC at its velocity) at the first "
           "frame scored; ratios: ours over libviso2's RMS, VO+NHC over VO's RMS.", ""]  # fmt: skip
    raw = {k: r for k, r in rows.items() if "consistency" in r}
    if raw:
        out += ["## Raw drives: the OXTS record's positions and heading against its own rates", "",
                "| extract | path from positions (m) | from velocities (m) | position gap, end / largest (m) | "
                "heading minus gyro-integrated, first packet / RMS (mrad) |",
                "| --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
        for k, r in raw.items():
            c = r["consistency"]
            out.append(f"| {k} | {c['path_from_positions_m']:.2f} | {c['path_from_velocities_m']:.2f} | "
                       f"{c['gap_final_m']:.2f} / {c['gap_max_m']:.2f} | {c['heading_first_mrad']:+.1f} / {c['heading_rms_mrad']:.1f} |")  # fmt: skip
        out.append("")
    odo = {k: r for k, r in rows.items() if "constant_velocity_increments" in r}
    for k, r in odo.items():
        n, extrapolated = r["constant_velocity_increments"], r["first_measured_frame"] > 0
        out += [f"## {k}: the ground truth's start", "",
                f"The first {n} increments of the ground truth keep one speed and one turn rate (within 0.01 m/s and "
                f"1 mrad/s): extrapolated, not measured." if extrapolated else "No extrapolated start found."]  # fmt: skip
        o = r.get("oxts")
        if o and extrapolated:
            out.append(f"Against the drive's own OXTS velocities ({o['drive']}): ground truth minus OXTS speed "
                       f"{o['gt_minus_oxts_speed_prefix_mps']:+.3f} m/s over those increments, "
                       f"{o['gt_minus_oxts_speed_rest_mps']:+.3f} m/s after them; our VO minus OXTS "
                       f"{o['vo_minus_oxts_speed_prefix_mps']:+.3f} m/s over them. Path: ground truth "
                       f"{o['gt_path_m']:.2f} m, OXTS velocities {o['oxts_path_m']:.2f} m.")  # fmt: skip
        out.append("")
    delayed = {k: r["rate_delay"] for k, r in rows.items() if "rate_delay" in r}
    if delayed:
        out += ["## The OXTS rates' delay", "",
                "The heading rate of each interval against the gyro's up rate wu taken at the interval's midpoint plus a "
                "delay (-0.1 to +0.1 s in 5 ms steps): the best delay, and the RMS of the difference there and at no delay "
                "(mrad/s). The record's rates lag its poses and the images alike; `stereovo.reference.OXTS_RATE_DELAY` "
                f"({OXTS_RATE_DELAY * 1e3:.0f} ms) was set from raw 0039 and 0005 and checked on sequence 00 (after its "
                "extrapolated start).", "",
                "| extract | heading of | best delay (ms) | RMS there | RMS at no delay |", "| --- | --- | ---: | ---: | ---: |"]  # fmt: skip
        for k, d in delayed.items():
            for name, v in d.items():
                out.append(f"| {k} | {name} | {1e3 * v['best_delay_s']:.0f} | {v['rms_at_best_mrad_s']:.2f} | {v['rms_at_zero_mrad_s']:.2f} |")
        out.append("")
    slips = {k: r.get("velocity_from_heading") for k, r in rows.items() if "velocity_from_heading" in r}
    if slips:
        out += ["## The record's velocity against its own heading", "",
                "The angle beta of `v_left / vf = x wu / vf + beta` over the extract's gentle packets (above 2 m/s, lateral "
                "acceleration below 1 m/s^2; `stereovo.reference.velocity_heading_offset`, vl read with KITTI's sign, "
                "`oxts_lateral.md`). A car does not crab: over the whole shared drives beta is within 0.08 degrees of zero "
                "on six of seven, so an extract's beta far from it is the record's heading error there, which every "
                "reference built on the record's heading carries (the ground truth too). The `heading turned onto the "
                "velocity` rows below take it out (`Reference.turned`, positions kept); 20 gentle packets at least.", "",
                "| extract | beta (deg) | gentle packets |", "| --- | ---: | ---: |"]  # fmt: skip
        for k, v in slips.items():
            out.append(f"| {k} | {v['deg']:+.3f} | {v['epochs']} |" if v else f"| {k} | n/a | fewer than 20 |")
        out.append("")
    out += ["## Scores against each reference", "",
            "| extract | reference | distance (m) | our VO | our VO+NHC | libviso2 | VO / libviso2 | VO+NHC / VO |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for k, r in rows.items():
        for ref_name, s in r["against"].items():
            vo, nhc, lib = s["VO"], s["VO+NHC"], s["libviso2"]
            out.append(f"| {k} | {ref_name} | {vo['distance_m']:.1f} | {vo['rms_pct']:.3f} / {vo['final_pct']:.3f} | "
                       f"{nhc['rms_pct']:.3f} / {nhc['final_pct']:.3f} | {lib['rms_pct']:.3f} / {lib['final_pct']:.3f} | "
                       f"{vo['rms_pct'] / lib['rms_pct']:.2f} | {nhc['rms_pct'] / vo['rms_pct']:.2f} |")  # fmt: skip
    return "\n".join(out) + "\n"


def figure(path: Path, rows: dict[str, dict]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5 * len(rows), 9.0))
    FigureCanvasAgg(fig)
    for i, (k, r) in enumerate(rows.items()):
        ax = fig.add_subplot(2, len(rows), i + 1)
        p = r["_plot"]
        if "consistency" in r:
            for name, xy in p.items():
                ax.plot(xy[:, 0], xy[:, 1], label=name)
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_aspect("equal", adjustable="datalim")
        else:
            for name, v in p.items():
                ax.plot(np.arange(1, len(v) + 1), v, label=name)
            ax.set_xlabel("frame")
            ax.set_ylabel("speed (m/s)")
        ax.set_title(k)
        ax.legend(fontsize=8)
    raw = [(k, r) for k, r in rows.items() if "_heading" in r]
    for i, (k, r) in enumerate(raw[: len(rows) - 1]):
        ax = fig.add_subplot(2, len(rows), len(rows) + i + 1)
        for name, e in r["_heading"].items():
            ax.plot(e, label=name, ls="-" if "dead" in name else "--")
        ax.set_xlabel("frame")
        ax.set_ylabel("heading error (mrad)")
        ax.set_title(f"{k}: heading against each reference")
        ax.legend(fontsize=8)
    ax = fig.add_subplot(2, len(rows), 2 * len(rows))
    for k, r in rows.items():
        if "rate_delay" in r:
            ax.plot(1e3 * DELAYS, r["rate_delay"]["our VO"]["rms_mrad_s"], label=k)
    ax.axvline(1e3 * OXTS_RATE_DELAY, color="grey", lw=0.8)
    ax.set_xlabel("gyro taken this late (ms)")
    ax.set_ylabel("our VO's heading rate minus gyro, RMS (mrad/s)")
    ax.set_title("the OXTS rates' delay")
    ax.legend(fontsize=8)
    fig.tight_layout()
    from stereovo.io import write_atomic

    write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


def main(argv: list[str] | None = None) -> None:
    args = argument_parser(__doc__).parse_args(argv)
    rows = {}
    for name, (path, lib_path) in extracts_with_libviso2(args.kitti_root).items():
        if name.startswith("raw"):
            rows[name] = raw_row(name, path, lib_path)
        else:
            raw = ODOMETRY_RAW.get(name)
            oxts = args.kitti_root / "reference" / "oxts" / raw if raw else None
            rows[name] = odometry_row(name, path, lib_path, oxts)
        print(f"{name}: done", flush=True)
    figure(args.out / "reference_error.png", rows)
    payload = {"written_by": "python -m bench.reference_error",
               "extracts": {k: {kk: vv for kk, vv in r.items() if not kk.startswith("_")} for k, r in rows.items()}}  # fmt: skip
    write_results(args.out, "reference_error", payload, markdown(rows) + "\n![references](reference_error.png)\n")


if __name__ == "__main__":
    main()
