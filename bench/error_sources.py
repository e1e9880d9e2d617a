"""What each estimator's horizontal error on the real extracts is made of: its rotations or its translations.

Each trajectory (our VO, our VO+NHC, libviso2) is scored whole and in its two parts
(``stereovo.evaluation.error_part``): with the reference's translations and its own rotations
("rotation": the error its heading drift alone makes) and with the reference's rotations and its own
translations ("translation": its per-epoch speed and lateral-velocity errors alone, the direction of
each step in the camera frame). The two add up to the whole to first order. Against both references of
each extract (the recorded poses and the sounder one, ``bench.extracts.sound_reference``), and on the
rendered twins with their exact truth (clean and kitti profiles, from bench.fidelity's cache).

On the raw drives a second table gives the direction of travel in camera 0 on the straights (epochs
whose gyro yaw rate is below 0.01 rad/s): v_x / v_z of each VO and of the OXTS velocities carried into
camera 0 with the calibration (``bench.vo_real.oxts_rates``). Two VOs that agree with each other and
not with the reference there point at the reference (its velocities, or the camera-to-IMU rotation of
the calibration), not at either VO.

A third table gives the same direction for the ground truth of each whole odometry sequence under the
KITTI folder's ``reference/poses`` (where present): what a recording day's calibration puts there
over thousands of straight epochs, against the extracts' first 100-190 frames.

Writes results/kitti/error_sources.md and error_sources.json.

    python -m bench.error_sources [--kitti-root ../shared/kitti] [--out results/kitti]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.extracts import argument_parser, extracts_with_libviso2, sound_reference, write_results
from bench.reference_error import started_on
from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.diagnostics import motion_rates, pose_increment_rates
from stereovo.evaluation import ERROR_PARTS, drive_metrics, error_part
from stereovo.io import read_pose_file
from stereovo.pipeline import run_vo
from stereovo.reference import Reference

#: the twins scored beside the extracts (clean and kitti profiles): label -> scenario
TWINS = {"twin raw 0039": "twin_2011_09_26_drive_0039", "twin raw 0005": "twin_2011_09_26_drive_0005",
         "twin odometry 00": "twin_odometry_00"}  # fmt: skip
#: gyro yaw rate (rad/s) below which an epoch counts as straight, and the fewest straight epochs tabled
STRAIGHT_YAW_RATE = 0.01
MIN_STRAIGHT = 10


def parts(T: np.ndarray, T_ref: np.ndarray) -> dict[str, float]:
    """Horizontal RMS / distance (%) of the whole trajectory and of each part, and the final error (%)."""
    whole = drive_metrics(T, T_ref)
    out = {"whole": whole.relative_horizontal_error_pct, "final": whole.final_horizontal_error_pct}
    for part in ERROR_PARTS:
        out[part] = drive_metrics(error_part(T, T_ref, part), T_ref).relative_horizontal_error_pct
    return out


def scored(ref: Reference, t: np.ndarray, motions: list, T_lib: np.ndarray | None, first: int) -> dict[str, dict]:
    """Each estimator from frame ``first`` on (``bench.reference_error.started_on``), whole and in parts."""
    part, T = started_on(ref, t, motions, T_lib, first)
    return {who: parts(T_who, part.T_enu_cam0) for who, T_who in T.items()}


def direction(rates: np.ndarray, counted: np.ndarray) -> dict:
    """v_x / v_z (mrad) of the epochs ``counted`` where the rates are finite: mean, its standard error
    (None below two epochs), median, and the epochs counted."""
    m = counted & np.isfinite(rates[:, 0])
    a = 1e3 * np.arctan2(rates[m, 0], rates[m, 2])
    n = int(m.sum())
    return {"mean_mrad": float(a.mean()) if n else None, "sem_mrad": float(a.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
            "median_mrad": float(np.median(a)) if n else None, "epochs": n}  # fmt: skip


def travel_direction(ds, motions: list, T_lib: np.ndarray | None) -> dict[str, dict]:
    """v_x / v_z (mrad) on the straight epochs of our VO, libviso2, the recorded poses' increments and
    (raw drives) the OXTS velocities: mean, its standard error, and the epochs counted. Straight: the
    gyro's yaw rate (the pose increments' on an odometry sequence) below :data:`STRAIGHT_YAW_RATE`."""
    t = np.asarray(ds.timestamps, float)
    rates = {"our VO": motion_rates(motions)[0], "recorded poses": pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps)}
    if T_lib is not None:
        rates["libviso2"] = pose_increment_rates(T_lib, t)
    if ds.oxts is not None:
        from bench.vo_real import oxts_rates

        rates["OXTS velocities"] = oxts_rates(ds)
    yaw_rate = rates.get("OXTS velocities", rates["recorded poses"])[:, 4]
    straight = np.abs(yaw_rate) < STRAIGHT_YAW_RATE
    return {who: direction(r, straight) for who, r in rates.items()}


#: the recording day of each KITTI odometry sequence with ground truth (devkit's mapping to the raw drives)
SEQUENCE_DAYS = {"00": "2011_10_03", "01": "2011_10_03", "02": "2011_10_03", "03": "2011_09_26",
                 **{f"{k:02d}": "2011_09_30" for k in range(4, 11)}}  # fmt: skip


def sequence_directions(kitti_root: Path) -> dict[str, dict]:
    """The ground truth's own direction of travel in camera 0 on the straights of each whole odometry
    sequence under ``reference/poses`` (epochs above 3 m/s): what each day's calibration puts there."""
    from stereovo.io import read_pose_file

    out = {}
    for path in sorted((kitti_root / "reference" / "poses").glob("*.txt")):
        seq = path.stem
        times = kitti_root / "reference" / "times" / f"{seq}.txt"
        T = read_pose_file(path)[0]
        t = np.loadtxt(times) if times.is_file() else 0.1 * np.arange(len(T))
        r = pose_increment_rates(T, t)
        out[seq] = {"day": SEQUENCE_DAYS.get(seq), **direction(r, (np.abs(r[:, 4]) < STRAIGHT_YAW_RATE) & (r[:, 2] > 3.0))}
    return out


