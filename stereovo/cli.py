"""The ``stereovo`` command line (typer): simulate, run, eval, demo, bench, calibrate, campaign."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.text import Text

from stereovo.app import default_out as _default_out
from stereovo.app import run_drive, simulate_drive
from stereovo.errors import StereoVOError

app = typer.Typer(
    help="Stereo visual odometry with a non-holonomic constraint (NHC), and its MuJoCo testbench.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help: typer's rich panels print "<bool>" beside every flag
)
console = Console()
err_console = Console(stderr=True, soft_wrap=True)  # no wrapping inside file names

REPO = Path(__file__).resolve().parents[1]


def _fail(exc: Exception) -> None:
    """One line on stderr, exit code 2. The message is plain text, never rich markup: "[tracking]",
    "[speed]" or a path with brackets must print as written (markup would delete or choke on them)."""
    err_console.print(Text.assemble(("error:", "bold red"), " ", str(exc)), highlight=False)
    raise typer.Exit(2)


REFERENCE_FROM_HELP = ("poses: the drive's recorded poses (OXTS positions and attitude, or the sequence's poses file); "
                       "rates: a raw drive's OXTS velocities and gyros dead-reckoned, sounder over a short extract "
                       "whose positions wander (results/kitti/reference_error.md); rates-on-velocity: that, its heading "
                       "turned onto the record's own velocity (the record's heading error taken out)")


@app.command("run")
def run_cmd(
    drive: Path = typer.Argument(..., help="a KITTI raw drive (<date>/<date>_drive_NNNN_sync) or odometry sequence (sequences/XX)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="results folder, replaced whole by this run's files (an earlier run's folder only; default: runs/<drive>-<time>)"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="TOML configuration (see stereovo/config.py)"),
    first: int = typer.Option(0, help="first frame"),
    frames: Optional[int] = typer.Option(None, help="number of frames (default: all)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    initial_speed: Optional[float] = typer.Option(None, "--initial-speed", metavar="M_PER_S", help="speed at the first frame, forward along camera z, for a drive without a reference (no poses file or OXTS; default 0); a drive with one starts from it"),
    reference_from: str = typer.Option("poses", "--reference-from", help=REFERENCE_FROM_HELP),
    clock: str = typer.Option("smoothed", "--clock", help="smoothed: the frames timed by a local line through their stamps "
                              "(KITTI's stamps are the images' arrival, stereovo/clock.py); recorded: the stamps as written "
                              "(a camera whose stamps are its exposures, unevenly spaced)"),
) -> None:
    """Run VO and VO+NHC on one drive; write metrics.json, poses, errors.csv and figures (a drive without a reference: the poses, motions.npz and trajectories.png, metrics that need a reference null)."""
    try:
        run_drive(drive, out or _default_out(drive.name), config, first, frames, progress, initial_speed=initial_speed,
                  reference_from=reference_from, clock=clock)
    except StereoVOError as exc:
        _fail(exc)


@app.command("eval")
def eval_cmd(
    poses: Path = typer.Argument(..., help="camera-0 poses, one line a frame (KITTI: 3x4 row-major; TUM: t x y z qx qy qz qw)"),
    reference: Path = typer.Option(..., "--reference", "-r", help="the drive whose reference scores them (raw drive or odometry sequence)"),
    fmt: str = typer.Option("kitti", "--format", "-f", help="kitti or tum"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="results folder, replaced whole by this evaluation's files (an earlier run's folder only; default: runs/eval-<poses>-<time>)"),
    first: int = typer.Option(0, help="first frame of the drive the poses start at (as run --first)"),
    frames: Optional[int] = typer.Option(None, help="number of frames (as run --frames; default: all)"),
    name: str = typer.Option("estimate", help="the estimator's name in metrics.json and the figures"),
    reference_from: str = typer.Option("poses", "--reference-from", help=REFERENCE_FROM_HELP),
) -> None:
    """Score any camera-0 pose file (ours, libviso2's, ORB-SLAM's) against a drive's reference, with run's metrics and figures."""
    from stereovo.report import print_results_table
    from stereovo.scoring import eval_pose_file

    out = out or _default_out(f"eval-{poses.stem}")
    try:
        metrics = eval_pose_file(poses, reference, out, fmt.lower(), first, frames, name, reference_from=reference_from)
    except StereoVOError as exc:
        _fail(exc)
    print_results_table(metrics, title=f"{poses.name} against {reference.name}", console=console)
    console.print(f"files in {out}")


def _check_world_style(name: str) -> None:
    """``--world-style NAME`` is one of sim.world.STYLES (checked before any route is simulated)."""
    from sim.scenario import ScenarioError, world_style

    try:
        world_style(name, "--world-style")
    except ScenarioError as exc:
        _fail(StereoVOError(str(exc)))


def _parse_size(size: str) -> tuple[int, int]:
    """``--size WxH``, each side within the simulator's limits (checked before MuJoCo is even imported)."""
    from sim.rig import MAX_IMAGE_SIDE, MIN_IMAGE_SIDE  # no MuJoCo in sim.rig

    try:
        w, h = (int(x) for x in size.lower().split("x"))
    except ValueError:
        _fail(StereoVOError(f"--size {size!r}: expected WxH, e.g. 1384x1032"))
    if not (MIN_IMAGE_SIDE <= w <= MAX_IMAGE_SIDE and MIN_IMAGE_SIDE <= h <= MAX_IMAGE_SIDE):
        _fail(StereoVOError(f"--size {size}: each side must be {MIN_IMAGE_SIDE} to {MAX_IMAGE_SIDE} pixels"))
    return w, h


