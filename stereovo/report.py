"""Reports of a run and of a benchmark: files, the terminal table and the paper's own numbers.

What ``write_run_report`` puts into a run folder (``stereovo run DIR --out OUT``):

- ``metrics.json``: ``{"meta": {dataset, frames, config, ...}, "vo": {...}, "vo_nhc": {...}}``, each
  estimator holding exactly the keys of :class:`stereovo.evaluation.DriveMetrics`;
- ``poses_<name>.txt`` (KITTI odometry format: 3x4 row-major, 12 numbers a row) of each estimator and
  of the reference, as camera-0 poses in the frame of the reference's first camera-0 pose (KITTI's
  convention: x right, y down, z forward at epoch 0), so ``evo_ape kitti poses_reference.txt
  poses_vo.txt`` compares them directly;
- ``poses_<name>.tum`` (TUM format: ``t x y z qx qy qz qw``) in the local ENU frame (x east, y north,
  z up; origin camera 0 at epoch 0), the frame the paper's errors are measured in;
- ``errors.csv``: epoch, t and the east/north/horizontal error of each estimator;
- ``trajectories.png`` (Figures 2, 4, 6) and ``errors.png`` (Figures 3, 5, 7).
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import json
import math
import os
import secrets
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from stereovo.errors import StereoVOError
from stereovo.evaluation import DriveMetrics, EpochErrors, drive_metrics, epoch_errors
from stereovo.geometry import inv_T
from stereovo.plotting import plot_errors, plot_trajectories, style
from stereovo.reference import Reference

#: The paper's results (Liu et al. 2021, section 4), copied from its text: Tables 1-3 (RMS and MAX of
#: the east/north/horizontal errors, m) and Table 4 (distance, relative horizontal error %), keyed by
#: the KITTI raw drive each dataset is (identified in docs/PAPER-NOTES.md from frame counts and lengths).
PAPER_RESULTS: dict[str, dict[str, Any]] = {
    "2011_09_30_drive_0018": {
        "dataset": 1,
        "table": 1,
        "frames": 2762,
        "distance_m": 2205.0,
        "vo": {
            "east_rms_m": 6.08, "east_max_m": 21.27,
            "north_rms_m": 8.33, "north_max_m": 19.93,
            "horizontal_rms_m": 10.32, "horizontal_max_m": 21.89,
            "relative_horizontal_error_pct": 0.47,
        },
        "vo_nhc": {
            "east_rms_m": 3.11, "east_max_m": 5.70,
            "north_rms_m": 3.81, "north_max_m": 7.38,
            "horizontal_rms_m": 4.92, "horizontal_max_m": 8.16,
            "relative_horizontal_error_pct": 0.22,
        },
    },
    "2011_09_30_drive_0028": {
        "dataset": 2,
        "table": 2,
        "frames": 5177,
        "distance_m": 4129.0,
        "vo": {
            "east_rms_m": 17.30, "east_max_m": 41.25,
            "north_rms_m": 16.36, "north_max_m": 39.77,
            "horizontal_rms_m": 23.81, "horizontal_max_m": 57.00,
            "relative_horizontal_error_pct": 0.58,
        },
        "vo_nhc": {
            "east_rms_m": 6.38, "east_max_m": 20.86,
            "north_rms_m": 3.28, "north_max_m": 19.47,
            "horizontal_rms_m": 7.18, "horizontal_max_m": 28.54,
            "relative_horizontal_error_pct": 0.17,
        },
    },
    "2011_10_03_drive_0034": {
        "dataset": 3,
        "table": 3,
        "frames": 4663,
        "distance_m": 5060.0,
        "vo": {
            "east_rms_m": 31.13, "east_max_m": 80.19,
            "north_rms_m": 29.91, "north_max_m": 75.77,
            "horizontal_rms_m": 43.17, "horizontal_max_m": 83.48,
            "relative_horizontal_error_pct": 0.85,
        },
        "vo_nhc": {
            "east_rms_m": 8.44, "east_max_m": 17.53,
            "north_rms_m": 10.20, "north_max_m": 19.99,
            "horizontal_rms_m": 13.24, "horizontal_max_m": 23.88,
            "relative_horizontal_error_pct": 0.26,
        },
    },
}  # fmt: skip

#: The simulated long routes shaped like the paper's drives (scenarios residential_1/2/3).
SIM_ROUTE_PAPER_KEYS = {
    "residential_1": "2011_09_30_drive_0018",
    "residential_2": "2011_09_30_drive_0028",
    "residential_3": "2011_10_03_drive_0034",
}

#: Rows of the terminal table: (DriveMetrics field, label, format).
TABLE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("east_rms_m", "East RMS (m)", "{:.2f}"),
    ("north_rms_m", "North RMS (m)", "{:.2f}"),
    ("horizontal_rms_m", "Horizontal RMS (m)", "{:.2f}"),
    ("east_max_m", "East MAX (m)", "{:.2f}"),
    ("north_max_m", "North MAX (m)", "{:.2f}"),
    ("horizontal_max_m", "Horizontal MAX (m)", "{:.2f}"),
    ("distance_m", "Horizontal distance (m)", "{:.1f}"),
    ("relative_horizontal_error_pct", "Relative horizontal error (%)", "{:.3f}"),
    ("final_horizontal_error_m", "Final horizontal error (m)", "{:.2f}"),
    ("final_horizontal_error_pct", "Final error / distance (%)", "{:.3f}"),
    ("kitti_t_err_pct", "KITTI t_err (%)", "{:.3f}"),
    ("kitti_r_err_deg_per_100m", "KITTI r_err (deg/100 m)", "{:.3f}"),
    ("frames", "Frames", "{:d}"),
    ("frames_per_second", "Frames per second", "{:.1f}"),
)


def fmt(value: Any, spec: str = "{:.2f}") -> str:
    """A number for a table; None or NaN as 'n/a'."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return spec.format(int(value) if spec == "{:d}" else value)


