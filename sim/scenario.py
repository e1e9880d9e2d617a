"""Scenario files (TOML, read with tomllib): what to drive, where on Earth, and how it looks.

The format is documented in ``scenarios/README.md``. Unknown tables are errors, except
``[expectations]``, which belongs to the scenario suite and is ignored here. Every error names the
file (and the segment) at fault.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.gnss import GNSSSpec, parse_gnss_table
from sim.profile import SpeedLimits, TimingProfile, scripted_timing
from sim.rig import KITTI_BASELINE, KITTI_FX, MAX_IMAGE_SIDE, MIN_IMAGE_SIDE, RigSpec
from sim.route import Route, RouteBuilder
from sim.vehicle import VehicleSpec
from sim.world import STYLES, WorldStyle

#: A residential area near Karlsruhe (north-west of the KITTI campus), WGS84 degrees and metres.
DEFAULT_GEOREF = (49.0069, 8.4037, 115.0)
IGNORED_TABLES = {"expectations"}


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class CameraOptions:
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_sigma: float = 0.0  # grey levels (standard deviation of additive Gaussian noise)
    exposure_variation: float = 0.0  # relative amplitude of a slow gain change (0: none)
    fx: float = KITTI_FX
    baseline: float = KITTI_BASELINE
    lever_arm: tuple[float, float, float] = RigSpec.lever_arm
    #: (u0, v0) off the image centre (KITTI's rectified geometry); None: the centre
    principal_point: tuple[float, float] | None = None


@dataclass(frozen=True)
class TrafficOptions:
    moving_cars: int = 0  # oncoming cars on the route's road (outliers for RANSAC)
    speed: float = 7.0  # m/s
    spacing: float = 70.0  # m between them


@dataclass(frozen=True)
class LightingOptions:
    varying: bool = False  # slowly changing sun direction and strength


@dataclass
class Scenario:
    """A parsed scenario; ``build()`` turns it into a route and a timing reference."""

    name: str
    source: Path
    description: str = ""
    seed: int = 0
    date: str = "2030_01_01"
    drive: int = 1
    rate_hz: float = 10.0
    size: tuple[int, int] = (1384, 1032)
    frames: int | None = None
    start_heading_deg: float = 0.0
    georef: tuple[float, float, float] = DEFAULT_GEOREF
    speed: SpeedLimits = field(default_factory=SpeedLimits)
    route: dict[str, Any] = field(default_factory=dict)
    world: WorldStyle = field(default_factory=WorldStyle)
    camera: CameraOptions = field(default_factory=CameraOptions)
    traffic: TrafficOptions = field(default_factory=TrafficOptions)
    lighting: LightingOptions = field(default_factory=LightingOptions)
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    kitti_root: Path | None = None
    #: the sensor/scene realism: a profile name and its overrides (sim.sensor; "clean": none)
    realism: dict[str, Any] = field(default_factory=lambda: {"profile": "clean"})
    gnss: GNSSSpec | None = None  # [gnss]: a simulated receiver's stream beside the truth (sim/gnss.py)

    def rig(self, size: tuple[int, int] | None = None) -> RigSpec:
        w, h = size or self.size
        c = self.camera
        return RigSpec(width=int(w), height=int(h), fx=c.fx, baseline=c.baseline, lever_arm=c.lever_arm, mount_rpy_deg=c.mount_rpy_deg,
                       principal_point=c.principal_point)

    def fingerprint(self) -> str:
        """Hash of everything that shapes the drive (not the expectations, not the file's path, not the
        GNSS stream: it is drawn again from the truth on every run, so a [gnss] edit renders nothing)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("source", "kitti_root", "gnss")}
        # options added later leave the hash of a scenario that does not use them as it was (cached drives stay valid)
        if d["camera"]["principal_point"] is None:
            del d["camera"]["principal_point"]
        if d["realism"] == {"profile": "clean"}:
            del d["realism"]
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def build(self, seed: int | None = None) -> tuple[Route, TimingProfile, np.ndarray | None, tuple[float, float, float]]:
        """Route, timing, frame times (None: uniform at ``rate_hz``) and georeference."""
        seed = self.seed if seed is None else seed
        kind = self.route.get("type", "scripted")
        if kind == "scripted":
            route = build_scripted(self, seed)
            return route, scripted_timing(route, self.speed), None, self.georef
        from sim.replay import build_replay

        return build_replay(self, seed)


# ---- parsing ---------------------------------------------------------------------------------
def _err(path: Path, msg: str) -> ScenarioError:
    return ScenarioError(f"scenario {path}: {msg}")


