"""The drive loop: physics, driver, rendering and the KITTI writer, frame by frame.

``simulate`` is resumable: frames whose two images are already on disk are not rendered again.
Physics and ground truth are recomputed from the start on every run (a few milliseconds per
frame, and deterministic), so an interrupted run continues exactly where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim import __version__
from sim.controller import Driver, run_physics
from sim.gl import BACKEND, mujoco
from sim.gnss import add_gnss, remove_scenario_gnss
from sim.kitti_writer import DriveWriter, drive_dir
from sim.rig import RigSpec
from sim.route import LABELS
from sim.scenario import Scenario, ScenarioError, load_scenario
from sim.scene import SceneOptions
from sim.textures import ensure_textures
from sim.traffic import OncomingTraffic
from sim.truth import Truth, format_packet, oxts_packet, read_truth, slip_angle
from sim.vehicle import build_vehicle, start
from sim.windows import RenderWindows, release_free_memory, texture_cache
from sim.world import World

START_TIME = "12:00:00"


class SimulationError(RuntimeError):
    """A drive that cannot be written (e.g. the output holds a different drive)."""


@dataclass
class FrameInfo:
    """What a per-frame callback sees (tests use it to compare the files with MuJoCo itself)."""

    k: int
    t: float
    truth: Truth
    T_world_cam0: np.ndarray
    rendered: bool
    renderer: object | None  # sim.render.StereoRenderer when the frame was rendered
    vehicle: object  # sim.vehicle.VehicleModel


#: bumped when what a drive's files say changes (cached drives keyed by simulator_version are then
#: made again): 2, the OXTS vl field written with KITTI's own sign (sim/truth.py OXTS_VL_SIGN); 3, a
#: replay's frames exposed on the record's even clock, not at its stamps (sim/replay.py exposure_clock),
#: each at its instant, not at the physics step nearest it (sim/controller.py run_physics)
DRIVE_FORMAT = 3


def simulator_version() -> str:
    return f"stereovo-sim {__version__} format {DRIVE_FORMAT} (MuJoCo {mujoco.__version__})"


def _hfield(world: World, res: float = 1.0, max_cells: int = 4_000_000):
    """A height field of the world's ground for the physics (None when flat)."""
    if world.flat:
        return None
    lo, hi = world.lo + 60.0, world.hi - 60.0
    span = hi - lo
    res = max(res, math.sqrt(span[0] * span[1] / max_cells))
    nx, ny = int(span[0] / res) + 2, int(span[1] / res) + 2
    xs = np.linspace(lo[0], lo[0] + (nx - 1) * res, nx)
    ys = np.linspace(lo[1], lo[1] + (ny - 1) * res, ny)
    X, Y = np.meshgrid(xs, ys)  # rows along y, as MuJoCo's height field data
    h = world.height(np.c_[X.ravel(), Y.ravel()]).reshape(ny, nx)
    return np.array([xs[0], xs[-1]]), np.array([ys[0], ys[-1]]), h


def _check_meta(drive: Path, meta: dict) -> None:
    path = drive / "sim_meta.json"
    if not path.is_file():
        if any((drive / "image_00" / "data").glob("*.png")):
            raise SimulationError(f"{drive} holds images but no sim_meta.json: not a drive of this simulator; use another --out")
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SimulationError(f"{path} cannot be read ({exc}); delete the drive folder or use another --out") from exc
    for key in ("fingerprint", "seed", "size", "simulator"):
        if old.get(key) != meta.get(key):
            raise SimulationError(
                f"{drive} was written with {key} = {old.get(key)!r}, this run has {meta.get(key)!r}: "
                "delete that drive folder or choose another --out"
            )


def _post(img: np.ndarray, gain: float, noise: float, rng: np.random.Generator | None) -> np.ndarray:
    """Exposure gain and sensor noise on an 8-bit image."""
    if gain == 1.0 and noise <= 0.0:
        return img
    x = img.astype(np.float32) * gain
    if noise > 0.0 and rng is not None:
        x += rng.standard_normal(x.shape, dtype=np.float32) * noise
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


