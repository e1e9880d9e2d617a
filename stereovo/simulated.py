"""The bridge between the simulator and the estimator: a scenario simulated (cached on disk), run through
both estimators, and the run cut into the scenario's ground-truth segments.

An outer layer, beside the application layer: it imports ``sim``, which the estimator core never
does (``tests/test_architecture.py``). Its users: the scenario suite (``tests/test_scenarios.py``),
``stereovo bench --sim`` (:func:`stereovo.bench.bench_sim`) and ``bench/vo_consistency.py``.

Cache of the suite's drives: ``$STEREOVO_CACHE`` (default ``~/.cache/stereovo``) / ``drives`` /
``<scenario>-<key>``, the key a hash of the scenario file's bytes, its seed and the simulator
version, so a changed scenario or simulator gets a fresh drive and an interrupted one resumes. The
estimator always runs anew: the suite judges the estimator as it is now.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stereovo.config import Config
from stereovo.datasets import KittiRaw
from stereovo.evaluation import DriveMetrics, drive_metrics
from stereovo.pipeline import RunResult, run, run_filter_enu, start_velocity
from stereovo.reference import Reference

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


# --- simulated drives ------------------------------------------------------------------------------


def cache_root() -> Path:
    return Path(os.environ.get("STEREOVO_CACHE", Path.home() / ".cache" / "stereovo"))


def drive_key(scenario: Path) -> str:
    """Scenario content (the simulator's own fingerprint, which leaves [expectations] out, so
    editing expectations keeps the drive), seed and simulator version, MuJoCo's included: a drive
    the simulator would refuse to resume (``sim.drive`` checks the same string) gets its own key, so
    a new MuJoCo renders new drives beside the old cache instead of failing on it."""
    from sim.drive import simulator_version
    from sim.scenario import load_scenario

    sc = load_scenario(scenario)
    h = hashlib.sha256(f"{sc.fingerprint()};seed={sc.seed};sim={simulator_version()}".encode())
    return h.hexdigest()[:12]


def is_complete(drive: Path) -> bool:
    """A drive the simulator finished (its sim_meta.json says so)."""
    try:
        return bool(json.loads((drive / "sim_meta.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False


def complete_drive(root: Path) -> Path | None:
    """The finished drive (<date>/<date>_drive_NNNN_sync) the simulator wrote under ``root``, or None."""
    return next((p for p in sorted(Path(root).glob("*/*_drive_*_sync")) if is_complete(p)), None)


def simulated_drive(scenario: Path, root: Path | None = None, kitti_root: Path | None = None, progress: bool = False,
                    realism: str | None = None, size: tuple[int, int] | None = None, world_style: str | None = None) -> Path:
    """The scenario's drive under ``root`` (default: the cache, keyed by :func:`drive_key`), simulated
    on first use (resumable; a finished one is returned as it is). ``kitti_root``: where replay
    scenarios find their OXTS records; ``realism``, ``size`` and ``world_style`` override the
    scenario's (give a ``root`` of their own: the default cache key knows none of them)."""
    from sim import simulate

    if root is None and (realism is not None or size is not None or world_style is not None):
        raise ValueError("simulated_drive: a realism profile, size or world style of its own needs a root of its own")
    out = cache_root() / "drives" / f"{scenario.stem}-{drive_key(scenario)}" if root is None else Path(root)
    with drive_lock(out):
        return simulate(scenario, out, progress=progress, kitti_root=kitti_root, realism=realism, size=size, world_style=world_style)


@contextlib.contextmanager
def drive_lock(out: Path):
    """Hold ``<out>.lock`` (an exclusive ``flock``) while the drive under ``out`` is simulated or
    checked, so that processes sharing a cache (the test suite's workers, two benchmarks) render a
    drive once: the second waits, then finds it finished. The kernel drops the lock with its process."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


# --- the scenario suite's scenarios ----------------------------------------------------------------


def suite_scenarios(slow: bool = False, scenario_dir: Path = SCENARIOS) -> list[Path]:
    """Scenario files with an [expectations] table; ``slow`` selects the long ones (suite = "slow")."""
    out = []
    for p in sorted(scenario_dir.glob("*.toml")):
        exp = tomllib.loads(p.read_text()).get("expectations")
        if exp is None:
            continue
        if (exp.get("suite", "default") == "slow") == slow:
            out.append(p)
    return out


def read_vehicle_csv(path: Path) -> dict[str, np.ndarray]:
    """The columns of a drive's ``ground_truth/vehicle.csv`` (numbers where they parse, else strings)."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        try:
            out[key] = np.array([float(v) for v in values])
        except ValueError:
            out[key] = np.array(values)
    return out