# --- poses -----------------------------------------------------------------------------------------


def write_kitti_poses(path: Path, T: np.ndarray) -> Path:
    """KITTI odometry pose file: the top 3x4 of each pose, row-major, 12 numbers a row."""
    T = np.asarray(T, dtype=float)
    np.savetxt(path, T[:, :3, :4].reshape(len(T), 12), fmt="%.9e")
    return Path(path)


def write_tum_poses(path: Path, timestamps: np.ndarray, T: np.ndarray) -> Path:
    """TUM trajectory file: ``t x y z qx qy qz qw`` a row (scipy's quaternion order is x, y, z, w)."""
    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    rows = np.column_stack([np.asarray(timestamps, float), T[:, :3, 3], q])
    header = "timestamp tx ty tz qx qy qz qw"
    np.savetxt(path, rows, fmt=["%.6f"] + ["%.9f"] * 7, header=header)
    return Path(path)


# --- errors and metrics ----------------------------------------------------------------------------


def write_errors_csv(path: Path, timestamps: np.ndarray, errors: dict[str, EpochErrors]) -> Path:
    """Per-epoch errors: ``epoch, t, <name>_east_m, <name>_north_m, <name>_horizontal_m`` per estimator."""
    names = list(errors)
    header = ["epoch", "t"] + [f"{n}_{c}_m" for n in names for c in ("east", "north", "horizontal")]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k, t in enumerate(np.asarray(timestamps, float)):
            row: list[Any] = [k, f"{t:.6f}"]
            for n in names:
                e = errors[n]
                row += [f"{e.east[k]:.4f}", f"{e.north[k]:.4f}", f"{e.horizontal[k]:.4f}"]
            w.writerow(row)
    return Path(path)


