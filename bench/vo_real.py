"""VO's per-epoch motions on the real KITTI extracts, against the references' motions, and libviso2's.

For each shared extract (raw 0005, raw 0039, odometry 00): our VO's motion of each epoch
(stereovo.pipeline.run_vo, default configuration) as the six rates of eq. 6 and 9 in camera 0
(forward speed, yaw, pitch and roll rates, lateral and vertical velocity), against

- the reference's relative pose increments of camera 0 between consecutive frames (OXTS poses on
  raw drives, poses/00.txt on the odometry sequence), converted by the same equations;
- on raw drives, also OXTS's own velocities (vf, vl, vu) and gyros (wx, wy, wz) carried into
  camera 0 with the calibration (lever arm included), averaged over the interval and turned by half
  of it (the interval's mean velocity is expressed in the current camera frame, as VO's is);

and the same for libviso2's poses on the same frames (../shared/kitti/anchors/libviso2; relative
motions from its pose file, no covariance). Reported per quantity: mean error (the bias), standard
deviation, standard error of the mean; the correlation of the lateral-velocity and yaw-rate errors,
measured and as R_pnp claims it (mean over epochs, after A of eq. 15); the NEES of the 6-dof error
under A R_pnp A^T and the fraction of epochs inside the chi-square 95 % band.

Writes results/kitti/vo_motion.md, vo_motion.json and vo_motion.png (each atomically).

    python -m bench.vo_real [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import (MOTION_QUANTITIES, NEES_BAND_6DOF, expected_nees, motion_error_statistics, motion_rates,
                                  hat_intervals, pose_increment_rates, three_cornered_hat)
from stereovo.geometry import inv_T
from stereovo.io import read_pose_file, write_atomic, write_text_atomic
from stereovo.pipeline import run_vo
from stereovo.reference import OXTS_FIELDS, interval_rates, oxts_leftward_velocity

REPO = Path(__file__).resolve().parents[1]
EXTRACTS = {  # label -> (drive under the KITTI root, libviso2's poses)
    "raw 2011_09_26_drive_0005": ("raw/2011_09_26/2011_09_26_drive_0005_sync", "2011_09_26_drive_0005.txt"),
    "raw 2011_09_26_drive_0039": ("raw/2011_09_26/2011_09_26_drive_0039_sync", "2011_09_26_drive_0039.txt"),
    "odometry 00 (frames 0-99)": ("odometry/sequences/00", "odometry_00.txt"),
}
#: display: quantity -> (label, unit, scale from SI)
UNITS = {
    "forward_speed": ("forward speed", "mm/s", 1e3), "lateral_velocity": ("lateral velocity v_x", "mm/s", 1e3),
    "vertical_velocity": ("vertical velocity v_y (down)", "mm/s", 1e3), "yaw_rate": ("yaw rate omega_y", "mrad/s", 1e3),
    "pitch_rate": ("pitch rate omega_x", "mrad/s", 1e3), "roll_rate": ("roll rate omega_z", "mrad/s", 1e3),
}  # fmt: skip


def oxts_rates(ds) -> np.ndarray:
    """(N, 6) (v_c, omega) of each interval k-1 -> k from OXTS's velocities and gyros, in camera 0; NaN at 0.

    Per packet: v_imu = (Ry(pitch) Rx(roll))^T (vf, v_left, vu), v_left the leftward velocity
    (``oxts_leftward_velocity``: KITTI's vl field with the sign its records carry) (OXTS's velocities are in the level
    frame turned by yaw), omega_imu = (wx, wy, wz) (body); camera 0 moves at v_imu + omega x r
    (r: camera 0's origin in IMU coordinates), both rotated by R_cam0_imu. Over the interval: the
    mean of the two packets, and the velocity turned by half the interval's rotation (v - omega x v
    dt / 2), as the mean velocity expressed in the current camera frame is. Earth rotation (up to
    0.07 mrad/s) is not removed from the gyros.
    """
    from scipy.spatial.transform import Rotation

    o, t = ds.oxts, np.asarray(ds.oxts_timestamps, float)
    f = {name: o[:, i] for i, name in enumerate(OXTS_FIELDS)}
    R_level_imu = Rotation.from_euler("YX", np.stack([f["pitch"], f["roll"]], 1)).as_matrix()
    v_imu = np.einsum("nji,nj->ni", R_level_imu, np.stack([f["vf"], oxts_leftward_velocity(o), f["vu"]], 1))
    w_imu = np.stack([f["wx"], f["wy"], f["wz"]], 1)
    R_cam_imu, r = ds.T_cam0_imu[:3, :3], inv_T(ds.T_cam0_imu)[:3, 3]
    v_cam = (v_imu + np.cross(w_imu, r)) @ R_cam_imu.T
    w_cam = w_imu @ R_cam_imu.T
    out = np.full((len(o), 6), np.nan)
    delay = ds.oxts_rate_delay
    v, w, dt = interval_rates(v_cam, t, delay), interval_rates(w_cam, t, delay), np.diff(t)[:, None]
    out[1:, :3] = v - np.cross(w, v) * dt / 2
    out[1:, 3:] = w
    return out


def extract_statistics(ds, motions, libviso2_poses: np.ndarray) -> dict[str, dict]:
    """The comparisons of one extract: (estimator, reference) -> motion_error_statistics."""
    t = np.asarray(ds.timestamps, float)
    ref = pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps)
    ours, cov = motion_rates(motions)
    lib = pose_increment_rates(libviso2_poses, t)
    out = {
        "ours vs pose increments": motion_error_statistics(ours, ref, cov),
        "libviso2 vs pose increments": motion_error_statistics(lib, ref),
        "ours vs libviso2": motion_error_statistics(ours, lib),
    }
    if getattr(ds, "oxts", None) is not None:
        rates = oxts_rates(ds)
        out["ours vs OXTS rates"] = motion_error_statistics(ours, rates, cov)
        out["libviso2 vs OXTS rates"] = motion_error_statistics(lib, rates)
        out["pose increments vs OXTS rates"] = motion_error_statistics(ref, rates)
    pairs = {"ours vs pose increments": (ours, ref), "libviso2 vs pose increments": (lib, ref), "ours vs libviso2": (ours, lib)}
    if "ours vs OXTS rates" in out:
        pairs |= {"ours vs OXTS rates": (ours, rates), "libviso2 vs OXTS rates": (lib, rates), "pose increments vs OXTS rates": (ref, rates)}
    for name, (est, against) in pairs.items():
        out[name]["yaw_fit"] = yaw_rate_fit(est, against)
        out[name]["yaw_by_turn"] = yaw_error_by_turn(est, against)
    # each one's own spread, the reference's noise taken out (three-cornered hat; the OXTS rates on a
    # raw drive, not its pose increments, which come from the same unit)
    third, third_name = (rates, "OXTS rates") if "ours vs OXTS rates" in out else (ref, "pose increments")
    hat = three_cornered_hat(ours, lib, third)
    out["hat"] = {"reference": third_name, "n": hat["n"], "ours": hat["a"], "libviso2": hat["b"], "reference_cov": hat["c"],
                  "claimed": np.nanmean(np.where(np.isfinite(cov), cov, np.nan), axis=0),
                  "nees_implied": expected_nees(hat["a"], cov),
                  "psd": bool(np.all(np.linalg.eigvalsh(hat["a"]) >= 0.0)),
                  "intervals": hat_intervals(ours, lib, third, block=HAT_BLOCK)}  # fmt: skip
    return out


#: epochs per block of the hat's bootstrap (1 s at 10 Hz: the references' errors are correlated over a few epochs)
HAT_BLOCK = 10


def hat_table(hat: dict) -> list[str]:
    """The three-cornered hat's table of one extract (:func:`stereovo.diagnostics.three_cornered_hat`)."""
    lat, yaw = MOTION_QUANTITIES["lateral_velocity"], MOTION_QUANTITIES["yaw_rate"]

    def sd(S, i, k, who):
        lo, hi = k * np.asarray(hat["intervals"][who][i])
        return (f"{k * np.sqrt(S[i, i]):.2f}" if S[i, i] > 0 else "< 0") + f" ({lo:.2f}-{hi:.2f})"

    def corr(S):
        return f"{S[lat, yaw] / np.sqrt(S[lat, lat] * S[yaw, yaw]):+.2f}" if S[lat, lat] > 0 and S[yaw, yaw] > 0 else "unresolved"

    lines = [f"Each estimate's own spread (standard deviation), by the three-cornered hat of ours, libviso2 and the "
             f"{hat['reference']} over {hat['n']} epochs (`stereovo.diagnostics.three_cornered_hat`: the reference's own "
             "noise taken out; where the two VOs err alike on the same images, their spreads are lower bounds and the "
             "reference's an upper one), beside the sigma R_pnp claims; in brackets the 95 % interval of a moving-block "
             f"bootstrap over the epochs (blocks of {HAT_BLOCK}; `hat_intervals`). `< 0`: the variance came out negative, "
             "so the data do not resolve it (a reference far noisier than the VO, over few epochs):", "",
             f"| quantity | ours | libviso2 | {hat['reference']} | R_pnp's sigma | ours / R_pnp |", "| --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for q, i in MOTION_QUANTITIES.items():
        name, unit, k = UNITS[q]
        own, claim = hat["ours"][i, i], hat["claimed"][i, i]
        lo, hi = np.asarray(hat["intervals"]["a"][i]) / np.sqrt(claim)
        ratio = (f"{np.sqrt(own / claim):.1f}" if own > 0 else "< 0") + f" ({lo:.1f}-{hi:.1f})"
        lines.append(f"| {name} ({unit}) | {sd(hat['ours'], i, k, 'a')} | {sd(hat['libviso2'], i, k, 'b')} "
                     f"| {sd(hat['reference_cov'], i, k, 'c')} | {k * np.sqrt(claim):.2f} | {ratio} |")  # fmt: skip
    lines.append(f"| corr(lateral, yaw rate) | {corr(hat['ours'])} | {corr(hat['libviso2'])} | {corr(hat['reference_cov'])} "
                 f"| {corr(hat['claimed'])} | |")  # fmt: skip
    if hat["psd"]:
        lines += ["", f"The NEES mean our errors of that covariance would have under R_pnp (mean over epochs of "
                  f"tr((A R_pnp A^T)^-1 S_ours); 6 if consistent): **{hat['nees_implied']:.1f}**.", ""]
    else:
        lines += ["", "The hat's 6x6 covariance of our errors is not positive semi-definite (a correlation beyond +-1 or a "
                  "negative variance above): the six-dof NEES it would imply is not resolved on this extract.", ""]
    return lines


def yaw_rate_fit(est: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(slope, intercept in rad/s) of the estimator's yaw rate regressed on the reference's: a rotation
    scale error shows in the slope (it biases turns), an offset in the intercept (a drift on straights)."""
    ok = np.isfinite(est[:, 4]) & np.isfinite(ref[:, 4])
    slope, intercept = np.polyfit(ref[ok, 4], est[ok, 4], 1)
    return float(slope), float(intercept)


#: rad/s: an epoch whose reference yaw rate is beyond this is in a turn (0.05: a 90-degree corner in 30 s or less)
TURN_GATE = 0.05


def yaw_error_by_turn(est: np.ndarray, ref: np.ndarray, gate: float = TURN_GATE) -> dict[str, tuple[float | None, float | None, int]]:
    """The estimator's yaw-rate error (rad/s) in left turns (the reference's omega_y below -gate: the
    camera turns about its down axis towards its left), on straights (within +-gate) and in right
    turns: (mean, standard error, epochs) of each, None where fewer than two epochs. A constant offset shows alike in all three; a
    rotation scale error with opposite signs in the two turns; an error of one turn direction only
    (the scene differs between them) in that one. Where the epochs are mostly turns, the intercept of
    :func:`yaw_rate_fit` is what the two turn directions' errors leave between them."""
    ok = np.isfinite(est[:, 4]) & np.isfinite(ref[:, 4])
    e, w = est[ok, 4] - ref[ok, 4], ref[ok, 4]
    out = {}
    for name, m in (("left", w < -gate), ("straight", np.abs(w) <= gate), ("right", w > gate)):
        n = int(m.sum())
        out[name] = (float(e[m].mean()), float(e[m].std(ddof=1) / np.sqrt(n)), n) if n > 1 else (None, None, n)
    return out


def _plain(name: str, stats: dict) -> dict:
    """The JSON-able part of a comparison; of the three-cornered hat (``name`` "hat") its matrices as lists."""
    if name == "hat":
        out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in stats.items() if k != "intervals"}
        return out | {"intervals_sd": {k: np.asarray(v).tolist() for k, v in stats["intervals"].items()}}
    return {k: v for k, v in stats.items() if not isinstance(v, np.ndarray)}


