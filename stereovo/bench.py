"""``stereovo bench``: the paper's tables on its KITTI drives, on the simulated routes, or on the
KITTI odometry benchmark's sequences (the devkit's t_err / r_err, ``--kitti-odometry``).

Each drive is run into a scratch folder (poses, CSV, motions: large) and only its metrics.json and
figures (odometry: the estimators' KITTI pose files) are copied into the results folder, which stays
small enough for git.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from rich.console import Console
from rich.markup import escape

from stereovo.errors import StereoVOError
from stereovo.evaluation import KITTI_SEGMENT_LENGTHS, KITTI_STEP_FRAMES
from stereovo.io import copy_atomic, json_text, write_text_atomic

PAPER_DRIVES = ("2011_09_30_drive_0018", "2011_09_30_drive_0028", "2011_10_03_drive_0034")
REPO = Path(__file__).resolve().parents[1]
KEEP = ("metrics.json", "trajectories.png", "errors.png")


#: the folders a recorded path is written relative to, and the prefix it then carries: the repository
#: and the shared KITTI folder beside it (not the repository's whole parent: a clone and a scratch
#: folder may both sit under /tmp)
PORTABLE_BASES = ((REPO, ""), (REPO.parent / "shared", "../shared/"))


def portable_path(path: Path | str) -> str:
    """A path as the results in the repository record it: relative to the repository where it can
    be (the KITTI extracts beside it as ../shared/...), else its name: never this machine's layout."""
    p = Path(path).resolve()
    for base, prefix in PORTABLE_BASES:
        if p.is_relative_to(base):
            return prefix + str(p.relative_to(base))
    return p.name


def portable_drive_path(path: Path | str) -> str:
    """:func:`portable_path`, except that a path outside the repository and the KITTI data beside it
    (a drives folder anywhere) keeps its last four parts: <drive key>/<date>/<drive>_sync/<folder>."""
    p = Path(path).resolve()
    if any(p.is_relative_to(base) for base, _ in PORTABLE_BASES):
        return portable_path(p)
    return "/".join(p.parts[-4:])


def _keep_small(run_dir: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for name in KEEP:
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, dest / name)
    metrics = dest / "metrics.json"
    if metrics.exists():  # the run folder names its drive (and its reference's folder) by path; the kept copy does not
        data = json.loads(metrics.read_text())
        meta = data.get("meta")
        if isinstance(meta, dict):
            if meta.get("drive"):
                meta["drive"] = portable_path(meta["drive"])
            if isinstance(meta.get("reference_source"), str) and Path(meta["reference_source"]).is_absolute():
                meta["reference_source"] = portable_drive_path(meta["reference_source"])
            write_text_atomic(metrics, json_text(data))


def find_raw_drives(root: Path) -> dict[str, Path]:
    """Every KITTI raw drive folder under root (<date>/<date>_drive_NNNN_sync), by drive name without _sync."""
    from stereovo.datasets.kitti_raw import is_raw_drive

    return {p.name.removesuffix("_sync"): p for p in sorted(root.glob("*/*_drive_*_sync")) + sorted(root.glob("raw/*/*_drive_*_sync")) if is_raw_drive(p)}


def bench_kitti(root: Path, out: Path, config: Path | None = None, console: Console | None = None,
                scratch: Path = Path("runs") / "bench-kitti", reuse_motions: bool = False) -> dict[str, Path]:
    """Run the paper's three drives where present under ``root`` (and any other raw drive found)."""
    from stereovo.app import run_drive
    from stereovo.paper_tables import paper_key_for, write_bench_report

    console = console or Console()
    if not root.is_dir():
        raise StereoVOError(f"KITTI root {root} not found")
    drives = find_raw_drives(root)
    missing = [d for d in PAPER_DRIVES if d not in drives]
    if missing:
        console.print(f"[yellow]not under {root}:[/] {', '.join(missing)} (the paper's drives need KITTI raw images)")
    order = [d for d in PAPER_DRIVES if d in drives] + [d for d in drives if d not in PAPER_DRIVES]
    runs, keys = {}, {}
    for name in order:
        console.rule(name)
        metrics = run_drive(drives[name], scratch / name, config, title=name, reuse_motions=reuse_motions)
        _keep_small(scratch / name, out / name)
        runs[name], keys[name] = metrics, paper_key_for(name)
    if not runs:
        raise StereoVOError(f"no KITTI raw drive under {root}")
    return write_bench_report(out, runs, "KITTI raw drives: VO and VO+NHC against the OXTS reference", keys, missing)