@app.command()
def simulate(
    scenario: Path = typer.Argument(..., help="scenario file (TOML), e.g. scenarios/straight_200m.toml"),
    out: Path = typer.Option(..., "--out", "-o", help="output root: <out>/<date>/<date>_drive_NNNN_sync (an existing drive of the same scenario, seed and size is resumed)"),
    frames: Optional[int] = typer.Option(None, help="stop after this many frames"),
    size: Optional[str] = typer.Option(None, metavar="WxH", help="image size WxH, each side 16 to 8192 pixels (default: the scenario's, usually 1384x1032)"),
    seed: Optional[int] = typer.Option(None, help="world seed (default: the scenario's)"),
    kitti_root: Optional[Path] = typer.Option(None, envvar="STEREOVO_KITTI", help="KITTI root for replay scenarios"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    realism: Optional[str] = typer.Option(None, help="sensor realism profile: clean or kitti (default: the scenario's [realism], else clean)"),
    world_style: Optional[str] = typer.Option(None, help="world style instead of the scenario's [world]: suburban or kitti (the real streets' walls and parking)"),
) -> None:
    """Simulate a drive with the MuJoCo testbench, written in KITTI raw layout (resumable)."""
    wh = None if size is None else _parse_size(size)
    if world_style is not None:
        _check_world_style(world_style)
    try:
        drive, n_written = simulate_drive(scenario, out, frames=frames, size=wh, seed=seed, progress=progress,
                                          kitti_root=kitti_root, realism=realism, world_style=world_style)  # fmt: skip
    except StereoVOError as exc:
        _fail(exc)
    console.print(f"drive written to {escape(str(drive))}")
    if frames is not None and n_written > frames:  # simulate never deletes frames already rendered
        console.print(f"note: --frames {frames}, but the drive already held {n_written} frames; all {n_written} are kept")


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="where the drive and the results go"),
    scenario: Path = typer.Option(REPO / "scenarios" / "demo_residential.toml", help="the built-in short residential drive"),
    frames: Optional[int] = typer.Option(None, help="limit the drive to this many frames"),
) -> None:
    """Simulate a short residential drive, run VO and VO+NHC, print the table and write the figures."""
    console.print(f"[bold]1/2 simulating[/] {escape(scenario.name)} (cached in {escape(str(out / 'drive'))})")
    try:
        drive, _ = simulate_drive(scenario, out / "drive", frames=frames, progress=True, what="the demo")
        console.print("[bold]2/2 estimating[/] VO and VO+NHC")
        run_drive(drive, out / "results", title=f"demo: {scenario.stem}")
    except StereoVOError as exc:
        _fail(exc)