def world_style(name: Any, where: str) -> WorldStyle:
    """The named world style (sim.world.STYLES), or a ScenarioError naming ``where`` and the known ones."""
    if not isinstance(name, str) or name not in STYLES:
        raise ScenarioError(f"{where} = {name!r} is not a world style (known: {', '.join(sorted(STYLES))})")
    return STYLES[name]


def _table(data: dict[str, Any], key: str, path: Path, allowed: set[str]) -> dict[str, Any]:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise _err(path, f"[{key}] must be a table")
    unknown = set(t) - allowed if allowed is not None else set()
    if unknown:
        raise _err(path, f"[{key}] has unknown keys {sorted(unknown)} (allowed: {sorted(allowed)})")
    return t


def _num(path: Path, where: str, value: Any, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _err(path, f"{where} must be a number, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise _err(path, f"{where} = {value} is outside [{lo}, {hi}]")
    return float(value)


SEGMENT_KEYS: dict[str, set[str]] = {
    "straight": {"straight"},
    "turn": {"turn", "radius", "junction"},
    "s_curve": {"s_curve", "length"},
    "roundabout": {"roundabout", "radius", "entry_radius"},
    "u_turn": {"u_turn", "entry_radius"},
    "stop": {"stop"},
    "grade": {"grade"},
}


def _check_segments(path: Path, segments: Any) -> list[dict[str, Any]]:
    if not isinstance(segments, list) or not segments:
        raise _err(path, "[route] segments must be a non-empty list of inline tables")
    out = []
    for i, seg in enumerate(segments):
        if not isinstance(seg, dict):
            raise _err(path, f"segment {i} must be an inline table like {{ straight = 50 }}")
        kinds = [k for k in seg if k in SEGMENT_KEYS]
        if len(kinds) != 1:
            raise _err(path, f"segment {i} {seg} must name exactly one of {sorted(SEGMENT_KEYS)}")
        kind = kinds[0]
        unknown = set(seg) - SEGMENT_KEYS[kind]
        if unknown:
            raise _err(path, f"segment {i} ({kind}) has unknown keys {sorted(unknown)}")
        where = f"segment {i} ({kind})"
        if kind == "straight":
            _num(path, where, seg["straight"], 0.5, 5000)
        elif kind == "turn":
            _num(path, where, seg["turn"], -180, 180)
            _num(path, where + " radius", seg.get("radius", 12.0), 4.0, 500.0)
            if seg.get("junction", "random") not in ("random", "x", "t_ahead", "t_side", "none"):
                raise _err(path, f"{where}: junction must be random, x, t_ahead, t_side or none")
        elif kind == "s_curve":
            _num(path, where, seg["s_curve"], -30, 30)
            _num(path, where + " length", seg.get("length", 50.0), 10, 500)
        elif kind == "roundabout":
            e = _num(path, where, seg["roundabout"], -180, 180)
            if round(e) % 90 != 0:
                raise _err(path, f"{where}: the exit must be -90, 0, 90 or 180 degrees")
            _num(path, where + " radius", seg.get("radius", 13.0), 6.0, 40.0)
        elif kind == "u_turn":
            _num(path, where, seg["u_turn"], 4.0, 20.0)
        elif kind == "stop":
            _num(path, where, seg["stop"], 0.0, 600.0)
        elif kind == "grade":
            _num(path, where, seg["grade"], -15, 15)
        out.append(dict(seg))
    driven = sum(_driven_length(seg) for seg in out)
    if driven < MIN_ROUTE_LENGTH:
        raise _err(path, f"[route] drives {driven:.1f} m (stops and grades move nothing); a drive needs at least "
                         f"{MIN_ROUTE_LENGTH:.0f} m of road")
    return out


#: metres of road a scripted route must drive (the car accelerates, tracks and stops on it)
MIN_ROUTE_LENGTH = 5.0


def _driven_length(seg: dict[str, Any]) -> float:
    """Metres a segment drives (for the route's length check; junction stubs are not driven)."""
    if "straight" in seg:
        return float(seg["straight"])
    if "turn" in seg:
        return abs(float(seg["turn"])) * math.pi / 180.0 * float(seg.get("radius", 12.0))
    if "s_curve" in seg:
        return float(seg.get("length", 50.0))
    if "roundabout" in seg or "u_turn" in seg:
        return MIN_ROUTE_LENGTH  # always longer than the bar: a ring or a half circle of 4 m or more
    return 0.0  # stop, grade


def load_scenario(path: Path | str, kitti_root: Path | str | None = None) -> Scenario:
    """Read and check a scenario file."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario {path}: file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _err(path, f"not valid TOML ({exc})") from exc
    top = {"name", "description", "seed", "date", "drive", "rate_hz", "size", "frames", "start_heading_deg",
           "georef", "speed", "route", "world", "camera", "traffic", "lighting", "vehicle", "realism", "gnss"}  # fmt: skip
    unknown = set(data) - top - IGNORED_TABLES
    if unknown:
        raise _err(path, f"unknown keys or tables {sorted(unknown)}")
    sc = Scenario(name=str(data.get("name", path.stem)), source=path, description=str(data.get("description", "")))
    sc.seed = int(_num(path, "seed", data.get("seed", 0), 0))
    sc.date = str(data.get("date", sc.date))
    if len(sc.date) != 10 or sc.date[4] != "_" or sc.date[7] != "_" or not sc.date.replace("_", "").isdigit():
        raise _err(path, f"date must look like 2030_01_01, got {sc.date!r}")
    sc.drive = int(_num(path, "drive", data.get("drive", 1), 0, 9999))
    sc.rate_hz = _num(path, "rate_hz", data.get("rate_hz", 10.0), 0.5, 100.0)
    size = data.get("size", list(sc.size))
    if not (isinstance(size, list) and len(size) == 2):
        raise _err(path, "size must be [width, height]")
    sc.size = tuple(int(_num(path, f"size[{i}]", size[i], MIN_IMAGE_SIDE, MAX_IMAGE_SIDE)) for i in (0, 1))
    if "frames" in data:
        sc.frames = int(_num(path, "frames", data["frames"], 1))
    sc.start_heading_deg = _num(path, "start_heading_deg", data.get("start_heading_deg", 0.0))
    g = _table(data, "georef", path, {"lat", "lon", "alt"})
    sc.georef = (
        _num(path, "georef.lat", g.get("lat", DEFAULT_GEOREF[0]), -89.0, 89.0),
        _num(path, "georef.lon", g.get("lon", DEFAULT_GEOREF[1]), -180.0, 180.0),
        _num(path, "georef.alt", g.get("alt", DEFAULT_GEOREF[2]), -500.0, 9000.0),
    )
    s = _table(data, "speed", path, {"cruise", "lateral_accel", "accel", "decel", "initial"})
    d0 = SpeedLimits()
    sc.speed = SpeedLimits(
        cruise=_num(path, "speed.cruise", s.get("cruise", d0.cruise), 0.5, 30.0),
        lateral_accel=_num(path, "speed.lateral_accel", s.get("lateral_accel", d0.lateral_accel), 0.3, 6.0),
        accel=_num(path, "speed.accel", s.get("accel", d0.accel), 0.2, 4.0),
        decel=_num(path, "speed.decel", s.get("decel", d0.decel), 0.2, 6.0),
        initial_speed=_num(path, "speed.initial", s.get("initial", d0.initial_speed), 0.0, 30.0),
    )
    r = data.get("route")
    if not isinstance(r, dict):
        raise _err(path, "needs a [route] table")
    kind = r.get("type", "scripted")
    if kind == "scripted":
        unknown = set(r) - {"type", "segments", "lane_offset", "road_width"}
        if unknown:
            raise _err(path, f"[route] has unknown keys {sorted(unknown)}")
        sc.route = {"type": "scripted", "segments": _check_segments(path, r.get("segments")),
                    "lane_offset": _num(path, "route.lane_offset", r.get("lane_offset", 1.6), 0.5, 5.0),
                    "road_width": _num(path, "route.road_width", r.get("road_width", 10.0), 5.0, 20.0)}  # fmt: skip
    elif kind == "replay":
        unknown = set(r) - {"type", "oxts", "poses", "times", "first", "count", "smooth", "elevation", "lane_offset", "road_width", "real_time"}
        if unknown:
            raise _err(path, f"[route] has unknown keys {sorted(unknown)}")
        source = _replay_source(path, r)
        sc.route = {"type": "replay", **source, "first": int(_num(path, "route.first", r.get("first", 0), 0)),
                    "count": int(_num(path, "route.count", r["count"], 2)) if "count" in r else None,
                    "smooth": _num(path, "route.smooth", r.get("smooth", 2.0), 0.0, 20.0),
                    "elevation": bool(r.get("elevation", False)), "real_time": bool(r.get("real_time", True)),
                    "lane_offset": _num(path, "route.lane_offset", r.get("lane_offset", 1.6), 0.5, 5.0),
                    "road_width": _num(path, "route.road_width", r.get("road_width", 10.0), 5.0, 20.0)}  # fmt: skip
        sc.kitti_root = resolve_kitti_root(kitti_root, path)
    else:
        raise _err(path, f"[route] type must be 'scripted' or 'replay', got {kind!r}")
    w = _table(data, "world", path, {"style", "houses", "parked_cars", "trees", "fences", "lamp_spacing", "markings", "front_yard"})
    w0 = world_style(w.get("style", "suburban"), f"{path}: world.style")
    yard = w.get("front_yard", list(w0.front_yard))
    if not (isinstance(yard, list) and len(yard) == 2):
        raise _err(path, f"world.front_yard must be [least, most] in metres, got {yard!r}")
    yard = tuple(_num(path, "world.front_yard", y, 0.0, 20.0) for y in yard)
    if yard[0] > yard[1]:
        raise _err(path, f"world.front_yard = {list(yard)}: its least is above its most")
    sc.world = WorldStyle(
        houses=_num(path, "world.houses", w.get("houses", w0.houses), 0, 1),
        parked_cars=_num(path, "world.parked_cars", w.get("parked_cars", w0.parked_cars), 0, 1),
        trees=_num(path, "world.trees", w.get("trees", w0.trees), 0, 1),
        fences=_num(path, "world.fences", w.get("fences", w0.fences), 0, 1),
        lamp_spacing=_num(path, "world.lamp_spacing", w.get("lamp_spacing", w0.lamp_spacing), 5, 500),
        markings=bool(w.get("markings", w0.markings)),
        front_yard=yard,
    )
    c = _table(data, "camera", path, {"mount_rpy_deg", "noise_sigma", "exposure_variation", "fx", "baseline", "lever_arm",
                                      "principal_point", "calib"})  # fmt: skip
    c0 = CameraOptions()
    if "calib" in c:  # KITTI's rectified geometry from an extract's calibration file; keys given here win
        c = {**_rectified_geometry(path, c["calib"], kitti_root, "size" not in data, sc), **c}
    mount = c.get("mount_rpy_deg", list(c0.mount_rpy_deg))
    lever = c.get("lever_arm", list(c0.lever_arm))
    for nm, vec in (("mount_rpy_deg", mount), ("lever_arm", lever)):
        if not (isinstance(vec, list) and len(vec) == 3):
            raise _err(path, f"camera.{nm} must be a list of 3 numbers")
    sc.camera = CameraOptions(
        mount_rpy_deg=tuple(_num(path, "camera.mount_rpy_deg", x, -30, 30) for x in mount),  # type: ignore[arg-type]
        noise_sigma=_num(path, "camera.noise_sigma", c.get("noise_sigma", 0.0), 0, 50),
        exposure_variation=_num(path, "camera.exposure_variation", c.get("exposure_variation", 0.0), 0, 0.8),
        fx=_num(path, "camera.fx", c.get("fx", c0.fx), 50, 10000),
        baseline=_num(path, "camera.baseline", c.get("baseline", c0.baseline), 0.05, 5),
        lever_arm=tuple(_num(path, "camera.lever_arm", x, -5, 5) for x in lever),  # type: ignore[arg-type]
        principal_point=_principal_point(path, c.get("principal_point"), sc.size),
    )
    t = _table(data, "traffic", path, {"moving_cars", "speed", "spacing"})
    sc.traffic = TrafficOptions(
        moving_cars=int(_num(path, "traffic.moving_cars", t.get("moving_cars", 0), 0, 20)),
        speed=_num(path, "traffic.speed", t.get("speed", 7.0), 0.5, 25),
        spacing=_num(path, "traffic.spacing", t.get("spacing", 70.0), 10, 1000),
    )
    li = _table(data, "lighting", path, {"varying"})
    sc.lighting = LightingOptions(varying=bool(li.get("varying", False)))
    v = _table(data, "vehicle", path, {"tyre_slip_time"})
    if "tyre_slip_time" in v:
        sc.vehicle = VehicleSpec(tyre_solreffriction=(_num(path, "vehicle.tyre_slip_time", v["tyre_slip_time"], 0.005, 0.5), 1.0))
    if "realism" in data:
        from sim.sensor import check_realism_table

        try:
            sc.realism = check_realism_table(_table(data, "realism", path, None))
        except ValueError as exc:
            raise _err(path, str(exc)) from exc
    if "gnss" in data:
        sc.gnss = parse_gnss_table(data["gnss"], lambda msg: _err(path, msg))
    return sc


def _replay_source(path: Path, r: dict[str, Any]) -> dict[str, str]:
    """A replay's record: ``oxts`` (a raw drive's OXTS folder) or ``poses`` and ``times`` (an odometry
    sequence's camera-0 poses and time stamps), paths relative to the KITTI root."""
    given = [k for k in ("oxts", "poses") if k in r]
    if len(given) != 1 or ("times" in r) != ("poses" in r):
        raise _err(path, "a replay needs either oxts = a folder, or poses = a pose file and times = its time stamps")
    out = {}
    for key in ("oxts", "poses", "times"):
        if key in r:
            if not isinstance(r[key], str) or Path(r[key]).is_absolute():
                raise _err(path, f"[route] {key} must be a path relative to the KITTI root (not absolute), got {r[key]!r}")
            out[key] = r[key]
    return out


def _principal_point(path: Path, value: Any, size: tuple[int, int]) -> tuple[float, float] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 2):
        raise _err(path, "camera.principal_point must be [u0, v0] (pixels)")
    return (_num(path, "camera.principal_point[0]", value[0], 0, size[0] - 1),
            _num(path, "camera.principal_point[1]", value[1], 0, size[1] - 1))  # fmt: skip


def _rectified_geometry(path: Path, calib: Any, kitti_root, size_from_calib: bool, sc: Scenario) -> dict[str, Any]:
    """[camera] keys (fx, baseline, principal_point) from ``calib``, a KITTI calibration file relative to
    the KITTI root; also the image size (``sc.size``) where the file holds one and the scenario does not."""
    from sim.kitti_calib import CalibrationError, read_rectified_geometry

    if not isinstance(calib, str) or Path(calib).is_absolute():
        raise _err(path, f"camera.calib must be a path relative to the KITTI root, got {calib!r}")
    try:
        g = read_rectified_geometry(resolve_kitti_root(kitti_root, path) / calib)
    except CalibrationError as exc:
        raise _err(path, f"camera.calib: {exc}") from exc
    if abs(g.fx - g.fy) > 1e-6 * g.fx:
        raise _err(path, f"camera.calib {calib}: fx {g.fx} and fy {g.fy} differ (the rig has square pixels)")
    if size_from_calib:
        if g.size is None:
            raise _err(path, f"camera.calib {calib} holds no image size: give size = [width, height]")
        sc.size = g.size
    return {"fx": g.fx, "baseline": g.baseline, "principal_point": [g.u0, g.v0]}


def resolve_kitti_root(given: Path | str | None, scenario_path: Path) -> Path:
    """The KITTI root for replays: the argument, else ``$STEREOVO_KITTI``, else ``../shared/kitti``
    beside the project (the scenario file's ``../..``)."""
    cands = []
    if given is not None:
        cands.append(Path(given))
    elif os.environ.get("STEREOVO_KITTI"):
        cands.append(Path(os.environ["STEREOVO_KITTI"]))
    else:
        cands.append(scenario_path.resolve().parent.parent.parent / "shared" / "kitti")
    for c in cands:
        if c.is_dir():
            return c
    raise ScenarioError(
        f"scenario {scenario_path}: a replay needs the KITTI data: pass --kitti-root or set STEREOVO_KITTI "
        f"(looked in {', '.join(str(c) for c in cands)})"
    )


# ---- scripted routes -------------------------------------------------------------------------
def build_scripted(sc: Scenario, seed: int) -> Route:
    r = sc.route
    rb = RouteBuilder(
        heading=math.radians(sc.start_heading_deg), lane_offset=r["lane_offset"], road_half_width=0.5 * r["road_width"],
        rng=np.random.default_rng([seed, 3]),
    )  # fmt: skip
    for seg in r["segments"]:
        if "straight" in seg:
            rb.straight(float(seg["straight"]))
        elif "turn" in seg:
            rb.turn(float(seg["turn"]), float(seg.get("radius", 12.0)), str(seg.get("junction", "random")))
        elif "s_curve" in seg:
            rb.s_curve(float(seg["s_curve"]), float(seg.get("length", 50.0)))
        elif "roundabout" in seg:
            rb.roundabout(float(seg.get("radius", 13.0)), float(seg.get("entry_radius", 10.0)), float(seg["roundabout"]))
        elif "u_turn" in seg:
            rb.u_turn(float(seg["u_turn"]), float(seg.get("entry_radius", 6.0)))
        elif "stop" in seg:
            rb.stop(float(seg["stop"]))
        elif "grade" in seg:
            rb.set_grade(float(seg["grade"]))
    return rb.finish()
