"""The application layer: what a command does, between the CLI's parsing and the estimator core.

``stereovo/cli.py`` only parses and prints through these functions; the benchmark entry points
(``stereovo/bench.py``) call them too. The estimator core (every module of ``stereovo`` but these,
the bridge to the simulator ``stereovo/simulated.py`` and the CLI) imports neither this module nor
the CLI nor the simulator (``tests/test_architecture.py``).
"""

from __future__ import annotations

import datetime as _dt
import math
import shutil
from pathlib import Path
from typing import Optional

from rich.console import Console
from rich.markup import escape

from stereovo.errors import StereoVOError

console = Console()


def load_config(path: Optional[Path]):
    """The configuration in a TOML file, or the defaults."""
    from stereovo.config import Config

    return Config.from_toml(path) if path is not None else Config()


def simulate_drive(scenario: Path, out: Path, frames: Optional[int] = None, size: Optional[tuple[int, int]] = None,
                   seed: Optional[int] = None, progress: bool = True, kitti_root: Optional[Path] = None,
                   realism: Optional[str] = None, what: str = "the simulator", world_style: Optional[str] = None) -> tuple[Path, int]:
    """Simulate a scenario with the MuJoCo testbench (resumable); the drive folder and its frame count.
    Every failure, MuJoCo's GL backend refusing to start included, is one StereoVOError."""
    import os

    try:
        from sim.drive import SimulationError, simulate
    except ImportError as exc:  # mujoco is an optional dependency of the estimator
        raise StereoVOError(f"{what} needs MuJoCo: pip install 'stereovo[sim]' ({exc})") from exc
    except (RuntimeError, OSError) as exc:  # MuJoCo refuses its GL backend at import (MUJOCO_GL=bogus)
        gl = os.environ.get("MUJOCO_GL")
        raise StereoVOError(f"MuJoCo cannot start with MUJOCO_GL={gl!r} ({exc}); use egl or osmesa, or unset MUJOCO_GL") from exc
    try:
        drive = simulate(scenario, out, frames=frames, size=size, seed=seed, progress=progress, kitti_root=kitti_root, realism=realism,
                         world_style=world_style)  # fmt: skip
    except (SimulationError, ValueError, FileNotFoundError) as exc:
        raise StereoVOError(str(exc)) from exc
    return Path(drive), len(list((Path(drive) / "image_00" / "data").glob("*.png")))


def default_out(name: str) -> Path:
    """runs/NAME-<date>-<time>: where a command writes when no --out is given."""
    return Path("runs") / f"{name}-{_dt.datetime.now():%Y%m%d-%H%M%S}"


