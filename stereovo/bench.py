"""``stereovo bench``: the paper's tables on its KITTI drives, or on the simulated routes.

Each drive is run into a scratch folder (poses, CSV, motions: large) and only its metrics.json and
figures are copied into the results folder, which stays small enough for git.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from rich.console import Console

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
    runs, keys, missing = {}, {}, []
    for scenario in scenarios or sim_scenarios():
        name = scenario.stem
        console.rule(name)
        try:
            drive = sim_simulate(scenario, drives_dir / name, progress=True, kitti_root=kitti_root)
        except (FileNotFoundError, StereoVOError, ValueError) as exc:
            console.print(f"[yellow]skipped {name}:[/] {exc}")
            missing.append(f"{name} ({exc})")
            continue
        metrics = run_drive(drive, scratch / name, config, title=name, reuse_motions=reuse_motions)
        _keep_small(scratch / name, out / name)
        runs[name], keys[name] = metrics, paper_key_for(name)
    if not runs:
        raise StereoVOError("no simulated route could be run")
    return write_bench_report(out, runs, "Simulated drives: VO and VO+NHC against exact ground truth", keys, missing)