# --- a scenario through the estimator --------------------------------------------------------------


@dataclass
class Segment:
    label: str
    first: int
    last: int  # inclusive


@dataclass
class ScenarioRun:
    """A simulated scenario through both estimators, with its expectations and its ground truth."""

    name: str
    expectations: dict
    dataset: KittiRaw
    result: RunResult
    metrics: dict[str, DriveMetrics]
    vehicle: dict[str, np.ndarray]  # columns of ground_truth/vehicle.csv
    config: Config = field(default_factory=Config)

    @property
    def reference(self) -> Reference:
        return self.dataset.reference

    def segments(self) -> list[Segment]:
        """Runs of equal ground-truth segment labels."""
        labels = self.vehicle["segment"]
        cuts = np.flatnonzero(labels[1:] != labels[:-1]) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts - 1, [len(labels) - 1]])
        return [Segment(str(labels[a]), int(a), int(b)) for a, b in zip(starts, ends)]

    def rate_errors(self) -> dict[str, np.ndarray]:
        """Per-epoch v_x and omega_y errors of VO alone and of the filter (:func:`stereovo.diagnostics.rate_errors`)."""
        from stereovo.diagnostics import rate_errors

        r = self.result
        return rate_errors(r.motions, r.v_c_nhc, r.omega_nhc, self.reference.T_enu_cam0, r.timestamps)


def run_scenario(scenario: Path, config: Config | None = None) -> ScenarioRun:
    """Simulate (cached) and run both estimators on a scenario, scored against its exact truth."""
    config = config or Config()
    drive = simulated_drive(scenario)
    ds = KittiRaw(drive)
    result = run(ds, config, progress=False, name=scenario.stem)
    ref = ds.reference.T_enu_cam0
    metrics = {"vo": drive_metrics(result.T_enu_vo, ref), "vo_nhc": drive_metrics(result.T_enu_vo_nhc, ref)}
    expectations = tomllib.loads(scenario.read_text()).get("expectations", {})
    vehicle = read_vehicle_csv(drive / "ground_truth" / "vehicle.csv")
    return ScenarioRun(scenario.stem, expectations, ds, result, metrics, vehicle, config)


def segment_rms(sr: ScenarioRun, seg: Segment, filter_cls: type | None = None) -> tuple[float, float]:
    """Horizontal RMS of VO alone and VO+NHC over one segment, both restarted there from the truth.

    Restarting isolates the segment: what NHC does on it is not mixed with the heading error the
    drive carried in from earlier manoeuvres. ``filter_cls``: a subclass of VONHCFilter (the tests'
    deliberately broken filters).
    """
    from stereovo.odometry import accumulate

    k0, k1 = seg.first, seg.last
    ref = Reference.from_T_ecef_cam0(sr.reference.T_ecef_cam0[k0 : k1 + 1], "segment")
    motions = sr.result.motions[k0 : k1 + 1]
    v0, w0 = start_velocity(ref, sr.result.timestamps[k0 : k1 + 1])
    T_vo = accumulate(ref.T_enu_cam0[0], motions[1:])
    T_nhc = run_filter_enu(motions, ref, v0, w0, sr.config, filter_cls)[0]
    e_vo = np.linalg.norm(T_vo[:, :2, 3] - ref.T_enu_cam0[:, :2, 3], axis=1)
    e_nhc = np.linalg.norm(T_nhc[:, :2, 3] - ref.T_enu_cam0[:, :2, 3], axis=1)
    return float(np.sqrt(np.mean(e_vo**2))), float(np.sqrt(np.mean(e_nhc**2)))


def run_summary(sr: ScenarioRun) -> dict:
    """The scenario suite's row of one run (``results/suite/summary.json``)."""
    return {
        "frames": sr.result.frames,
        "distance_m": sr.metrics["vo"].distance_m,
        "nhc_applied_fraction": float(sr.result.nhc_applied[1:].mean()),
        "flagged_epochs": len(sr.result.flagged),
        **{f"{est}_{k}": getattr(m, k) for est, m in sr.metrics.items()
           for k in ("horizontal_rms_m", "horizontal_max_m", "relative_horizontal_error_pct")},
        "nhc_gain": sr.metrics["vo"].horizontal_rms_m / max(sr.metrics["vo_nhc"].horizontal_rms_m, 1e-12),
    }  # fmt: skip
