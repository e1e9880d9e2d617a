"""``stereovo bench``: the paper's tables on its KITTI drives, or on the simulated routes.

Each drive is run into a scratch folder (poses, CSV, motions: large) and only its metrics.json and
figures are copied into the results folder, which stays small enough for git.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from rich.console import Console
from rich.markup import escape

from stereovo.errors import StereoVOError

PAPER_DRIVES = ("2011_09_30_drive_0018", "2011_09_30_drive_0028", "2011_10_03_drive_0034")
REPO = Path(__file__).resolve().parents[1]
KEEP = ("metrics.json", "trajectories.png", "errors.png")


def _keep_small(run_dir: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for name in KEEP:
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, dest / name)


def find_raw_drives(root: Path) -> dict[str, Path]:
    """Every KITTI raw drive folder under root (<date>/<date>_drive_NNNN_sync), by drive name without _sync."""
    from stereovo.datasets.kitti_raw import is_raw_drive

    return {p.name.removesuffix("_sync"): p for p in sorted(root.glob("*/*_drive_*_sync")) + sorted(root.glob("raw/*/*_drive_*_sync")) if is_raw_drive(p)}


def bench_kitti(root: Path, out: Path, config: Path | None = None, console: Console | None = None,
                scratch: Path = Path("runs") / "bench-kitti", reuse_motions: bool = False) -> dict[str, Path]:
    """Run the paper's three drives where present under ``root`` (and any other raw drive found)."""
    from stereovo.cli import run_drive
    from stereovo.report import paper_key_for, write_bench_report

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
    from stereovo.cli import _load_config
    from stereovo.datasets import open_dataset
    from stereovo.evaluation import rate_errors
    from stereovo.pipeline import load_motions, run

    ds = open_dataset(drive)
    r = run(ds, _load_config(config), progress=False, motions=load_motions(run_dir / "motions.npz"))
    ref = ds.reference.T_enu_cam0
    e = rate_errors(r.motions, r.v_c_nhc, r.omega_nhc, ref, r.timestamps)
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


def _complete(drive: Path) -> bool:
    import json

    try:
        return bool(json.loads((drive / "sim_meta.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False


def sim_scenarios(scenario_dir: Path = REPO / "scenarios") -> list[Path]:
    """The long simulated routes and the replays of the paper's drives."""
    return sorted(scenario_dir.glob("residential_*.toml")) + sorted(scenario_dir.glob("replay_*.toml"))


def bench_sim(out: Path, drives_dir: Path, config: Path | None = None, kitti_root: Path | None = None,
              console: Console | None = None, scratch: Path = Path("runs") / "bench-sim",
              scenarios: list[Path] | None = None, reuse_motions: bool = False) -> dict[str, Path]:
    """Simulate (cached, resumable) and run the long routes and the replays; write the paper-style tables."""
    from sim import simulate as sim_simulate

    from stereovo.cli import run_drive
    from stereovo.report import paper_key_for, write_bench_report

    console = console or Console()
    runs, keys, missing, diagnostics = {}, {}, [], {}
    for scenario in scenarios or sim_scenarios():
        name = scenario.stem
        console.rule(name)
        try:
            done = [p for p in (drives_dir / name).glob("*/*_drive_*_sync") if _complete(p)]
            if reuse_motions and done and (scratch / name / "motions.npz").exists():
                drive = done[0]  # the filter alone runs again: no need to re-check the drive
            else:
                drive = sim_simulate(scenario, drives_dir / name, progress=True, kitti_root=kitti_root)
        except (FileNotFoundError, StereoVOError, ValueError) as exc:
            console.print(f"[yellow]skipped {name}:[/] {escape(str(exc))}")
            missing.append(f"{name} ({exc})")
            continue
        metrics = run_drive(drive, scratch / name, config, title=name, reuse_motions=reuse_motions)
        _keep_small(scratch / name, out / name)
        runs[name], keys[name] = metrics, paper_key_for(name)
        diagnostics[name] = rate_diagnostics(drive, scratch / name, config)
    if not runs:
        raise StereoVOError("no simulated route could be run")
    title = "Simulated drives: VO and VO+NHC against exact ground truth"
    if config is not None:
        title += f" (configuration {Path(config).name})"
    paths = write_bench_report(out, runs, title, keys, missing, extra={"rate_diagnostics": diagnostics})
    with paths["markdown"].open("a") as f:
        f.write("\n" + targets_markdown(runs, diagnostics))
    return paths