def run_drive(drive: Path, out: Path, config_path: Optional[Path] = None, first: int = 0, frames: Optional[int] = None,
              progress: bool = True, title: Optional[str] = None, quiet: bool = False, reuse_motions: bool = False,
              initial_speed: Optional[float] = None, reference_from: str = "poses", clock: str = "smoothed"):
    """Run both estimators on one drive and write the report folder; returns the metrics.

    ``reuse_motions``: take the front end's output from OUT/motions.npz of an earlier run (the
    filter and the evaluation run again, e.g. with another [nhc] configuration).
    ``initial_speed`` (m/s, forward along camera z; default 0): the start of a drive without a
    reference, whose metrics that need one are then None; a drive with a reference starts from it.
    ``reference_from``: "poses" (the drive's recorded poses), "rates" (a raw drive's OXTS rates
    dead-reckoned) or "rates-on-velocity" (that, its heading turned onto the record's own velocity;
    :meth:`StereoDataset.use_reference`). ``clock``: "smoothed" (the frames timed by the line through
    their stamps, stereovo/clock.py) or "recorded" (the stamps as written: a camera whose stamps are
    its exposures, unevenly spaced).
    """
    from stereovo.clock import clock_jitter
    from stereovo.datasets import open_dataset
    from stereovo.io import load_motions, read_metrics_json, replacing_folder, save_motions
    from stereovo.pipeline import run
    from stereovo.reference import extrapolated_start_note
    from stereovo.report import check_out_folder, image_folders, print_results_table, write_run_report

    config = load_config(config_path)
    ds = open_dataset(drive).use_clock(clock)  # the whole drive's clock, before any cut
    if first or frames is not None:
        ds = ds.limit(first, frames)
    if ds.reference is not None or reference_from != "poses":
        ds.use_reference(reference_from)
    note = None if ds.reference is None else extrapolated_start_note(ds.reference.T_enu_cam0, ds.reference_timestamps)
    if initial_speed is not None and not math.isfinite(initial_speed):
        raise StereoVOError(f"--initial-speed {initial_speed}: not a finite speed (m/s)")
    check_out_folder(out, inside_forbidden=image_folders(ds))  # before the first frame, not after the VO pass
    jitter = {f"{k}_ms": 1e3 * v for k, v in clock_jitter(ds.recorded_timestamps, ds.timestamps).items()}
    if not quiet:
        console.print(f"[bold]{ds.name}[/] {escape(str(drive))}: {len(ds)} frames, {ds.rig.width}x{ds.rig.height}, "
                      f"fx {ds.rig.fx:.1f} px, baseline {ds.rig.baseline:.3f} m")  # fmt: skip
        if ds.reference is None:
            console.print(f"[yellow]no reference[/] (no poses file or OXTS): poses and motions only, starting at "
                          f"{initial_speed or 0.0:g} m/s (--initial-speed)")  # fmt: skip
        elif initial_speed is not None:
            console.print("[yellow]--initial-speed ignored[/]: the drive's reference gives the initial velocity")
        if note:
            console.print(f"[yellow]reference:[/] {escape(note)}")
        if jitter["offset_max_ms"] > 0.0:
            console.print(f"frame clock: the recorded stamps sit {jitter['offset_std_ms']:.2f} ms RMS ({jitter['offset_max_ms']:.2f} ms "
                          "at most) off a local line through them; the frames are timed by the line (stereovo/clock.py; "
                          "--clock recorded keeps the stamps)")  # fmt: skip
    motions_file = out / "motions.npz"
    motions = load_motions(motions_file) if reuse_motions and motions_file.exists() else None
    if motions is not None:  # the front end will not run: keep the speed the earlier run measured
        old, _ = read_metrics_json(out / "metrics.json")
        fps_vo, fps_nhc = old["vo"].frames_per_second, old["vo_nhc"].frames_per_second
    result = run(ds, config, progress=progress, name=title or drive.name, motions=motions, initial_speed=initial_speed or 0.0)
    if motions is None:
        fps_vo = len(ds) / result.vo_seconds
        fps_nhc = len(ds) / (result.vo_seconds + result.filter_seconds)
    extra = {
        "config": config,
        "drive": str(drive.resolve()),
        "flagged_epochs": [{"index": m.index, "status": m.status.value, "message": m.message} for m in result.flagged],
        "nhc_applied_fraction": float(result.nhc_applied[1:].mean()) if len(ds) > 1 else 0.0,
        "filter_ms_per_epoch": 1e3 * result.filter_seconds / max(len(ds) - 1, 1),
        # the stereo disparity offset the last epoch was triangulated with (stereovo/disparity_offset.py)
        "disparity_offset_px": float(result.motions[-1].disparity_offset) if result.motions else 0.0,
        "reference_note": note,
        "frame_clock": {"clock": clock} | jitter,  # the recorded stamps against the frames' clock (stereovo/clock.py)
        "initial_velocity": "the reference's first interval" if ds.reference is not None else
                            f"{initial_speed or 0.0:g} m/s forward along camera z (--initial-speed), no turn",
    }  # fmt: skip
    estimates = {"vo": result.T_enu_vo, "vo_nhc": result.T_enu_vo_nhc}
    gnss = result.extra.get("gnss")
    if gnss is not None:  # issue 17: the estimators with GNSS and the outages (stereovo/outages.py)
        from stereovo.outages import gnss_meta

        estimates.update(gnss.T_enu)
        extra.update(gnss_meta(result, ds.reference, estimates, config))
    try:  # into a folder beside OUT, renamed into place when every file is written
        with replacing_folder(out) as tmp:
            if motions is None:
                save_motions(tmp / "motions.npz", result.motions)
            else:
                shutil.copy2(motions_file, tmp / "motions.npz")
            metrics = write_run_report(tmp, title or drive.name, ds.reference, estimates,
                                       result.timestamps, extra, {"vo": fps_vo, "vo_nhc": fps_nhc})  # fmt: skip
            if gnss is not None and ds.reference is not None:
                from stereovo.outages import write_outage_files

                write_outage_files(tmp, title or drive.name, result.timestamps, ds.reference.T_enu_cam0, estimates, extra["outages"])
    except OSError as exc:
        raise StereoVOError(f"results not written, {out} left as it was: {exc}") from exc
    if not quiet:
        from stereovo.report import NO_REFERENCE

        print_results_table(metrics, title=f"{title or drive.name}: {len(ds)} frames", console=console,
                            caption=NO_REFERENCE if ds.reference is None else None)  # fmt: skip
        if ds.reference is None:
            from stereovo.evaluation import horizontal_distance

            console.print(f"estimated horizontal path: VO {horizontal_distance(result.T_enu_vo):.1f} m, "
                          f"VO+NHC {horizontal_distance(result.T_enu_vo_nhc):.1f} m")  # fmt: skip
        if result.flagged:
            console.print(f"[yellow]{len(result.flagged)} flagged epoch(s)[/]; first: {escape(result.flagged[0].message)}")
        if gnss is not None:
            console.print(f"GNSS: {escape(extra['gnss']['source'])}; {len(extra['outages'])} outage(s) in outages.md")
        if extra["disparity_offset_px"] != config.motion.disparity_offset:
            console.print(f"stereo disparity offset estimated: {extra['disparity_offset_px']:+.3f} px")
        console.print(f"NHC applied at {100 * extra['nhc_applied_fraction']:.0f}% of epochs; files in {escape(str(out))}")
    return metrics