@app.command()
def bench(
    kitti_root: Optional[Path] = typer.Option(None, help="KITTI root holding raw drives (<date>/<date>_drive_NNNN_sync); with --sim: where the replays' OXTS records are"),
    sim: bool = typer.Option(False, "--sim", help="the long simulated routes and the simulated replays of the paper's drives"),
    kitti_odometry: Optional[Path] = typer.Option(None, help="KITTI odometry root (sequences/XX, poses/XX.txt): every sequence with poses, the devkit's t_err / r_err"),
    out: Optional[Path] = typer.Option(None, help="results folder (default results/kitti, results/sim or results/kitti-odometry)"),
    drives_dir: Path = typer.Option(Path("drives"), help="where simulated drives are generated and cached"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="TOML configuration"),
    reuse_motions: bool = typer.Option(False, help="re-run only the filter on the motion streams of an earlier bench"),
    realism: Optional[str] = typer.Option(None, help="with --sim: render the routes with this realism profile (clean, kitti; default: each scenario's)"),
    size: Optional[str] = typer.Option(None, metavar="WxH", help="with --sim: image size instead of the scenarios' (e.g. 1242x375, KITTI's)"),
    only: Optional[list[str]] = typer.Option(None, help="with --sim: only these routes (scenario names, repeatable, e.g. --only residential_1)"),
    world_style: Optional[str] = typer.Option(None, help="with --sim: build every route's world in this style (suburban, kitti: the real streets' walls and parking) instead of the scenarios'"),
) -> None:
    """The paper's tables on its three KITTI drives (--kitti-root), on the simulated routes (--sim), or the
    KITTI odometry benchmark's sequences (--kitti-odometry)."""
    from stereovo.bench import bench_kitti, bench_kitti_odometry, bench_sim, sim_scenarios

    if kitti_odometry is not None and (kitti_root is not None or sim):
        _fail(StereoVOError("--kitti-odometry runs alone: give it without --kitti-root and --sim"))
    if not sim and (realism is not None or size is not None or only or world_style is not None):
        _fail(StereoVOError("--realism, --size, --world-style and --only choose the simulated routes: give them with --sim"))
    wh = None if size is None else _parse_size(size)
    if world_style is not None:
        _check_world_style(world_style)
    if realism is not None:
        from sim.sensor import PROFILES  # no MuJoCo here: the name is checked before any route is simulated

        if realism not in PROFILES:
            _fail(StereoVOError(f"--realism {realism!r}: not a realism profile (known: {', '.join(sorted(PROFILES))})"))
    scenarios = None
    if only:
        known = {p.stem: p for p in sim_scenarios()}
        unknown = [n for n in only if n not in known]
        if unknown:
            _fail(StereoVOError(f"--only {', '.join(unknown)}: not a simulated route (known: {', '.join(sorted(known))})"))
        scenarios = [known[n] for n in only]
    if kitti_root is None and not sim and kitti_odometry is None:
        _fail(StereoVOError("give --kitti-root ROOT (the paper's KITTI drives), --sim (with --kitti-root for the replays) "
                            "or --kitti-odometry ROOT (the odometry sequences with poses)"))  # fmt: skip
    try:
        if kitti_odometry is not None:
            paths = bench_kitti_odometry(kitti_odometry, out or REPO / "results" / "kitti-odometry", config, console=console,
                                         reuse_motions=reuse_motions)  # fmt: skip
        elif sim:
            root = kitti_root or (Path(os.environ["STEREOVO_KITTI"]) if os.environ.get("STEREOVO_KITTI") else None)
            paths = bench_sim(out or REPO / "results" / "sim", drives_dir, config, kitti_root=root, console=console,
                              scenarios=scenarios, reuse_motions=reuse_motions, realism=realism, size=wh,
                              world_style=world_style)  # fmt: skip
        else:
            paths = bench_kitti(kitti_root, out or REPO / "results" / "kitti", config, console=console, reuse_motions=reuse_motions)
    except StereoVOError as exc:
        _fail(exc)
    console.print(f"wrote {escape(str(paths['markdown']))}")


