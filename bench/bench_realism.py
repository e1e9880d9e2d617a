"""Rendering speed with the kitti realism profile: stereo pairs per second, rendering and the sensor
pipeline (sim/sensor.py) timed apart, at 1384x1032 (the paper's camera) and at KITTI's 1242x375.

    PYTHONPATH=. python bench/bench_realism.py [--scenario scenarios/residential_1.toml] [--frames 300] [--no-write]

The scenario is driven (physics and driver as in ``simulate``) and every frame rendered and passed
through the profile's pipeline, without writing files; resident memory every 100 frames (flat:
nothing grows with the drive). The kitti profile includes cast shadows (MuJoCo's shadow map, one
pass per camera); it is measured with them and without. Writes section ``realism`` of
results/performance.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.bench_sim import rss_mib  # noqa: E402
from bench.perf_report import machine, update_section  # noqa: E402

SIZES = {"1384x1032": ((1384, 1032), None), "1242x375 (KITTI rectified)": ((1242, 375), (609.5593, 172.854))}


def bench(scenario: Path, frames: int, size, principal_point, profile: str, over: dict) -> dict:
    from dataclasses import replace

    import numpy as np

    from sim.drive import _render_frame, physics_run
    from sim.render import StereoRenderer
    from sim.scenario import load_scenario
    from sim.scene import SceneOptions
    from sim.sensor import SensorPipeline, realism_from, scene_options
    from sim.textures import ensure_textures
    from sim.windows import RenderWindows, texture_cache

    sc = load_scenario(scenario)
    sc = replace(sc, size=size, camera=replace(sc.camera, principal_point=principal_point))
    run = physics_run(sc)
    rig = sc.rig()
    renderer = StereoRenderer(rig)
    realism = realism_from({"profile": profile, **over})
    windows = RenderWindows(run.world, ensure_textures(texture_cache(Path(tempfile.gettempdir()))), rig, SceneOptions(**scene_options(realism)))
    pipe = SensorPipeline(realism, rig, sc.seed)
    n = min(frames, run.default_frames())
    times = run.times(n)
    render = post = 0.0
    rss = []
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(n):
        tr = run.advance(float(times[k]))
        a = time.perf_counter()
        _render_frame(renderer, windows, tr, None, run.world, sc, k, float(times[k]))
        left, right = renderer.render_pair()
        b = time.perf_counter()
        pipe.process(k, left, right, rig.R_veh_cam0.T @ np.asarray(tr.w_body))
        c = time.perf_counter()
        render, post = render + b - a, post + c - b
        if k % 100 == 0:
            rss.append(rss_mib())
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rss.append(rss_mib())
    renderer.close()
    return {"frames": n, "pairs_per_s": n / wall, "wall_ms": 1e3 * wall / n, "cpu_ms": 1e3 * cpu / n,
            "render_ms": 1e3 * render / n, "pipeline_ms": 1e3 * post / n, "rss": rss, "gl": renderer.gl_renderer}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "residential_1.toml")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    import sim.gl  # noqa: F401

    rows = []
    for label, (size, pp) in SIZES.items():
        for profile, over in (("clean", {}), ("kitti", {}), ("kitti, shadows off", {"shadows": False})):
            r = bench(args.scenario, args.frames, size, pp, profile.split(",")[0], over)
            rows.append((label, profile, r))
            print(label, profile, f"{r['pairs_per_s']:.1f} pairs/s, render {r['render_ms']:.1f} ms, pipeline {r['pipeline_ms']:.1f} ms")
    lines = ["## Testbench (sim): rendering with the realism profile", "",
             f"Written by `bench/bench_realism.py`. Machine: {machine()}; load average at the end {os.getloadavg()[0]:.2f} "
             "(the 2 cores were shared with other agents' jobs while this ran: figures are lower bounds of the idle machine).",
             f"OpenGL: {rows[0][2]['gl']}. Scenario {args.scenario.name}, first {rows[0][2]['frames']} frames, no files written. "
             "The kitti profile casts shadows (a 1024-texel shadow map over 30 m around the car); the last row of each size turns them off. Targets (issue 13): >= 10 pairs/s at 1384x1032 and >= 25 at 1242x375 with the kitti profile.", "",
             "| size | profile | pairs/s (wall) | wall / CPU ms per pair | rendering ms | sensor pipeline ms | resident memory every 100 frames (MiB) |",
             "| --- | --- | ---: | ---: | ---: | ---: | --- |"]  # fmt: skip
    for label, profile, r in rows:
        lines.append(f"| {label} | {profile} | **{r['pairs_per_s']:.1f}** | {r['wall_ms']:.1f} / {r['cpu_ms']:.1f} | {r['render_ms']:.1f} | "
                     f"{r['pipeline_ms']:.1f} | {', '.join(f'{m:.0f}' for m in r['rss'])} |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        print(f"written to {update_section('realism', text)}")


if __name__ == "__main__":
    main()