@dataclass
class PhysicsRun:
    """A scenario's car set up at its start: step it with ``advance(t)`` and read ``truth()``."""

    scenario: Scenario
    seed: int
    route: object
    timing: object
    frame_times: np.ndarray | None
    georef: tuple[float, float, float]
    world: World
    vehicle: object
    driver: Driver

    def advance(self, t: float) -> Truth:
        run_physics(self.vehicle, self.driver, t)
        return read_truth(self.vehicle)

    def default_frames(self) -> int:
        sc = self.scenario
        if sc.frames:
            return sc.frames
        if self.frame_times is not None:
            return len(self.frame_times)
        return int(self.timing.time_at(self.route.length) * sc.rate_hz) + 1

    def times(self, n: int) -> np.ndarray:
        if self.frame_times is not None:
            return np.asarray(self.frame_times[:n]) - self.frame_times[0]
        return np.arange(n) / self.scenario.rate_hz


def physics_run(scenario: Path | str | Scenario, seed: int | None = None, kitti_root: Path | str | None = None, rig: RigSpec | None = None) -> PhysicsRun:
    """Route, world layout, car and driver of a scenario, ready to drive (no rendering)."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, kitti_root)
    seed = sc.seed if seed is None else int(seed)
    route, timing, frame_times, georef = sc.build(seed)
    world = World(route, sc.world, seed)
    vm = build_vehicle(sc.vehicle, rig or sc.rig(), _hfield(world))
    start(vm, route.xy[0], float(route.z[0]), float(route.heading[0]), speed=float(timing.v[0]))
    return PhysicsRun(sc, seed, route, timing, frame_times, georef, world, vm, Driver(route, timing, vm))


def simulate(
    scenario: Path | str | Scenario,
    out: Path | str,
    frames: int | None = None,
    size: tuple[int, int] | None = None,
    seed: int | None = None,
    progress: bool = True,
    kitti_root: Path | str | None = None,
    on_frame: Callable[[FrameInfo], None] | None = None,
    realism: str | None = None,
    world_style: str | None = None,
) -> Path:
    """Simulate ``scenario`` into ``out`` (KITTI raw layout) and return the drive folder.

    ``frames`` limits the number of frames (default: the scenario's, or the whole route); ``size``
    (width, height) overrides the image size; ``seed`` the scenario's seed; ``realism`` the scenario's
    realism profile by name (``clean``, ``kitti``; its [realism] overrides still apply); ``world_style``
    the scenario's [world] table by a named style (sim.world.STYLES, the whole table). Frames already
    on disk from an earlier run of the same scenario, seed, size and realism are kept and not rendered again.
    """
    from dataclasses import replace

    from sim.sensor import SensorPipeline, describe, integrate_pixels, realism_from, render_rig, render_size_rig, scene_options

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, kitti_root)
    if world_style is not None:
        from sim.scenario import world_style as named_style

        sc = replace(sc, world=named_style(world_style, "--world-style"))
    if realism is not None:
        try:
            sc = replace(sc, realism={**sc.realism, "profile": realism})
            realism_from(sc.realism)
        except ValueError as exc:
            raise ScenarioError(f"--realism {realism!r}: {exc}") from exc
    profile = realism_from(sc.realism)
    rig = sc.rig(size)
    run = physics_run(sc, seed, rig=rig)
    seed, route, timing, frame_times, georef, world = run.seed, run.route, run.timing, run.frame_times, run.georef, run.world
    vm, driver = run.vehicle, run.driver
    n_req = int(frames) if frames is not None else run.default_frames()
    if n_req < 1:
        raise ScenarioError(f"scenario {sc.source}: frames must be at least 1, got {n_req}")
    out = Path(out)
    drive = drive_dir(out, sc.date, sc.drive)
    meta = _meta(sc, seed, rig, route, timing, georef)
    if not profile.is_clean:  # the profile's resolved strengths and code version: a changed profile is another drive
        meta["realism"] = describe(profile)
        strengths = json.dumps(meta["realism"], sort_keys=True)
        meta["fingerprint"] += "-" + hashlib.sha256(strengths.encode()).hexdigest()[:8]
    _check_meta(drive, meta)
    writer = DriveWriter(out, sc.date, sc.drive, rig)
    sensor = SensorPipeline(profile, rig, seed, writer.dir / "sensor")
    # where the renderer puts the cameras (a baseline error unknown to the files), at the supersampled
    # size where the pixels integrate the light
    rig_true = render_size_rig(render_rig(rig, profile), profile)
    n_total = max(n_req, writer.count_existing_pairs())
    if frame_times is not None:
        n_total = min(n_total, len(frame_times))
    times = run.times(n_total)
    meta["frames"] = int(n_total)
    meta["complete"] = False
    writer.write_meta(meta)  # marks the folder as this scenario's before any image is written

    traffic = OncomingTraffic(route, sc.traffic.moving_cars, sc.traffic.speed, sc.traffic.spacing, sc.route["lane_offset"]) if sc.traffic.moving_cars else None
    renderer = None
    windows = None
    pool = ThreadPoolExecutor(max_workers=1)
    pending: list[Future] = []
    t_prev = 0.0
    try:
        bar = tqdm(total=n_total, disable=not progress, unit="frame", desc=sc.name, dynamic_ncols=True)
        for k in range(n_total):
            t = float(times[k])
            tr = run.advance(t)
            T_wc = tr.T_world_veh() @ rig.T_veh_cam0
            if traffic is not None:
                traffic.step(t - t_prev, driver.state.s)
            t_prev = t
            writer.add(k, t, format_packet(oxts_packet(tr, georef)), T_wc, _vehicle_row(k, t, tr, driver, route, timing))
            rendered = False
            if not writer.has_pair(k):
                if renderer is None:
                    from sim.render import StereoRenderer

                    renderer = StereoRenderer(rig_true)
                    textures = ensure_textures(texture_cache(out))
                    windows = RenderWindows(world, textures, rig_true, SceneOptions(moving_cars=sc.traffic.moving_cars, **scene_options(profile)))
                _render_frame(renderer, windows, tr, traffic, world, sc, k, t)
                left, right = (integrate_pixels(img, rig) for img in renderer.render_pair())
                gain = 1.0 + sc.camera.exposure_variation * math.sin(2 * math.pi * t / 23.0) * math.sin(2 * math.pi * t / 61.0 + 0.7)
                rng = np.random.default_rng([seed, k]) if sc.camera.noise_sigma > 0 else None
                left, right = _post(left, gain, sc.camera.noise_sigma, rng), _post(right, gain, sc.camera.noise_sigma, rng)
                left, right = sensor.process(k, left, right, rig.R_veh_cam0.T @ np.asarray(tr.w_body))
                while pending and (pending[0].done() or len(pending) > 4):  # at most a few pairs wait for the disk
                    pending.pop(0).result()  # (re-raises a failed write)
                pending.append(pool.submit(writer.write_pair, k, left, right))
                rendered = True
            if on_frame is not None:
                on_frame(FrameInfo(k, t, tr, T_wc, rendered, renderer if rendered else None, vm))
            bar.update(1)
        bar.close()
        for f in pending:
            f.result()
        meta["complete"] = True
        meta["render_models_built"] = windows.builds if windows else 0
        if renderer is not None:
            meta["gl_renderer"] = renderer.gl_renderer
    finally:
        for f in pending:
            f.result()
        pool.shutdown(wait=True)
        if not meta["complete"]:  # interrupted: leave a consistent, shorter drive to resume from
            n_ok = min(writer.count_existing_pairs(), len(writer.times))
            writer.truncate(n_ok)
            meta["frames"] = n_ok
        writer.finish(np.datetime64(f"{sc.date.replace('_', '-')}T{START_TIME}"), meta, sensor.time_stamp_error if sensor.jitter else None)
        if sc.gnss is not None and writer.times:  # the receiver's stream beside the truth (sim/gnss.py)
            add_gnss(drive, sc.gnss, seed if sc.gnss.seed is None else sc.gnss.seed)
        elif sc.gnss is None:
            remove_scenario_gnss(drive)
        if renderer is not None:
            renderer.close()
    return drive


def _render_frame(renderer, windows: RenderWindows, tr: Truth, traffic, world: World, sc: Scenario, k: int, t: float) -> None:
    rw = windows.get(tr.p[:2])
    if renderer.world is not rw:
        renderer.load(rw)
        release_free_memory()
    renderer.set_rig_pose(tr.p, tr.R)
    if traffic is not None:
        for i, (p, yaw) in enumerate(traffic.poses(lambda s: float(np.interp(s, world.route.s, world.route.z)))):
            renderer.set_car(i, p, yaw)
    if sc.lighting.varying:
        m = rw.model
        az = math.radians(140.0 + 25.0 * math.sin(2 * math.pi * t / 90.0))
        el = math.radians(50.0 + 8.0 * math.sin(2 * math.pi * t / 47.0))
        m.light_dir[0] = [-math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), -math.sin(el)]
        m.light_diffuse[0] = [0.62 * (1.0 + 0.15 * math.sin(2 * math.pi * t / 31.0))] * 3
    renderer.update()


def _vehicle_row(k: int, t: float, tr: Truth, driver: Driver, route, timing) -> list:
    from scipy.spatial.transform import Rotation

    yaw, pitch, roll = Rotation.from_matrix(tr.R).as_euler("ZYX")
    i = driver.state.i_path
    h = float(route.heading[i])
    e = -(tr.p[0] - route.xy[i, 0]) * math.sin(h) + (tr.p[1] - route.xy[i, 1]) * math.cos(h)
    label = "stopped" if driver.state.holding else LABELS[int(route.label[i])]
    delta = math.atan(0.5 * (math.tan(tr.steer[0]) + math.tan(tr.steer[1])))  # bicycle-equivalent angle
    _, v_ref, _ = timing.at(t)
    return [k, t, float(tr.v_body[0]), float(tr.v_body[1]), float(tr.v_body[2]), float(tr.w_body[2]), delta,
            tr.steer[0], tr.steer[1], slip_angle(tr.v_body), float(tr.p[0]), float(tr.p[1]), float(tr.p[2]),
            float(roll), float(pitch), float(yaw), float(driver.state.s), float(e), float(v_ref), label]  # fmt: skip


def _meta(sc: Scenario, seed: int, rig: RigSpec, route, timing, georef) -> dict:
    return {
        "scenario": sc.name,
        "scenario_file": sc.source.name,
        "description": sc.description,
        "fingerprint": sc.fingerprint(),
        "seed": seed,
        "simulator": simulator_version(),
        "gl_backend": BACKEND,
        "size": [rig.width, rig.height],
        "rate_hz": sc.rate_hz,
        "fx": rig.fx, "fy": rig.fy, "u0": rig.u0, "v0": rig.v0, "baseline": rig.baseline,
        "lever_arm_rear_axle_to_cam0": list(rig.lever_arm),
        "lever_arm_frame": "vehicle: x forward, y left, z up; origin rear-axle midpoint at wheel-centre height",
        "mount_rpy_deg": list(rig.mount_rpy_deg),
        "R_vehicle_cam0": rig.R_veh_cam0.tolist(),
        "georeference": {"lat": georef[0], "lon": georef[1], "alt": georef[2]},
        "route_length_m": route.length,
        "route_duration_s": timing.time_at(route.length),
        "route_type": sc.route.get("type", "scripted"),
        "replay_oxts": sc.route.get("oxts"),
        "moving_cars": sc.traffic.moving_cars,
        "lighting_varying": sc.lighting.varying,
        "noise_sigma": sc.camera.noise_sigma,
        "exposure_variation": sc.camera.exposure_variation,
    }  # fmt: skip