#: the scenario-suite issue's targets on the long simulated routes
TARGET_REL_PCT = 0.2
TARGET_RATIO = 0.5


def rate_diagnostics(drive: Path, run_dir: Path, config: Path | None) -> dict:
    """What limits NHC on a drive: VO's and the filter's lateral-velocity and yaw-rate errors against
    the exact truth, on the epochs where NHC was applied, and the heading error at the end."""
    from stereovo.app import load_config as _load_config
    from stereovo.datasets import open_dataset
    from stereovo.diagnostics import rate_errors
    from stereovo.io import load_motions
    from stereovo.pipeline import run

    ds = open_dataset(drive)
    r = run(ds, _load_config(config), progress=False, motions=load_motions(run_dir / "motions.npz"))
    ref = ds.reference.T_enu_cam0
    e = rate_errors(r.motions, r.v_c_nhc, r.omega_nhc, ref, ds.reference_timestamps)
    on = r.nhc_applied & np.isfinite(e["vx_vo"])
    dt = np.diff(r.timestamps, prepend=r.timestamps[0])

    def heading(T):
        z = T[-1, :3, 2]
        return np.degrees(np.arctan2(z[0], z[1]))

    def dh(T):
        return float((heading(T) - heading(ref) + 180) % 360 - 180)

    return {
        "nhc_applied": float(r.nhc_applied[1:].mean()),
        "vx_rms_vo": float(np.sqrt(np.mean(e["vx_vo"][on] ** 2))), "vx_rms_nhc": float(np.sqrt(np.mean(e["vx_nhc"][on] ** 2))),
        "wy_mean_vo": float(np.mean(e["wy_vo"][on])), "wy_mean_nhc": float(np.mean(e["wy_nhc"][on])),
        "wy_std_vo": float(np.std(e["wy_vo"][on])), "wy_std_nhc": float(np.std(e["wy_nhc"][on])),
        "yaw_from_bias_vo_deg": float(np.degrees(np.mean(e["wy_vo"][on]) * np.sum(dt[on]))),
        "heading_error_end_vo_deg": dh(r.T_enu_vo), "heading_error_end_nhc_deg": dh(r.T_enu_vo_nhc),
    }  # fmt: skip