def _json_default(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return obj.to_dict() if hasattr(obj, "to_dict") else dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def write_metrics_json(path: Path, metrics: dict[str, DriveMetrics], meta: dict[str, Any]) -> Path:
    """``{"meta": meta, <estimator>: DriveMetrics.to_dict(), ...}`` as JSON (NaN never written)."""
    data: dict[str, Any] = {"meta": meta}
    data.update({name: m.to_dict() for name, m in metrics.items()})
    Path(path).write_text(json.dumps(data, indent=2, default=_json_default, allow_nan=False) + "\n")
    return Path(path)


def read_metrics_json(path: Path) -> tuple[dict[str, DriveMetrics], dict[str, Any]]:
    """The estimators' metrics and the metadata of a run's ``metrics.json``."""
    try:
        data = json.loads(Path(path).read_text())
        meta = data.pop("meta", {})
        return {name: DriveMetrics.from_dict(d) for name, d in data.items()}, meta
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        raise StereoVOError(f"{path}: not a readable metrics.json of a run ({exc})") from exc


# --- the terminal table ----------------------------------------------------------------------------


def results_table(metrics: dict[str, DriveMetrics], title: str = "Results", caption: str | None = None) -> Table:
    """A rich table: one row per metric, one column per estimator (``caption`` printed below it)."""
    table = Table(title=title, caption=caption)
    table.add_column("Metric")
    for i, name in enumerate(metrics):
        table.add_column(style(name, i)[1], justify="right")
    for key, label, spec in TABLE_ROWS:
        table.add_row(label, *(fmt(getattr(m, key), spec) for m in metrics.values()))
    return table


def print_results_table(
    metrics: dict[str, DriveMetrics], title: str = "Results", console: Console | None = None, caption: str | None = None
) -> None:
    """Print :func:`results_table` (to a new rich Console unless one is given)."""
    (console or Console()).print(results_table(metrics, title, caption))


#: What the terminal table and metrics.json say of a drive without a reference.
NO_REFERENCE = "no reference (no poses file or OXTS): errors, distance and KITTI metrics not computed (null in metrics.json)"


def unreferenced_metrics(frames: int, frames_per_second: float | None = None) -> DriveMetrics:
    """An estimator's metrics on a drive without a reference: every number that needs one is None."""
    blank = {f.name: None for f in dataclasses.fields(DriveMetrics)}
    return DriveMetrics(**{**blank, "frames": int(frames), "frames_per_second": frames_per_second})


# --- a run -----------------------------------------------------------------------------------------


def write_run_report(
    out_dir: Path,
    dataset_name: str,
    reference: Reference | np.ndarray | None,
    estimates: dict[str, np.ndarray],
    timestamps: np.ndarray | None = None,
    extra: dict[str, Any] | None = None,
    frames_per_second: dict[str, float] | float | None = None,
) -> dict[str, DriveMetrics]:
    """Evaluate each estimate (N, 4, 4 ``T_enu_cam0``) against the reference and write every file.

    ``timestamps`` are seconds per epoch (default 0.1 s steps); ``extra`` goes into metrics.json's
    ``meta`` (config, command, versions...; dataclasses and arrays are converted); ``frames_per_second``
    is the processing rate, one number for all estimators or one per name. Returns the metrics.

    Without a reference (None) only the estimates' poses and the trajectory figure are written, and
    every metric that needs a reference is None (:func:`unreferenced_metrics`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if reference is None:
        return _write_unreferenced_report(out_dir, dataset_name, estimates, timestamps, extra, frames_per_second)
    T_ref = np.asarray(reference.T_enu_cam0 if isinstance(reference, Reference) else reference, dtype=float)
    n = len(T_ref)
    t = np.arange(n) * 0.1 if timestamps is None else np.asarray(timestamps, dtype=float)
    if len(t) != n:
        raise ValueError(f"{len(t)} timestamps for {n} reference poses")

    metrics: dict[str, DriveMetrics] = {}
    errors: dict[str, EpochErrors] = {}
    for name, T in estimates.items():
        fps = frames_per_second.get(name) if isinstance(frames_per_second, dict) else frames_per_second
        metrics[name] = drive_metrics(T, T_ref, fps)
        errors[name] = epoch_errors(T, T_ref)

    meta: dict[str, Any] = {
        "dataset": dataset_name,
        "frames": n,
        "duration_s": float(t[-1] - t[0]),
        "estimators": list(estimates),
        "kitti_pose_frame": "camera 0 of the reference at epoch 0 (x right, y down, z forward)",
        "tum_pose_frame": "local ENU, origin camera 0 at epoch 0 (x east, y north, z up)",
    }
    if isinstance(reference, Reference):
        meta["reference_source"] = reference.source
        meta["lla0"] = [float(v) for v in reference.lla0]
    meta.update(extra or {})
    if hasattr(meta.get("config"), "to_dict"):
        meta["config"] = meta["config"].to_dict()
    T_cam00_enu = inv_T(T_ref[0])
    for name, T in {"reference": T_ref, **estimates}.items():
        T = np.asarray(T, dtype=float)
        write_kitti_poses(out_dir / f"poses_{name}.txt", T_cam00_enu @ T)
        write_tum_poses(out_dir / f"poses_{name}.tum", t, T)
    write_errors_csv(out_dir / "errors.csv", t, errors)
    plot_trajectories(out_dir / "trajectories.png", T_ref, estimates, f"{dataset_name}: trajectories")
    plot_errors(out_dir / "errors.png", errors, f"{dataset_name}: position errors against the reference")
    write_metrics_json(out_dir / "metrics.json", metrics, meta)  # last: it stands for a complete folder
    return metrics


def _write_unreferenced_report(out_dir: Path, dataset_name: str, estimates: dict[str, np.ndarray], timestamps: np.ndarray | None,
                               extra: dict[str, Any] | None, frames_per_second: dict[str, float] | float | None) -> dict[str, DriveMetrics]:
    from stereovo.evaluation import horizontal_distance

    first = np.asarray(next(iter(estimates.values())), dtype=float)
    n = len(first)
    t = np.arange(n) * 0.1 if timestamps is None else np.asarray(timestamps, dtype=float)
    if len(t) != n or any(len(T) != n for T in estimates.values()):
        raise ValueError(f"{len(t)} timestamps for estimates of {[len(T) for T in estimates.values()]} poses")
    metrics = {name: unreferenced_metrics(n, frames_per_second.get(name) if isinstance(frames_per_second, dict) else frames_per_second)
               for name in estimates}  # fmt: skip
    meta: dict[str, Any] = {
        "dataset": dataset_name,
        "frames": n,
        "duration_s": float(t[-1] - t[0]),
        "estimators": list(estimates),
        "reference_source": None,
        "reference": NO_REFERENCE,
        "path_length_m": {name: horizontal_distance(T) for name, T in estimates.items()},
        "kitti_pose_frame": "camera 0 at epoch 0 (x right, y down, z forward)",
        "tum_pose_frame": "placed by convention (no reference): origin camera 0 at epoch 0, x along its x (right), "
                          "y along its z (forward), z up, the camera taken as level at epoch 0",
    }  # fmt: skip
    meta.update(extra or {})
    if hasattr(meta.get("config"), "to_dict"):
        meta["config"] = meta["config"].to_dict()
    T_cam00_enu = inv_T(first[0])
    for name, T in estimates.items():
        T = np.asarray(T, dtype=float)
        write_kitti_poses(out_dir / f"poses_{name}.txt", T_cam00_enu @ T)
        write_tum_poses(out_dir / f"poses_{name}.tum", t, T)
    plot_trajectories(out_dir / "trajectories.png", None, estimates, f"{dataset_name}: trajectories (no reference)")
    write_metrics_json(out_dir / "metrics.json", metrics, meta)  # last: it stands for a complete folder
    return metrics


# --- the results folder, checked first and replaced whole ---------------------------------------

#: The names a run (or an eval) writes into its folder. An existing --out holding anything else is
#: refused, never replaced: it is not an earlier run's results (``--out .``, a drive, a home folder).
RESULT_FILES = ("metrics.json", "motions.npz", "errors.csv", "trajectories.png", "errors.png", "poses_*.txt", "poses_*.tum")


def image_folders(dataset) -> list[Path]:
    """The folders a dataset's images are in (raw drives: ``image_0X/data`` and ``image_0X``)."""
    dirs = {Path(paths[0]).parent for paths in (dataset.left_paths, dataset.right_paths) if len(paths)}
    return sorted(dirs | {d.parent for d in dirs if d.name == "data"})


def check_out_folder(out: Path, inside_forbidden: Iterable[Path] = (), inputs: Iterable[Path] = ()) -> None:
    """Refuse, before any compute, a results folder that cannot be written or must not be replaced.

    ``out`` must be a folder (or not exist yet) holding nothing but :data:`RESULT_FILES`, must not
    be or lie inside one of ``inside_forbidden`` (the image folders) nor hold one of ``inputs``, and
    its nearest existing parent must let a folder be created in it (a real probe, so a read-only
    filesystem is caught whoever runs it). Raises a one-line StereoVOError naming the path.
    """
    out = Path(out)
    where = out.resolve()
    if out.exists() and not out.is_dir():
        raise StereoVOError(f"--out {out} is a file, not a folder: give a folder for the results")
    for d in inside_forbidden:
        d = Path(d).resolve()
        if where == d or d in where.parents:
            raise StereoVOError(f"--out {out} is inside the image folder {d}: put the results elsewhere")
    for f in inputs:
        f = Path(f).resolve()
        if where == f or where in f.parents:
            raise StereoVOError(f"--out {out} holds the input {f}, and the results folder is replaced whole: choose another --out")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if not (p.is_file() and any(fnmatch.fnmatch(p.name, pat) for pat in RESULT_FILES)))
        if foreign:
            more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
            raise StereoVOError(f"--out {out} holds {foreign[0]!r}{more}, which no run writes; the results folder is "
                                f"replaced whole, so choose another --out or empty it")  # fmt: skip
    parent = where.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise StereoVOError(f"--out {out}: {parent} is a file, not a folder")
    probe = parent / f".stereovo-probe-{secrets.token_hex(4)}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        raise StereoVOError(f"--out {out}: cannot create a folder in {parent} ({exc.strerror or exc})") from None


