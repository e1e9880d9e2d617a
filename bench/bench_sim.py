"""Benchmark of the MuJoCo testbench: stereo pairs rendered per second at 1384x1032 and memory.

    PYTHONPATH=. python bench/bench_sim.py [--scenario scenarios/residential_3.toml] [--frames 1200]
                                            [--e2e-frames 300] [--no-write]

1. Rendering: the scenario is driven (physics and driver as in ``simulate``) and every frame
   rendered as a grey stereo pair, without writing files: pairs per second (wall clock and the
   process's CPU time, which includes Mesa's rasterizer threads), where the time goes (physics,
   render-model rebuilds, rendering), and the resident memory every 100 frames (flat in route length
   means it does not grow as the car moves through new parts of the world).
2. End to end: ``sim.simulate`` writing a KITTI raw drive (PNG encoding included) for
   ``--e2e-frames`` frames of a short scenario.

Writes its section ``sim`` of results/performance.md (machine, settings, figures).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.perf_report import machine, peak_rss_mib, update_section  # noqa: E402


def rss_mib() -> float:
    """Current resident memory (MiB) from /proc (peak_rss_mib gives the high-water mark)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


def bench_render(scenario: Path, frames: int) -> dict:
    import numpy as np

    from sim.drive import _render_frame, physics_run
    from sim.render import StereoRenderer
    from sim.scene import SceneOptions
    from sim.textures import ensure_textures
    from sim.windows import RenderWindows, texture_cache

    t0 = time.perf_counter()
    run = physics_run(scenario)
    rig = run.scenario.rig()
    renderer = StereoRenderer(rig)
    windows = RenderWindows(run.world, ensure_textures(texture_cache(Path(tempfile.gettempdir()))), rig, SceneOptions())
    setup_s = time.perf_counter() - t0
    n = min(frames, run.default_frames())
    times = run.times(n)
    phys = win = render = 0.0
    rss = []
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(n):
        a = time.perf_counter()
        tr = run.advance(float(times[k]))
        b = time.perf_counter()
        builds = windows.builds
        _render_frame(renderer, windows, tr, None, run.world, run.scenario, k, float(times[k]))
        c = time.perf_counter()
        renderer.render_pair()
        d = time.perf_counter()
        phys += b - a
        rebuilt = windows.builds > builds  # this frame's set-up included building a render model
        win += (c - b) if rebuilt else 0.0
        render += (d - c) + (0.0 if rebuilt else c - b)
        if k % 100 == 0:
            rss.append((k, rss_mib()))
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rss.append((n, rss_mib()))
    renderer.close()
    steady = [m for k, m in rss if k >= 200] or [m for _, m in rss]
    return {
        "scenario": run.scenario.name, "frames": n, "distance_m": float(run.driver.state.s), "setup_s": setup_s,
        "pairs_per_s": n / wall, "cpu_ms_per_pair": 1e3 * cpu / n, "wall_ms_per_pair": 1e3 * wall / n,
        "physics_ms": 1e3 * phys / n, "render_ms": 1e3 * render / n, "rebuild_ms": 1e3 * win / n,
        "rebuilds": windows.builds, "rss": rss, "rss_growth_mib": float(np.max(steady) - np.min(steady)),
        "gl": renderer.gl_renderer,
    }  # fmt: skip


def bench_e2e(frames: int) -> dict:
    from sim.drive import simulate

    out = Path(tempfile.mkdtemp(prefix="stereovo_bench_sim_"))
    try:
        t0 = time.perf_counter()
        drive = simulate(REPO / "scenarios" / "residential_1.toml", out, frames=frames, progress=False)
        wall = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in drive.rglob("*.png"))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"frames": frames, "wall_s": wall, "frames_per_s": frames / wall, "png_mib_per_pair": size / frames / 2**20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "residential_3.toml")
    ap.add_argument("--frames", type=int, default=1200)
    ap.add_argument("--e2e-frames", type=int, default=300)
    ap.add_argument("--no-write", action="store_true", help="do not update results/performance.md")
    args = ap.parse_args()
    import sim.gl  # noqa: F401  (backend before anything imports mujoco)

    r = bench_render(args.scenario, args.frames)
    e = bench_e2e(args.e2e_frames) if args.e2e_frames > 0 else None
    lines = [
        "## Testbench (sim): stereo rendering at 1384x1032",
        "",
        f"Machine: {machine()}; load average at the end {os.getloadavg()[0]:.2f} (the 2 cores may be shared).",
        f"OpenGL: {r['gl']} via MUJOCO_GL={os.environ.get('MUJOCO_GL')}, LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset (Mesa: one per core)')}.",
        "",
        "| measure | value |",
        "| --- | --- |",
        f"| rendering: stereo pairs per second (wall clock) | **{r['pairs_per_s']:.1f}** |",
        f"| rendering: wall / CPU time per pair (ms) | {r['wall_ms_per_pair']:.1f} / {r['cpu_ms_per_pair']:.1f} |",
        f"| of which physics + driver / render-model rebuilds / rendering (ms per frame) | {r['physics_ms']:.1f} / {r['rebuild_ms']:.1f} / {r['render_ms']:.1f} |",
        f"| frames, distance, render models built | {r['frames']}, {r['distance_m']:.0f} m of {r['scenario']}, {r['rebuilds']} |",
        f"| resident memory every 100 frames (MiB) | {', '.join(f'{m:.0f}' for _, m in r['rss'])} |",
        f"| memory growth after frame 200 (MiB) | {r['rss_growth_mib']:.0f} |",
        f"| peak resident memory (MiB) | {peak_rss_mib():.0f} |",
    ]
    if e is not None:
        lines += [
            f"| end to end (simulate, PNG files written): frames per second | {e['frames_per_s']:.1f} ({e['frames']} frames in {e['wall_s']:.1f} s, start-up included) |",
            f"| PNG size per stereo pair (MiB) | {e['png_mib_per_pair']:.2f} |",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        print(f"written to {update_section('sim', text)}")


if __name__ == "__main__":
    main()