def markdown(results: dict[str, dict], frames: dict[str, int]) -> str:
    lo, hi = NEES_BAND_6DOF
    lines = [
        "# VO's per-epoch motions on the real KITTI extracts",
        "",
        "Written by `python -m bench.vo_real`. Our VO (default configuration) and libviso2 (its poses in "
        "`../shared/kitti/anchors/libviso2/`, relative motions from the pose file) on the same frames. Each epoch's "
        "motion as the rates of eq. 6 and 9 in camera 0 (x right, y down, z forward: lateral v_x, vertical v_y "
        "positive down, forward v_z; pitch omega_x, yaw omega_y about the down axis, roll omega_z), minus the "
        "reference's: the reference's relative pose increments of camera 0 (OXTS poses on the raw drives, "
        "poses/00.txt on the odometry sequence) and, on the raw drives, OXTS's velocities (vf, vl, vu) and gyros "
        "(wx, wy, wz) carried into camera 0 with the calibration (lever arm included, the two packets of each "
        "interval averaged).",
        "",
        "Cells: mean error (the bias) +- its standard error, then the standard deviation in brackets. The standard "
        "error assumes independent epochs; the references' own errors are correlated from epoch to epoch, so it is "
        "a lower bound. `pose increments vs OXTS rates` compares the two references with each other: what the "
        "reference cannot resolve; `ours vs libviso2` compares the two VOs, with no reference in between: its "
        "standard deviation bounds the noise of both from above, whatever the references' errors. The last column is the sigma R_pnp claims for our VO (mean over epochs of the "
        "square root of the diagonal of A R_pnp A^T): the NEES below weighs the errors, the reference's own "
        "included, by these sigmas.",
        "",
    ]
    for label, all_comps in results.items():
        hat = all_comps.get("hat")
        comps = {name: stats for name, stats in all_comps.items() if name != "hat"}
        names = list(comps)
        lines += [f"## {label} ({frames[label]} frames)", "", "| quantity | " + " | ".join(names) + " | ours: R_pnp's sigma |",
                  "| --- | " + " | ".join("---:" for _ in names) + " | ---: |"]  # fmt: skip
        for q in MOTION_QUANTITIES:
            name, unit, k = UNITS[q]
            cells = [f"{k * s[q]['mean']:+.2f} +- {k * s[q]['sem']:.2f} ({k * s[q]['std']:.2f})" for s in comps.values()]
            cells.append(f"{k * comps['ours vs pose increments'][q]['claimed_sigma']:.2f}")
            lines.append(f"| {name} ({unit}) | " + " | ".join(cells) + " |")
        lines.append("| epochs | " + " | ".join(str(s["n"]) for s in comps.values()) + " | |")
        lines.append("| yaw rate regressed on the reference's: slope, intercept (mrad/s) | "
                     + " | ".join(f"{s['yaw_fit'][0]:.4f}, {1e3 * s['yaw_fit'][1]:+.2f}" for s in comps.values()) + " | |")  # fmt: skip
        for turn in ("left", "straight", "right"):
            lines.append(f"| yaw-rate error (mrad/s) in {'left turns' if turn == 'left' else 'right turns' if turn == 'right' else 'straights'} "
                         f"(the compared-to rate {'below -' if turn == 'left' else 'above ' if turn == 'right' else 'within +-'}{TURN_GATE} rad/s): "
                         "mean +- standard error (epochs) | "
                         + " | ".join(_turn_cell(s["yaw_by_turn"][turn]) for s in comps.values()) + " | |")  # fmt: skip
        lines.append("| corr(lateral error, yaw-rate error), measured | "
                     + " | ".join(f"{s['corr_lateral_yaw']:+.2f}" for s in comps.values()) + " | |")  # fmt: skip
        lines.append("| the same as R_pnp claims it (mean over epochs, A R_pnp A^T) | "
                     + " | ".join(f"{s['claimed_corr_lateral_yaw']:+.2f}" if "claimed_corr_lateral_yaw" in s else "n/a" for s in comps.values()) + " | |")  # fmt: skip
        lines.append("| NEES of the 6-dof error under A R_pnp A^T, mean (6 if consistent) | "
                     + " | ".join(f"{s['nees_mean']:.1f}" if "nees_mean" in s else "n/a" for s in comps.values()) + " | |")  # fmt: skip
        lines.append(f"| fraction of epochs with NEES in [{lo:.2f}, {hi:.2f}] (0.95 if consistent) | "
                     + " | ".join(f"{s['nees_in_band']:.2f}" if "nees_in_band" in s else "n/a" for s in comps.values()) + " | |")  # fmt: skip
        lines.append("")
        if hat is not None:
            lines += hat_table(hat)
    return "\n".join(lines)