@contextmanager
def replacing_folder(out: Path) -> Iterator[Path]:
    """A new hidden folder beside ``out`` to write the results into; it replaces ``out`` (an earlier
    run's folder included) only when the block ends normally. On any exception, Ctrl-C included, it
    is deleted and ``out`` is left exactly as it was (or absent), so no metrics.json ever stands
    beside missing, truncated or older files. (A SIGKILL can leave the hidden ``.NAME.partial-*``.)"""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(3)}"
    tmp = out.with_name(f".{out.name}.partial-{tag}")
    tmp.mkdir()
    try:
        yield tmp
        old = out.with_name(f".{out.name}.old-{tag}") if out.exists() else None
        if old is not None:
            os.rename(out, old)
        try:
            os.rename(tmp, out)
        except BaseException:
            if old is not None:
                os.rename(old, out)
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --- a benchmark -----------------------------------------------------------------------------------


def paper_key_for(drive_name: str) -> str | None:
    """The paper drive a run compares with: a KITTI drive named in it, or a simulated long route."""
    for key in PAPER_RESULTS:
        if key in drive_name:
            return key
    for route, key in SIM_ROUTE_PAPER_KEYS.items():
        if route in drive_name:
            return key
    return None


def _paired(ours: DriveMetrics | None, paper: dict[str, Any] | None, key: str, spec: str) -> tuple[str, str]:
    return (
        fmt(None if ours is None else getattr(ours, key), spec),
        fmt(None if paper is None else paper.get(key), spec),
    )


