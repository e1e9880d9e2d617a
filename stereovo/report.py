"""The report of a run: the files of its folder, and the terminal table.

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

The file formats are :mod:`stereovo.io`'s; the paper's tables beside ours (``stereovo bench``) are
:mod:`stereovo.paper_tables`'.
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import math
import secrets
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from stereovo.errors import StereoVOError
from stereovo.evaluation import DriveMetrics, EpochErrors, drive_metrics, epoch_errors, horizontal_distance
from stereovo.geometry import inv_T
from stereovo.io import write_kitti_poses, write_metrics_json, write_tum_poses
from stereovo.plotting import plot_errors, plot_trajectories, style
from stereovo.reference import Reference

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