@app.command()
def calibrate(
    drive: Path = typer.Argument(..., help="a drive of the rig with a reference whose yaw rate is gyro-grade (a KITTI raw drive with its OXTS record)"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="TOML configuration the VO runs with (its right_column_scale is swept)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="TOML file to write the [motion] right_column_scale into"),
    first: int = typer.Option(0, help="first frame"),
    frames: Optional[int] = typer.Option(None, help="number of frames (default: all)"),
    reference_from: str = typer.Option("rates", "--reference-from", help=REFERENCE_FROM_HELP),
    progress: bool = typer.Option(True, help="show a progress bar"),
) -> None:
    """Calibrate [motion] right_column_scale, the right image's column scale, from a drive: the scale where VO's yaw-rate bias against the reference is zero (stereovo/right_scale.py)."""
    from stereovo.app import calibrate_right_scale

    try:
        calibrate_right_scale(drive, config, first, frames, reference_from, out, progress)
    except StereoVOError as exc:
        _fail(exc)


@app.command()
def campaign(
    file: Path = typer.Argument(..., help="campaign file (TOML), e.g. campaigns/nhc_gain.toml"),
    out: Path = typer.Option(..., "--out", "-o", help="campaign folder: records/, records.parquet, report.md, figures/ (a rerun skips the records done)"),
    workers: int = typer.Option(2, help="worker processes of the local cluster (one thread each)"),
    scheduler: Optional[str] = typer.Option(None, metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786) instead of a local cluster"),
    seeds: Optional[int] = typer.Option(None, help="world seeds 0..N-1 per scenario, instead of the file's"),
    frames: Optional[int] = typer.Option(None, help="frames per drive, instead of the file's"),
    size: Optional[str] = typer.Option(None, metavar="WxH", help="image size, instead of the file's"),
    profile: Optional[list[str]] = typer.Option(None, "--profile", help="realism profile(s) to run, instead of the file's (repeatable)"),
    scenario: Optional[list[str]] = typer.Option(None, "--scenario", help="only this scenario of the file's (by name; repeatable)"),
    keep_drives: bool = typer.Option(False, "--keep-drives", help="keep the simulated drives in OUT/drives (default: deleted after use)"),
    limit: Optional[int] = typer.Option(None, help="run at most this many drives now (the rest on a later run)"),
    memory_limit: str = typer.Option("3GiB", help="memory per local worker (Dask's format)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
) -> None:
    """Run a campaign of drives (scenario x seed x realism profile) through every configuration on Dask; write the records and the verdict report."""
    from stereovo.campaign import load_campaign, run_campaign

    wh = None if size is None else _parse_size(size)
    try:
        spec = load_campaign(file, seeds=seeds, frames=frames, size=wh, profiles=profile or None, scenarios=scenario or None)
        s = run_campaign(spec, out, workers=workers, scheduler=scheduler, keep_drives=keep_drives, limit=limit,
                         memory_limit=memory_limit, console=console, progress=progress)  # fmt: skip
    except StereoVOError as exc:
        _fail(exc)
    console.print(f"{s.ok} records ok, {s.failed} failed, {s.skipped} skipped (done before), {s.planned} planned; "
                  f"{s.drives_run} drive(s) in {s.seconds:.0f} s")  # fmt: skip
    for line in s.failures[:10]:
        console.print(Text(f"failed: {line}", style="yellow"))
    if s.report is not None:
        console.print(f"report: {escape(str(s.report))}")


@app.command()
def version() -> None:
    """Print the version."""
    from stereovo import __version__

    typer.echo(__version__)


if __name__ == "__main__":
    app()
