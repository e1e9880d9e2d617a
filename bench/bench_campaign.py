"""Benchmark of the campaign engine: drives per hour with 1 and 2 Dask workers, and the engine's
overhead against the same drives run in a plain loop.

    PYTHONPATH=. python bench/bench_campaign.py [--scenarios turn_90 s_curve ...] [--seeds 2]
                                                [--frames 60] [--size 640x480] [--full-frames 60] [--no-write]

1. A plain loop: ``stereovo.campaign.drive_task`` on each drive in this process, one after the
   other (the same simulation, front end and filters, records returned, nothing distributed),
   after one warm-up drive that loads the modules and the GL context.
2. ``run_campaign`` on a fresh folder with ``--workers 1``, then ``--workers 2`` (a LocalCluster
   started and stopped by each run, its start-up and the workers' imports counted): wall time,
   drives per hour, and the overhead of one worker against the loop, (T_1 - T_loop) / T_loop.
3. The cost of a full-size drive (the scenario's 1384x1032) per frame in the loop, for the
   README's estimate of a 100-drive campaign.

The 2 cores are shared with other jobs: the load average before and after each stage is written
beside the figures, and CPU seconds (this process and its threads; the workers' own from their
records) beside the wall clock. Writes results/campaign_scaling.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.perf_report import machine  # noqa: E402


def loadavg() -> str:
    try:
        return " / ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def children_cpu() -> float:
    """CPU seconds of this process's ended children and theirs (the nannies, and the workers they waited for)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def idle_engine_cpu(workers: int, seconds: float) -> float:
    """CPU seconds per second that a started, idle LocalCluster costs (scheduler and client in this
    process, nannies and workers: heartbeats, monitors), read with psutil while the processes live."""
    import psutil

    from stereovo.campaign import make_cluster

    me = psutil.Process()

    def cpu() -> float:
        total = 0.0
        for p in [me, *me.children(recursive=True)]:
            try:
                t = p.cpu_times()
                total += t.user + t.system
            except psutil.NoSuchProcess:
                pass
        return total

    with make_cluster(workers, dashboard=False):
        time.sleep(3.0)  # let the workers finish starting
        c0 = cpu()
        time.sleep(seconds)
        return (cpu() - c0) / seconds


def campaign_file(tmp: Path, scenarios: list[str], seeds: int, frames: int, size: tuple[int, int]) -> Path:
    files = ", ".join(f'"{REPO / "scenarios" / s}.toml"' for s in scenarios)
    path = tmp / "bench_campaign.toml"
    path.write_text(f'name = "bench"\nscenarios = [{files}]\nseeds = {seeds}\nframes = {frames}\nsize = [{size[0]}, {size[1]}]\n'
                    f'[configurations]\ndefault = "default"\nrear_axle = "{REPO / "configs" / "sim_rear_axle.toml"}"\n')  # fmt: skip
    return path