def bench_markdown(
    runs: dict[str, dict[str, DriveMetrics]],
    title: str,
    paper_keys: dict[str, str | None] | None = None,
    missing: list[str] | None = None,
) -> str:
    """Markdown with the paper-style tables, ours beside the paper's, for each run (drive name -> metrics)."""
    keys = {name: (paper_keys or {}).get(name, paper_key_for(name)) for name in runs}
    out = [f"# {title}", ""]
    out.append(
        "Errors are estimate minus reference in the local ENU frame at the first epoch; "
        "relative horizontal error = horizontal RMS / horizontal distance (the paper's Table 4). "
        "`paper` columns are copied from Liu et al. (2021), Tables 1-4."
    )
    out.append("")
    if missing:
        out += [f"Not run (data not present): {', '.join(missing)}.", ""]
    for name, metrics in runs.items():
        paper = PAPER_RESULTS.get(keys[name] or "")
        vo, nhc = metrics.get("vo"), metrics.get("vo_nhc")
        heading = f"## {name}"
        if paper:
            heading += f" (paper dataset {paper['dataset']}, Table {paper['table']})"
        any_m = vo or nhc or next(iter(metrics.values()), None)
        line = f"Frames: {fmt(any_m and any_m.frames, '{:d}')}"
        line += f" (paper {paper['frames']})" if paper else ""
        line += f"; horizontal distance {fmt(any_m and any_m.distance_m, '{:.0f}')} m"
        line += f" (paper {paper['distance_m']:.0f} m)." if paper else "."
        out += [heading, "", line]
        out += ["", "| | VO ours | VO paper | VO+NHC ours | VO+NHC paper |", "| --- | ---: | ---: | ---: | ---: |"]
        for key, label, spec in TABLE_ROWS[:6]:
            cells = _paired(vo, paper and paper["vo"], key, spec) + _paired(nhc, paper and paper["vo_nhc"], key, spec)
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        out.append("")

    out += ["## Relative horizontal error (Table 4)", ""]
    out += [
        "| Drive | Distance ours (m) | Distance paper (m) | VO ours (%) | VO paper (%) "
        "| VO+NHC ours (%) | VO+NHC paper (%) |"
    ]
    out += ["| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, metrics in runs.items():
        paper = PAPER_RESULTS.get(keys[name] or "")
        vo, nhc = metrics.get("vo"), metrics.get("vo_nhc")
        any_m = vo or nhc
        cells = [fmt(any_m.distance_m if any_m else None, "{:.0f}"), fmt(paper and paper["distance_m"], "{:.0f}")]
        cells += _paired(vo, paper and paper["vo"], "relative_horizontal_error_pct", "{:.2f}")
        cells += _paired(nhc, paper and paper["vo_nhc"], "relative_horizontal_error_pct", "{:.2f}")
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    out.append("")

    out += ["## KITTI odometry metric (not reported by the paper)", ""]
    out += ["| Drive | Estimator | t_err (%) | r_err (deg/100 m) | Frames per second |"]
    out += ["| --- | --- | ---: | ---: | ---: |"]
    for name, metrics in runs.items():
        for i, (est, m) in enumerate(metrics.items()):
            cells = [
                fmt(m.kitti_t_err_pct, "{:.2f}"),
                fmt(m.kitti_r_err_deg_per_100m, "{:.3f}"),
                fmt(m.frames_per_second, "{:.1f}"),
            ]
            out.append(f"| {name} | {style(est, i)[1]} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def write_bench_report(
    out_dir: Path,
    runs: dict[str, dict[str, DriveMetrics]],
    title: str,
    paper_keys: dict[str, str | None] | None = None,
    missing: list[str] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write ``results.md`` (tables beside the paper's) and ``summary.json`` into a bench folder."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / "results.md"
    md.write_text(bench_markdown(runs, title, paper_keys, missing))
    summary: dict[str, Any] = {"title": title, "missing": list(missing or []), **(extra or {}), "drives": {}}
    for name, metrics in runs.items():
        key = (paper_keys or {}).get(name, paper_key_for(name))
        summary["drives"][name] = {
            "paper_drive": key,
            "ours": {est: m.to_dict() for est, m in metrics.items()},
            "paper": PAPER_RESULTS.get(key or ""),
        }
    js = out_dir / "summary.json"
    js.write_text(json.dumps(summary, indent=2, default=_json_default, allow_nan=False) + "\n")
    return {"markdown": md, "json": js}