def targets_markdown(runs: dict, diagnostics: dict[str, dict]) -> str:
    """The long routes against the issue's targets, and the measurements that say what limits NHC."""
    lines = [
        "## Targets on the long routes and what limits them",
        "",
        f"Targets: VO+NHC relative horizontal error at most {TARGET_REL_PCT} % on each long route, and at most "
        f"{TARGET_RATIO:g} of VO alone.",
        "",
        "| route | VO (%) | VO+NHC (%) | VO+NHC / VO | <= 0.2 % | <= half of VO |",
        "| --- | ---: | ---: | ---: | --- | --- |",
    ]
    missed = []  # long routes above the ratio target
    for name, m in runs.items():
        if not name.startswith("residential_"):
            continue
        vo, nhc = m["vo"].relative_horizontal_error_pct, m["vo_nhc"].relative_horizontal_error_pct
        halved = nhc <= TARGET_RATIO * vo
        missed += [] if halved else [name]
        lines.append(f"| {name} | {vo:.3f} | {nhc:.3f} | {nhc / vo:.2f} | {'yes' if nhc <= TARGET_REL_PCT else 'no'} | "
                     f"{'yes' if halved else 'no'} |")  # fmt: skip
    lines += [
        "",
        "Per-epoch errors against the exact truth, on the epochs where NHC was applied: the lateral velocity "
        "v_x (RMS) and the yaw rate omega_y (mean: its bias; std: its noise), VO alone and as corrected by the "
        "filter; the heading error the yaw-rate bias alone builds over those epochs; the heading error at the end.",
        "",
        "| drive | NHC on | v_x RMS VO / NHC (m/s) | omega_y mean VO / NHC (mrad/s) | omega_y std VO / NHC (mrad/s) | "
        "heading from the bias (deg) | heading error at the end VO / NHC (deg) |",
        "| --- | ---: | --- | --- | --- | ---: | --- |",
    ]
    for name, d in diagnostics.items():
        lines.append(
            f"| {name} | {100 * d['nhc_applied']:.0f} % | {d['vx_rms_vo']:.4f} / {d['vx_rms_nhc']:.4f} | "
            f"{1e3 * d['wy_mean_vo']:+.3f} / {1e3 * d['wy_mean_nhc']:+.3f} | {1e3 * d['wy_std_vo']:.3f} / {1e3 * d['wy_std_nhc']:.3f} | "
            f"{d['yaw_from_bias_vo_deg']:+.2f} | {d['heading_error_end_vo_deg']:+.2f} / {d['heading_error_end_nhc_deg']:+.2f} |"
        )
    long = {n: d for n, d in diagnostics.items() if n.startswith("residential_")}
    if long:
        def span(fractions):
            return f"{100 * min(fractions):.0f}-{100 * max(fractions):.0f}"

        def share(d, est):  # heading error the yaw-rate bias alone builds, over the one at the end
            built = d["yaw_from_bias_vo_deg"] * (d[f"wy_mean_{est}"] / d["wy_mean_vo"] if d["wy_mean_vo"] else 0.0)
            return built / d[f"heading_error_end_{est}_deg"] if d[f"heading_error_end_{est}_deg"] else float("nan")

        ds = list(long.values())
        lines += [
            "",
            f"On the long routes NHC cuts the yaw-rate noise (std) by {span([1 - d['wy_std_nhc'] / d['wy_std_vo'] for d in ds])} % "
            f"and its bias (mean) by {span([1 - d['wy_mean_nhc'] / d['wy_mean_vo'] for d in ds])} %. NHC reaches the yaw rate "
            "only through its correlation with the lateral velocity in R_pnp, so a yaw-rate bias that comes without a "
            "lateral-velocity bias is hard for it to see. The bias alone builds "
            f"{span([share(d, 'vo') for d in ds])} % of VO's heading error at the end, and the bias left after NHC "
            f"{span([share(d, 'nhc') for d in ds])} % of the heading error VO+NHC ends with: what NHC leaves is bias, not noise.",
        ]
        if missed:
            lines[-1] += f" That remaining bias is what keeps {', '.join(missed)} above half of VO's error."
    return "\n".join(lines) + "\n"


def sim_scenarios(scenario_dir: Path = REPO / "scenarios") -> list[Path]:
    """The long simulated routes and the replays of the paper's drives."""
    return sorted(scenario_dir.glob("residential_*.toml")) + sorted(scenario_dir.glob("replay_*.toml"))