def _turn_cell(cell: tuple[float | None, float | None, int]) -> str:
    mean, sem, n = cell
    return f"{1e3 * mean:+.2f} +- {1e3 * sem:.2f} ({n})" if mean is not None else f"n/a ({n})"


def figure(path: Path, results: dict[str, dict]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.6 * len(results)), layout="constrained")
    axes = fig.subplots(len(results), 2, squeeze=False)
    lat, yaw = MOTION_QUANTITIES["lateral_velocity"], MOTION_QUANTITIES["yaw_rate"]
    for row, (label, comps) in zip(axes, results.items()):
        for name, colour in (("ours vs pose increments", "tab:green"), ("libviso2 vs pose increments", "tab:orange")):
            s = comps[name]
            who = name.split(" vs ")[0]
            row[0].plot(s["index"], 1e3 * s["errors"][:, yaw], color=colour, lw=1.0, label=who)
            row[1].scatter(1e3 * s["errors"][:, yaw], 1e3 * s["errors"][:, lat], s=8, color=colour, alpha=0.6,
                           label=f"{who}: r = {s['corr_lateral_yaw']:+.2f}")  # fmt: skip
        row[0].axhline(0.0, color="black", lw=0.6)
        row[0].set(title=f"{label}: yaw-rate error (vs pose increments)", xlabel="epoch", ylabel="mrad/s")
        row[1].set(title=f"{label}: lateral vs yaw-rate error", xlabel="yaw-rate error (mrad/s)",
                   ylabel="lateral-velocity error (mm/s)")  # fmt: skip
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize="small")
    FigureCanvasAgg(fig)
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=80, format="png"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    env = os.environ.get("STEREOVO_KITTI")
    ap.add_argument("--kitti-root", type=Path, default=Path(env) if env else REPO.parent / "shared" / "kitti")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "kitti")
    args = ap.parse_args()

    results, frames = {}, {}
    for label, (drive, anchor) in EXTRACTS.items():
        path, poses = args.kitti_root / drive, args.kitti_root / "anchors" / "libviso2" / anchor
        if not (path.is_dir() and poses.is_file()):
            print(f"{label}: {path} or {poses} not found; skipped")
            continue
        ds = open_dataset(path)
        motions, seconds = run_vo(ds, Config(), progress=False)
        lib, _, _ = read_pose_file(poses)
        if len(lib) != len(ds):
            raise SystemExit(f"{poses}: {len(lib)} poses for {len(ds)} frames")
        results[label], frames[label] = extract_statistics(ds, motions, lib), len(ds)
        s = results[label]["ours vs pose increments"]
        print(f"{label}: {len(ds)} frames in {seconds:.1f} s; ours: yaw-rate bias {1e3 * s['yaw_rate']['mean']:+.2f} "
              f"+- {1e3 * s['yaw_rate']['sem']:.2f} mrad/s, NEES {s['nees_mean']:.1f}")  # fmt: skip
    if not results:
        raise SystemExit(f"no extract under {args.kitti_root}")
    md, js, png = args.out / "vo_motion.md", args.out / "vo_motion.json", args.out / "vo_motion.png"
    text = markdown(results, frames) + f"\n![per-epoch errors]({png.name})\n"
    payload = {"written_by": "python -m bench.vo_real", "units": "SI: m/s and rad/s", "quantities": {q: UNITS[q][:2] for q in MOTION_QUANTITIES},
               "nees_band_6dof": NEES_BAND_6DOF, "frames": frames,
               "extracts": {label: {name: _plain(name, s) for name, s in comps.items()} for label, comps in results.items()}}  # fmt: skip
    write_text_atomic(md, text)
    write_text_atomic(js, json.dumps(payload, indent=2, allow_nan=False) + "\n")
    figure(png, results)
    print(f"wrote {md}, {js.name}, {png.name}")


if __name__ == "__main__":
    main()
