"""The paper's own numbers (Liu et al. 2021, Tables 1-4) and the benchmark tables that set ours beside them.

``stereovo bench`` writes :func:`write_bench_report`'s ``results.md`` and ``summary.json``; the
drive a run is compared with is :func:`paper_key_for`'s (a KITTI drive named in it, or one of the
simulated long routes shaped like the paper's drives).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stereovo.evaluation import DriveMetrics
from stereovo.io import json_text, write_text_atomic
from stereovo.plotting import style
from stereovo.report import TABLE_ROWS, fmt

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
    md = write_text_atomic(out_dir / "results.md", bench_markdown(runs, title, paper_keys, missing))
    summary: dict[str, Any] = {"title": title, "missing": list(missing or []), **(extra or {}), "drives": {}}
    for name, metrics in runs.items():
        key = (paper_keys or {}).get(name, paper_key_for(name))
        summary["drives"][name] = {
            "paper_drive": key,
            "ours": {est: m.to_dict() for est, m in metrics.items()},
            "paper": PAPER_RESULTS.get(key or ""),
        }
    js = write_text_atomic(out_dir / "summary.json", json_text(summary))
    return {"markdown": md, "json": js}