def bench_sim(out: Path, drives_dir: Path, config: Path | None = None, kitti_root: Path | None = None,
              console: Console | None = None, scratch: Path = Path("runs") / "bench-sim",
              scenarios: list[Path] | None = None, reuse_motions: bool = False, realism: str | None = None,
              size: tuple[int, int] | None = None, world_style: str | None = None) -> dict[str, Path]:
    """Simulate (cached, resumable) and run the long routes and the replays; write the paper-style tables.

    ``realism`` (a profile name), ``size`` (W, H) and ``world_style`` (sim.world.STYLES) render every
    route that way instead of as its scenario says; such drives and runs are kept apart
    (``<name>-<profile>-<W>x<H>-<style>-streets``). A ``config``'s run
    folders carry its file's stem too, so that ``reuse_motions`` never takes another configuration's
    front-end motions (the drives are shared: a configuration does not change the render)."""
    from stereovo.app import run_drive
    from stereovo.paper_tables import paper_key_for, write_bench_report
    from stereovo.simulated import complete_drive, simulated_drive

    console = console or Console()
    runs, keys, missing, diagnostics = {}, {}, [], {}
    size_tag = f"{size[0]}x{size[1]}" if size else None
    style_tag = f"{world_style}-streets" if world_style else None
    variant = "".join(f"-{t}" for t in (realism, size_tag, style_tag) if t)
    for scenario in scenarios or sim_scenarios():
        name = scenario.stem
        key = name + variant  # the drive's folder
        run_dir = scratch / (key + (f"-{Path(config).stem}" if config else ""))  # the run's
        console.rule(key)
        try:
            done = complete_drive(drives_dir / key)
            if reuse_motions and done is not None and (run_dir / "motions.npz").exists():
                drive = done  # the filter alone runs again: no need to re-check the drive
            else:
                drive = simulated_drive(scenario, drives_dir / key, kitti_root, progress=True, realism=realism, size=size,
                                        world_style=world_style)  # fmt: skip
        except (FileNotFoundError, StereoVOError, ValueError) as exc:
            console.print(f"[yellow]skipped {name}:[/] {escape(str(exc))}")
            missing.append(f"{name} ({exc})")
            continue
        metrics = run_drive(drive, run_dir, config, title=key, reuse_motions=reuse_motions)
        _keep_small(run_dir, out / name)
        runs[name], keys[name] = metrics, paper_key_for(name)
        diagnostics[name] = rate_diagnostics(drive, run_dir, config)
    if not runs:
        raise StereoVOError("no simulated route could be run")
    title = "Simulated drives: VO and VO+NHC against exact ground truth"
    described = [t for t in (f"{realism} realism profile" if realism else None, size_tag,
                             f"{world_style} streets (sim.world.STYLES)" if world_style else None) if t]  # fmt: skip
    if described:
        title += f" ({', '.join(described)})"
    if config is not None:
        title += f" (configuration {Path(config).name})"
    paths = write_bench_report(out, runs, title, keys, missing, extra={"rate_diagnostics": diagnostics})
    with paths["markdown"].open("a") as f:
        f.write("\n" + targets_markdown(runs, diagnostics))
    return paths


# --- the KITTI odometry benchmark: sequences with ground truth, the devkit's t_err / r_err --------

#: The two estimators of every run, as they are named in metrics.json and in the tables.
ODOMETRY_ESTIMATORS = {"vo": "VO", "vo_nhc": "VO+NHC"}
#: Where no segment fits (the devkit's shortest is 100 m), t_err and r_err are undefined, not zero.
SHORT_SEQUENCE = f"n/a: shorter than {min(KITTI_SEGMENT_LENGTHS):.0f} m"


def find_odometry_sequences(root: Path) -> tuple[dict[str, Path], dict[str, str]]:
    """The sequences ROOT/sequences/XX that have ROOT/poses/XX.txt, and the others with why they are skipped.

    A ROOT without any sequence folder is an error naming it.
    """
    from stereovo.datasets.kitti_odometry import is_odometry_sequence

    if not root.is_dir():
        raise StereoVOError(f"KITTI odometry root {root} not found")
    folders = sorted(p for p in (root / "sequences").glob("*") if p.is_dir())
    if not folders:
        raise StereoVOError(f"no KITTI odometry sequence under {root} (expected {root / 'sequences'}/XX with poses/XX.txt)")
    found, skipped = {}, {}
    for seq in folders:
        poses = root / "poses" / f"{seq.name}.txt"
        if not is_odometry_sequence(seq):
            skipped[seq.name] = f"{seq} holds no image_0/: not an odometry sequence"
        elif not poses.is_file():
            test = seq.name.isdigit() and 11 <= int(seq.name) <= 21
            skipped[seq.name] = f"no ground truth: {poses} does not exist" + (
                " (KITTI withholds the poses of its test sequences 11-21)" if test else "")  # fmt: skip
        else:
            found[seq.name] = seq
    return found, skipped