def extract_row(path: Path, lib_path: Path) -> dict:
    ds = open_dataset(path)
    t = np.asarray(ds.timestamps, float)
    motions, _ = run_vo(ds, Config(), progress=False)
    T_lib = read_pose_file(lib_path)[0]
    row = {"recorded poses": scored(ds.reference, t, motions, T_lib, 0), "_direction": travel_direction(ds, motions, T_lib)}
    first = sound_reference(ds)
    row["sounder reference" + (f" from frame {first}" if first else "")] = scored(ds.reference, t, motions, T_lib, first)
    return row


def twin_row(scenario: str, kitti_root: Path) -> dict:
    from bench.fidelity import render_twin
    from stereovo.simulated import cache_root

    row = {}
    for profile in ("clean", "kitti"):
        ds = open_dataset(render_twin(scenario, profile, kitti_root, cache_root() / "fidelity"))
        motions, _ = run_vo(ds, Config(), progress=False)
        row[f"exact truth, {profile} profile"] = scored(ds.reference, np.asarray(ds.timestamps, float), motions, None, 0)
        if profile == "kitti":
            row["_direction"] = travel_direction(ds, motions, None)
    return row


def fmt(x: float | None, spec: str = ".3f") -> str:
    return "n/a" if x is None else format(x, spec)