def plain_loop(spec, root: Path) -> tuple[float, float, int]:
    from stereovo.campaign import code_version, drive_task

    version = code_version()
    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    for d in spec.drives:
        n += len(drive_task(d, spec.configs, version, spec.name, str(root)))
    return time.perf_counter() - t0, time.process_time() - c0, n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["turn_90", "s_curve", "straight_200m", "u_turn"])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--full-frames", type=int, default=60, help="frames of the full-size drive (0: skip)")
    ap.add_argument("--idle-seconds", type=float, default=30.0, help="how long to watch an idle 2-worker cluster")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    size = tuple(int(x) for x in args.size.split("x"))

    import pyarrow.parquet as pq

    from stereovo.campaign import code_version, drive_task, load_campaign, make_cluster, run_campaign
    from stereovo.campaign_report import write_report

    tmp = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    try:
        spec = load_campaign(campaign_file(tmp, args.scenarios, args.seeds, args.frames, size))
        n_drives = len(spec.drives)
        print(f"{n_drives} drives x {len(spec.configs)} configurations, {args.frames} frames at {args.size}; load {loadavg()}")
        drive_task(spec.drives[0], spec.configs, code_version(), spec.name, str(tmp / "warm"))  # imports, GL, textures
        rows = []
        la0 = loadavg()
        t_loop, cpu_loop, _ = plain_loop(spec, tmp / "loop")
        rows.append(("plain loop (this process)", 0, t_loop, cpu_loop, la0, loadavg(), t_loop))
        print(f"loop: {t_loop:.1f} s wall, {cpu_loop:.1f} s CPU")
        startup = {}
        engine_cpu = {}
        for workers in (1, 2):
            t0, cpu0 = time.perf_counter(), time.process_time() + children_cpu()
            with make_cluster(workers, dashboard=False) as cluster:
                t_cluster = time.perf_counter() - t0
                # warm-up: one drive per worker (imports, GL context, first render), other seeds than the timed ones
                warm = load_campaign(campaign_file(tmp, args.scenarios[:1], workers, args.frames, size))
                warm.drives = [dataclasses.replace(d, seed=1000 + i) for i, d in enumerate(warm.drives)]
                run_campaign(warm, tmp / f"warm{workers}", scheduler=cluster.scheduler_address, progress=False, report=False)
                warm_cpu = sum({r["drive_id"]: r["task_cpu_seconds"] for r in pq.read_table(tmp / f"warm{workers}" / "records.parquet").to_pylist()}.values())
                startup[workers] = (t_cluster, time.perf_counter() - t0 - t_cluster)
                la0 = loadavg()
                out = tmp / f"w{workers}"
                s = run_campaign(spec, out, scheduler=cluster.scheduler_address, progress=False, report=False)
            if s.failed or s.ok != n_drives * len(spec.configs):
                raise SystemExit(f"campaign with {workers} worker(s): {s.ok} ok, {s.failed} failed: {s.failures[:3]}")
            recs = pq.read_table(out / "records.parquet").to_pylist()
            if workers == 1:  # the report, once: a fixed cost per campaign, not the engine's
                t0 = time.perf_counter()
                write_report(pq.read_table(out / "records.parquet"), out, "bench")
                t_report = time.perf_counter() - t0
            cpu = sum({r["drive_id"]: r["task_cpu_seconds"] for r in recs}.values())
            # everything but the tasks: cluster, scheduler, client, nannies, workers' idle and start-up
            engine_cpu[workers] = time.process_time() + children_cpu() - cpu0 - warm_cpu - cpu
            task = sum({r["drive_id"]: r["task_seconds"] for r in recs}.values())
            rows.append((f"campaign, {workers} worker(s), warm cluster", workers, s.seconds, cpu, la0, loadavg(), task))
            print(f"{workers} worker(s): {s.seconds:.1f} s wall (tasks {task:.1f} s), workers' CPU {cpu:.1f} s; "
                  f"start-up {startup[workers][0]:.1f} s + warm-up {startup[workers][1]:.1f} s")
        idle = idle_engine_cpu(2, args.idle_seconds)
        print(f"idle 2-worker cluster: {idle:.4f} CPU s per s")
        full = None
        if args.full_frames:
            fspec = load_campaign(campaign_file(tmp, args.scenarios[:1], 1, args.full_frames, (1384, 1032)))
            t0 = time.perf_counter()
            rec = drive_task(fspec.drives[0], fspec.configs, code_version(), "bench", str(tmp / "full"))[0]
            full = (time.perf_counter() - t0, rec["sim_seconds"], rec["vo_seconds"], args.full_frames)
            print(f"full size: {full[0]:.1f} s for {args.full_frames} frames")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    t1, t2 = rows[1][2], rows[2][2]
    overhead = (t1 - t_loop) / t_loop
    in_task = (rows[1][6] - t_loop) / t_loop
    lines = [
        "# Campaign engine: scaling and overhead (`python bench/bench_campaign.py`)",
        "",
        f"Machine: {machine()}; 2 cores shared with other agents' jobs while measuring (load averages below).",
        f"Drives: {', '.join(args.scenarios)} x {args.seeds} seeds = {n_drives} drives of {args.frames} frames at "
        f"{args.size}, each through {len(spec.configs)} configurations (default, rear axle; one front end per drive).",
        "",
        "| run | wall (s) | drives / hour | CPU (s) | load avg before | after |",
        "| --- | ---: | ---: | ---: | --- | --- |",
    ]
    for name, _w, wall, cpu, la_a, la_b, *_ in rows:
        lines.append(f"| {name} | {wall:.1f} | {3600 * n_drives / wall:.0f} | {cpu:.1f} | {la_a} | {la_b} |")
    lines += [
        "",
        f"- Engine overhead, 1 worker against the loop, on a started cluster: **{100 * overhead:+.1f} %** of wall time "
        f"(scheduling, transfers, the records written by the client; the report, drawn once at the end, took "
        f"{t_report:.1f} s more); the tasks themselves took "
        f"{rows[1][6]:.1f} s inside the worker ({100 * in_task:+.1f} % against the loop).",
        f"- Once per campaign: the LocalCluster's start, {startup[1][0]:.1f} s (1 worker) / {startup[2][0]:.1f} s (2), and "
        f"each worker's first drive, which loads MuJoCo, OpenCV and the estimator and makes its GL context: "
        f"{startup[1][1]:.1f} s / {startup[2][1]:.1f} s for the warm-up drive(s), against {t_loop / n_drives:.1f} s for a "
        f"drive in the warm loop.",
        f"- CPU outside the tasks (cluster, scheduler, client, nannies, the workers' start and heartbeats), over the "
        f"cluster's whole life: {engine_cpu[1]:.1f} s with 1 worker, {engine_cpu[2]:.1f} s with 2: "
        f"{100 * engine_cpu[1] / cpu_loop:.1f} % / {100 * engine_cpu[2] / cpu_loop:.1f} % of the loop's CPU for these drives "
        f"({cpu_loop:.1f} s); the tasks' own CPU {100 * (rows[1][3] / cpu_loop - 1):+.1f} % / {100 * (rows[2][3] / cpu_loop - 1):+.1f} % "
        f"against the loop. Under contention CPU seconds are the steadier measure.",
        f"- An idle, started 2-worker cluster costs {1e3 * idle:.1f} ms of CPU per second ({100 * idle / 2:.2f} % of the two "
        f"cores; watched for {args.idle_seconds:g} s): the engine's running cost on a long campaign, beside its start-up above.",
        f"- Speed-up with 2 workers: {t1 / t2:.2f}x over 1 worker, {t_loop / t2:.2f}x over the loop (2 cores, shared).",
        "- Every stage runs OpenCV on one thread (drive_task pins it, in the loop too); BLAS is pinned in the workers only. "
        "CPU: the loop's is this process's (all threads, Mesa's included); the campaigns' the sum of the workers' task CPU "
        "from the records.",
    ]
    if full is not None:
        wall, sim_s, vo_s, nf = full
        per = wall / nf
        lines += [
            "",
            f"Full-size drive (1384x1032, {nf} frames of {args.scenarios[0]}, 2 configurations, in this process): "
            f"{wall:.1f} s, {1e3 * per:.0f} ms per frame (simulation {1e3 * sim_s / nf:.0f} ms, front end {1e3 * vo_s / nf:.0f} ms). "
            f"At that rate one worker needs about {100 * 300 * per / 3600:.1f} h for 100 short manoeuvre drives of 300 "
            f"frames and {100 * 4200 * per / 3600:.0f} h for 100 long routes of 4,200 frames (the mean of residential_1..3); "
            f"N workers on N free cores divide that by N.",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        from stereovo.io import write_text_atomic

        write_text_atomic(REPO / "results" / "campaign_scaling.md", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