def odometry_sequence_errors(seq: Path, poses_file: Path, run_dir: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The devkit's evaluation of one run: each estimator's KITTI pose file (``run_dir/poses_<est>.txt``,
    the devkit's input) against the ground-truth rows of the images' frames; the frames, the path
    length along the ground truth, and each estimator's segment errors."""
    from stereovo.datasets import open_dataset
    from stereovo.datasets.kitti_odometry import frame_numbers
    from stereovo.io import read_kitti_poses
    from stereovo.evaluation import kitti_segment_errors, trajectory_distances

    gt = read_kitti_poses(poses_file)[frame_numbers(open_dataset(seq).left_paths)]
    segments = {est: kitti_segment_errors(gt, read_kitti_poses(run_dir / f"poses_{est}.txt")) for est in ODOMETRY_ESTIMATORS}
    return {"frames": len(gt), "length_m": float(trajectory_distances(gt)[-1])}, segments


def _seg_stats(seg: np.ndarray) -> dict:
    from stereovo.evaluation import kitti_overall_error

    e = kitti_overall_error([seg])
    return {"t_err_pct": None if e is None else e.t_err_pct, "r_err_deg_per_100m": None if e is None else e.r_err_deg_per_100m}


def odometry_markdown(summary: dict) -> str:
    """results.md of ``stereovo bench --kitti-odometry`` from its summary.json content."""
    from stereovo.report import fmt

    def err(d: dict, key: str, spec: str, why: str) -> str:
        return fmt(d[key], spec) if d[key] is not None else why

    lines = [f"# {summary['title']}", ""]
    lines += [
        f"Root: `{summary['root']}`" + (f"; configuration `{summary['config_file']}`" if summary.get("config_file") else "") + ".",
        "",
        "t_err and r_err as the KITTI devkit's `evaluate_odometry.cpp`: segments of 100, 200, ..., 800 m along the "
        "ground truth, one starting every 10 frames; t_err = translation error / segment length (%), r_err = rotation "
        "error / segment length (deg/100 m). The overall row averages over all segments of all sequences (the "
        "devkit's `getStats(total_err)`), not over sequences. Length: the ground truth's 3-D path length. Relative "
        "horizontal error: horizontal RMS / horizontal distance, the paper's Table 4 figure (per sequence only). "
        "Poses (the devkit's input, KITTI format): `poses/vo/XX.txt` and `poses/vo_nhc/XX.txt`.",
        "",
        "| Sequence | Frames | Length (m) | Segments | VO t_err (%) | VO r_err (deg/100 m) | VO+NHC t_err (%) "
        "| VO+NHC r_err (deg/100 m) | VO rel. horizontal error (%) | VO+NHC rel. horizontal error (%) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, s in summary["sequences"].items():
        cells = [name, str(s["frames"]), f"{s['length_m']:.1f}", str(s["segments"])]
        for est in ODOMETRY_ESTIMATORS:
            cells += [err(s[est], "t_err_pct", "{:.2f}", SHORT_SEQUENCE), err(s[est], "r_err_deg_per_100m", "{:.3f}", SHORT_SEQUENCE)]
        cells += [fmt(s[est]["relative_horizontal_error_pct"], "{:.3f}") for est in ODOMETRY_ESTIMATORS]
        lines.append("| " + " | ".join(cells) + " |")
    o = summary["overall"]
    none = f"n/a: no sequence reaches {min(KITTI_SEGMENT_LENGTHS):.0f} m"
    cells = ["**overall**", str(o["frames"]), f"{o['length_m']:.1f}", str(o["segments"])]
    for est in ODOMETRY_ESTIMATORS:
        cells += [err(o[est], "t_err_pct", "{:.2f}", none), err(o[est], "r_err_deg_per_100m", "{:.3f}", none)]
    lines.append("| " + " | ".join(cells + ["", ""]) + " |")
    if summary["skipped"]:
        lines += ["", "Skipped:", ""] + [f"- {name}: {why}" for name, why in summary["skipped"].items()]
    return "\n".join(lines) + "\n"


def bench_kitti_odometry(root: Path, out: Path, config: Path | None = None, console: Console | None = None,
                         scratch: Path = Path("runs") / "bench-kitti-odometry", reuse_motions: bool = False) -> dict[str, Path]:
    """Every sequence ROOT/sequences/XX with ROOT/poses/XX.txt through ``stereovo run`` (one front-end run,
    both estimators), scored as the KITTI devkit does; writes OUT/results.md, OUT/summary.json and
    OUT/poses/<estimator>/XX.txt. The run folders (motions, figures, CSV) stay in ``scratch``."""
    from stereovo.app import load_config as _load_config, run_drive
    from stereovo.evaluation import kitti_overall_error

    console = console or Console()
    cfg = _load_config(config)  # a bad configuration fails before any sequence runs
    found, skipped = find_odometry_sequences(root)
    if not found:
        raise StereoVOError(f"no sequence under {root / 'sequences'} has ground truth in {root / 'poses'}: "
                            + "; ".join(f"{n}: {why}" for n, why in skipped.items()))  # fmt: skip
    for name, why in skipped.items():
        console.print(f"[yellow]skipped {escape(name)}:[/] {escape(why)}")
    sequences, all_segments = {}, {est: [] for est in ODOMETRY_ESTIMATORS}
    for i, (name, seq) in enumerate(found.items(), 1):
        console.rule(f"sequence {name} ({i}/{len(found)})")
        metrics = run_drive(seq, scratch / name, config, title=f"sequence {name}", reuse_motions=reuse_motions)
        row, segments = odometry_sequence_errors(seq, root / "poses" / f"{name}.txt", scratch / name)
        row["horizontal_distance_m"] = metrics["vo"].distance_m
        row["segments"] = len(segments["vo"])
        row["poses"] = {est: f"poses/{est}/{name}.txt" for est in ODOMETRY_ESTIMATORS}
        for est in ODOMETRY_ESTIMATORS:
            all_segments[est].append(segments[est])
            row[est] = {**_seg_stats(segments[est]), "relative_horizontal_error_pct": metrics[est].relative_horizontal_error_pct,
                        "metrics": metrics[est].to_dict()}  # fmt: skip
            copy_atomic(scratch / name / f"poses_{est}.txt", out / "poses" / est / f"{name}.txt")
        sequences[name] = row
    overall = {"frames": sum(s["frames"] for s in sequences.values()), "length_m": sum(s["length_m"] for s in sequences.values()),
               "segments": sum(s["segments"] for s in sequences.values())}  # fmt: skip
    for est in ODOMETRY_ESTIMATORS:
        e = kitti_overall_error(all_segments[est])
        overall[est] = {"t_err_pct": None if e is None else e.t_err_pct, "r_err_deg_per_100m": None if e is None else e.r_err_deg_per_100m}
    summary = {
        "title": "KITTI odometry: VO and VO+NHC, the devkit's t_err / r_err",
        "root": portable_path(root),
        "config_file": None if config is None else str(config),
        "config": cfg.to_dict(),
        "segment_lengths_m": list(KITTI_SEGMENT_LENGTHS),
        "step_frames": KITTI_STEP_FRAMES,
        "sequences": sequences,
        "overall": overall,
        "skipped": skipped,
    }
    md = write_text_atomic(out / "results.md", odometry_markdown(summary))
    js = write_text_atomic(out / "summary.json", json_text(summary))
    return {"markdown": md, "json": js}