def markdown(rows: dict[str, dict], sequences: dict[str, dict] | None = None) -> str:
    lines = ["# Where the horizontal error comes from: rotations or translations", "",
             "Written by `python -m bench.error_sources` (module docstring: method). Horizontal RMS / distance (%) of "
             "each estimator's whole trajectory, of its rotation part (its own rotations, the reference's translations: "
             "what its heading drift alone costs) and of its translation part (the reference's rotations, its own "
             "translations: what its speed and lateral-velocity errors alone cost); the final error (%) beside. "
             "VO / libviso2: ours over libviso2's, per column.", "",
             "| drive | reference | estimator | whole | rotation part | translation part | final |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for drive, row in rows.items():
        for ref_name, by in row.items():
            if ref_name.startswith("_"):
                continue
            for who, s in by.items():
                lines.append(f"| {drive} | {ref_name} | {who} | {fmt(s['whole'])} | {fmt(s['rotation'])} | "
                             f"{fmt(s['translation'])} | {fmt(s['final'])} |")  # fmt: skip
            if "libviso2" in by:
                r = {k: by["VO"][k] / by["libviso2"][k] for k in ("whole", "rotation", "translation", "final")}
                lines.append(f"| {drive} | {ref_name} | VO / libviso2 | {r['whole']:.2f} | {r['rotation']:.2f} | "
                             f"{r['translation']:.2f} | {r['final']:.2f} |")  # fmt: skip
    who = ("our VO", "libviso2", "recorded poses", "OXTS velocities")
    lines += ["", f"## Direction of travel in camera 0 on the straights (|yaw rate| < {STRAIGHT_YAW_RATE} rad/s)", "",
              "v_x / v_z in mrad (positive: to the right of the optical axis), mean +- its standard error; straight "
              "by the gyro (raw drives) or the poses' own yaw rate (odometry, twins: their exact truth, kitti profile). "
              f"Drives with fewer than {MIN_STRAIGHT} straight epochs are left out. The last column: each reference "
              "minus the VOs' mean.", "",
              "| drive | straight epochs | " + " | ".join(who) + " | references - VOs (recorded, OXTS) |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for drive, row in rows.items():
        d = row.get("_direction")
        if not d or d["our VO"]["epochs"] < MIN_STRAIGHT:
            continue
        cells = [f"{fmt(d[w]['mean_mrad'], '+.2f')} +- {fmt(d[w]['sem_mrad'], '.2f')}" if w in d else "n/a" for w in who]
        vos = float(np.mean([d[w]["mean_mrad"] for w in who[:2] if w in d]))
        gaps = [fmt(d[w]["mean_mrad"] - vos, "+.2f") if w in d else "n/a" for w in who[2:]]
        lines.append(f"| {drive} | {d['our VO']['epochs']} | " + " | ".join(cells) + f" | {', '.join(gaps)} |")
    if sequences:
        lines += ["", "## The ground truth's own direction of travel over whole odometry sequences", "",
                  "The same statistic on the straights (above 3 m/s) of each sequence's whole ground truth "
                  "(`reference/poses` in the KITTI folder): where each recording day's calibration puts the direction "
                  "of travel in camera 0, to set against the extracts' first 100-190 frames above.", "",
                  "| sequence | day | straight epochs | mean (mrad) | median (mrad) |", "| --- | --- | ---: | ---: | ---: |"]  # fmt: skip
        for seq, d in sequences.items():
            lines.append(f"| {seq} | {d['day'] or 'n/a'} | {d['epochs']} | {d['mean_mrad']:+.2f} +- {d['sem_mrad']:.2f} | {d['median_mrad']:+.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    args = argument_parser(__doc__).parse_args(argv)
    rows = {}
    for name, (path, lib_path) in extracts_with_libviso2(args.kitti_root).items():
        rows[name] = extract_row(path, lib_path)
        print(f"{name}: done", flush=True)
    for label, scenario in TWINS.items():
        rows[label] = twin_row(scenario, args.kitti_root)
        print(f"{label}: done", flush=True)
    sequences = sequence_directions(args.kitti_root)
    payload = {"written_by": "python -m bench.error_sources", "straight_yaw_rate": STRAIGHT_YAW_RATE,
               "drives": {k: {kk.lstrip("_"): vv for kk, vv in r.items()} for k, r in rows.items()},
               "ground_truth_sequences": sequences}  # fmt: skip
    write_results(args.out, "error_sources", payload, markdown(rows, sequences))


if __name__ == "__main__":
    main()