def calibrate_right_scale(drive: Path, config_path: Optional[Path] = None, first: int = 0, frames: Optional[int] = None,
                          reference_from: str = "rates", out: Optional[Path] = None, progress: bool = True):  # fmt: skip
    """``[motion] right_column_scale`` for a rig from one of its drives (stereovo.right_scale.calibrate):
    the table of VO's yaw-rate bias at each scale and the zero crossing printed, and with ``out`` a
    TOML file holding the value, written only where the drive tells the scale. Returns the fit."""
    from stereovo.io import write_text_atomic
    from stereovo.right_scale import RESOLVED_SIGMA, calibrate
    from stereovo.scoring import referenced_drive

    config = load_config(config_path)
    if out is not None and out.is_dir():
        raise StereoVOError(f"--out {out}: a folder; give the TOML file to write")
    ds = referenced_drive(drive, first, frames, reference_from, "calibrate against")
    console.print(f"[bold]{ds.name}[/] {escape(str(drive))}: {len(ds)} frames; yaw rate against {escape(ds.reference.source)}")
    fit = calibrate(ds, config, progress=progress)
    console.print("scale      yaw-rate bias (mrad/s)")
    for s, m, e in fit.biases:
        console.print(f"{s:+.1e}   {1e3 * m:+.3f} +- {1e3 * e:.3f}")
    console.print(f"slope {fit.slope:+.2f} mrad/s per 1e-3 of scale; the bias is zero at right_column_scale = "
                  f"[bold]{fit.scale:+.2e}[/] +- {fit.sigma:.1e}")  # fmt: skip
    if not fit.resolved:
        sem = 1e3 * sum(e for _, _, e in fit.biases) / len(fit.biases)
        raise StereoVOError(f"{drive}: this drive does not tell the scale (standard error {fit.sigma:.1e}, above {RESOLVED_SIGMA:.0e}: "
                            f"the bias known to {sem:.2f} mrad/s, its slope {fit.slope:+.2f} mrad/s per 1e-3); calibrate on a "
                            "longer drive, one with turns, or against a sounder reference")  # fmt: skip
    if out is not None:
        write_text_atomic(out, f"# stereovo calibrate {drive.name}: VO's yaw-rate bias against {ds.reference.source} is zero here\n"
                               f"# (standard error {fit.sigma:.1e}; python -m bench.right_scale explains the method)\n"
                               f"[motion]\nright_column_scale = {fit.scale:.3e}\n")  # fmt: skip
        console.print(f"wrote {escape(str(out))}")
    return fit
