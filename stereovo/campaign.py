"""Campaigns: many drives (scenario x seed x realism profile), each through every estimator
configuration, on Dask ``distributed`` (``stereovo campaign FILE.toml --out DIR``).

A campaign file (TOML; paths relative to the file's folder, globs allowed)::

    name = "nhc_gain"
    scenarios = ["../scenarios/turn_90.toml", "../scenarios/s_curve.toml"]
    seeds = 6                     # a count (world seeds 0..5) or a list [3, 7, 11]
    profiles = ["clean"]          # realism profiles, passed to the simulator (sim.drive.simulate)
    frames = 150                  # optional: every drive this long (default: each scenario's own)
    size = [640, 480]             # optional: image size (default: each scenario's own)
    [configurations]              # estimator configurations: name = TOML file, or "default"
    default = "default"
    rear_axle = "../configs/sim_rear_axle.toml"

Each drive is one Dask task (:func:`drive_task`): it simulates the drive, runs the front end once
per distinct [tracking]/[motion] setting (once, where the configurations differ only in the filter),
then every configuration's filter on those motions. Its result is one record per (drive,
configuration), written by the client into ``DIR/records/<record_id>.parquet`` atomically as the
task finishes; the record id hashes the scenario's fingerprint, the seed, the profile, frames,
size, the configuration's hash and the code version, so a rerun of the same command skips what is
done and a change of code or configuration runs again. A failed task is recorded (status
"failed", with its error) and retried by the next run; the campaign goes on. At the end
``DIR/records.parquet`` holds this campaign's records in one table and ``DIR/report.md`` the verdicts
(``stereovo.campaign_report``).

Workers: a ``LocalCluster`` of ``--workers`` processes by default, or any running scheduler
(``--scheduler tcp://HOST:8786``: one started by dask-jobqueue, dask-kubernetes or ``dask scheduler``).
Hygiene, per worker process: one task thread, OpenCV and BLAS pinned to one thread (the BLAS
variables set before numpy loads, through the nanny's environment), a bounded memory, and
MuJoCo's GL context made inside the task's process by the renderer (EGL contexts belong to a
process; one task thread means one context at a time).
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import shutil
import socket
import subprocess
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Optional

from stereovo.errors import StereoVOError

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN_KEYS = {"name", "description", "scenarios", "seeds", "profiles", "configurations", "frames", "size"}
DEFAULT_CONFIG = "default"
#: the realism profile every simulator knows: today's world (``clean``)
CLEAN = "clean"
#: environment of every LocalCluster worker process, set by its nanny before Python starts (so
#: before numpy and OpenCV load): one BLAS/OpenMP thread, since the parallelism is the processes
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1", "MALLOC_TRIM_THRESHOLD_": "65536"}  # fmt: skip
#: Dask settings that cut what an idle cluster costs (bench/bench_campaign.py measures it): no
#: statistical profiler sampling every worker thread every 10 ms (our tasks are minutes long), and
#: slower system monitors and event-loop ticks (the defaults, 0.5 s and 20 ms, are tuned for
#: millisecond tasks)
QUIET_ENGINE = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.interval": "2s",
                "distributed.admin.tick.interval": "200ms"}  # fmt: skip
DEFAULT_MEMORY_LIMIT = "3GiB"  # per worker: a 1384x1032 drive peaks near 0.7 GiB (render + VO)


# -- the campaign file -------------------------------------------------------------------------
@dataclass(frozen=True)
class ConfigSpec:
    """One estimator configuration, resolved (every key), hashed, sent to the workers as a dict."""

    name: str
    source: str  # the file as given, or "default"
    data: dict = field(hash=False, compare=False)
    config_hash: str = ""
    frontend_hash: str = ""  # of [tracking] and [motion] only: configurations sharing it share motions


@dataclass(frozen=True)
class DriveSpec:
    """One drive: a scenario with a world seed and a realism profile, at a frame count and size."""

    scenario: str  # the scenario's name
    scenario_file: str  # path of the TOML file (absolute: the workers open it)
    fingerprint: str  # sim.scenario.Scenario.fingerprint(): everything that shapes the drive
    seed: int
    profile: str
    frames: Optional[int]
    size: Optional[tuple[int, int]]

    @property
    def drive_id(self) -> str:
        key = [self.fingerprint, self.seed, self.profile, self.frames, list(self.size) if self.size else None]
        return _hash(json.dumps(key))


@dataclass
class CampaignSpec:
    name: str
    source: Path
    description: str
    drives: list[DriveSpec]
    configs: list[ConfigSpec]


def _hash(text: str, n: int = 16) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def config_spec(name: str, source: str, base: Path) -> ConfigSpec:
    """A configuration of the campaign: the defaults (``"default"``) or a TOML file (relative to base)."""
    from stereovo.config import Config

    if source == DEFAULT_CONFIG:
        cfg = Config()
    else:
        path = Path(source) if Path(source).is_absolute() else base / source
        cfg = Config.from_toml(path)
    data = json.loads(json.dumps(cfg.to_dict()))  # tuples as lists, as the workers will rebuild it
    front = {k: data[k] for k in ("tracking", "motion")}
    return ConfigSpec(name, source, data, _hash(json.dumps(data, sort_keys=True)), _hash(json.dumps(front, sort_keys=True)))


def known_profiles() -> Optional[tuple[str, ...]]:
    """The realism profiles the simulator knows: ("clean",) where ``sim.drive.simulate`` takes no
    ``realism`` yet; the names of ``sim.realism.PROFILES`` (or ``sim.sensor.PROFILES``) where it does;
    None where it takes one but lists none (the simulator then judges each name itself)."""
    import inspect

    from sim.drive import simulate

    if "realism" not in inspect.signature(simulate).parameters:
        return (CLEAN,)
    import importlib

    for mod in ("sim.realism", "sim.sensor"):
        try:
            names = getattr(importlib.import_module(mod), "PROFILES")
        except (ImportError, AttributeError):
            continue
        return tuple(sorted({CLEAN, *names}))
    return None


def _err(path: Path, msg: str) -> StereoVOError:
    return StereoVOError(f"campaign {path}: {msg}")


def _scenario_files(path: Path, patterns: Any) -> list[Path]:
    if isinstance(patterns, str):
        patterns = [patterns]
    if not isinstance(patterns, list) or not patterns or not all(isinstance(p, str) for p in patterns):
        raise _err(path, "scenarios must be a non-empty list of files or globs")
    files: list[Path] = []
    for pat in patterns:
        full = pat if Path(pat).is_absolute() else str(path.parent / pat)
        hits = sorted(Path(p) for p in glob.glob(full)) if glob.has_magic(pat) else [Path(full)]
        if not hits:
            raise _err(path, f"scenarios: {pat!r} matches no file")
        for h in hits:
            if not h.is_file():
                raise _err(path, f"scenarios: {h} not found")
            if h.resolve() not in {f.resolve() for f in files}:
                files.append(h)
    return files


def _seeds(path: Path, value: Any) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise _err(path, f"seeds = {value}: a count must be at least 1")
        return list(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value):
        if len(set(value)) != len(value):
            raise _err(path, f"seeds {value} repeat a seed")
        return list(value)
    raise _err(path, f"seeds must be a count or a list of non-negative whole numbers, got {value!r}")


def _size(where: str, value: Any) -> Optional[tuple[int, int]]:
    if value is None:
        return None
    from sim.rig import MAX_IMAGE_SIDE, MIN_IMAGE_SIDE

    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    if not ok or not all(MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE for v in value):
        raise StereoVOError(f"{where}: size must be [width, height], each {MIN_IMAGE_SIDE} to {MAX_IMAGE_SIDE} pixels, got {value!r}")
    return int(value[0]), int(value[1])


def load_campaign(path: Path | str, seeds: Optional[int] = None, frames: Optional[int] = None,
                  size: Optional[tuple[int, int]] = None, profiles: Optional[list[str]] = None,
                  scenarios: Optional[list[str]] = None) -> CampaignSpec:
    """Read and check a campaign file, every scenario, configuration and profile included, before any
    drive is simulated. ``seeds``, ``frames``, ``size`` and ``profiles`` override the file's (a quick
    look, or one profile of several); ``scenarios`` (names) keeps only those of the file's."""
    from sim.scenario import ScenarioError, load_scenario

    path = Path(path)
    if not path.is_file():
        raise StereoVOError(f"campaign {path}: file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _err(path, f"not valid TOML ({exc})") from exc
    unknown = set(data) - CAMPAIGN_KEYS
    if unknown:
        raise _err(path, f"unknown keys {sorted(unknown)} (allowed: {sorted(CAMPAIGN_KEYS)})")
    for key in ("scenarios", "seeds", "configurations"):
        if key not in data:
            raise _err(path, f"{key} missing")
    seed_list = _seeds(path, data["seeds"] if seeds is None else seeds)
    n_frames = data.get("frames") if frames is None else frames
    if n_frames is not None and (isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 2):
        raise _err(path, f"frames must be a whole number of at least 2, got {n_frames!r}")
    wh = size if size is not None else _size(f"campaign {path}", data.get("size"))
    profiles = data.get("profiles", [CLEAN]) if profiles is None else list(profiles)
    if not isinstance(profiles, list) or not profiles or not all(isinstance(p, str) for p in profiles):
        raise _err(path, f"profiles must be a non-empty list of names, got {profiles!r}")
    known = known_profiles()
    if known is not None and set(profiles) - set(known):
        raise _err(path, f"realism profile(s) {sorted(set(profiles) - set(known))} unknown to the simulator "
                         f"(it knows: {', '.join(known)})")  # fmt: skip
    configs_table = data["configurations"]
    if not isinstance(configs_table, dict) or not configs_table or not all(isinstance(v, str) for v in configs_table.values()):
        raise _err(path, '[configurations] must map names to TOML files or "default"')
    configs = []
    for name, src in configs_table.items():
        try:
            configs.append(config_spec(name, src, path.parent))
        except StereoVOError as exc:
            raise _err(path, f"[configurations] {name}: {exc}") from exc
    drives = []
    for f in _scenario_files(path, data["scenarios"]):
        try:
            sc = load_scenario(f)
        except ScenarioError as exc:
            raise _err(path, str(exc)) from exc
        for seed in seed_list:
            for profile in profiles:
                drives.append(DriveSpec(sc.name, str(f.resolve()), sc.fingerprint(), seed, profile, n_frames, wh))
    names = [d.scenario for d in drives]
    dup = {n for n in names if names.count(n) > len(seed_list) * len(profiles)}
    if dup:
        raise _err(path, f"two scenario files share the name(s) {sorted(dup)}")
    if scenarios:
        missing = sorted(set(scenarios) - set(names))
        if missing:
            raise _err(path, f"scenario(s) {missing} not in the campaign (it has: {', '.join(dict.fromkeys(names))})")
        drives = [d for d in drives if d.scenario in set(scenarios)]
    return CampaignSpec(str(data.get("name", path.stem)), path, str(data.get("description", "")), drives, configs)


# -- code version ------------------------------------------------------------------------------
#: modules that present results but never change a record's numbers: editing them keeps the records
PRESENTATION_ONLY = {"stereovo/cli.py", "stereovo/campaign_report.py", "stereovo/verdict.py", "stereovo/plotting.py"}


def source_hash(root: Path = REPO) -> str:
    """A hash of the estimator's and the simulator's sources (stereovo/ and sim/, *.py), less the
    modules that only present results (``PRESENTATION_ONLY``)."""
    h = hashlib.sha256()
    for pkg in ("stereovo", "sim"):
        for p in sorted((root / pkg).rglob("*.py")):
            rel = p.relative_to(root).as_posix()
            if rel not in PRESENTATION_ONLY:
                h.update(rel.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:12]


@lru_cache(maxsize=1)
def code_version() -> str:
    """The package version, the sources' hash and the simulator's MuJoCo (a new MuJoCo renders and
    steps the same scenario differently): the part of a record's key that says which code made it."""
    from importlib.metadata import PackageNotFoundError, version

    from stereovo import __version__

    try:
        mujoco = version("mujoco")
    except PackageNotFoundError:
        mujoco = "none"
    return f"{__version__}+{source_hash()}.mujoco{mujoco}"


def git_describe() -> Optional[str]:
    """``git describe --always --dirty`` of the checkout, for the records (informative, not a key)."""
    try:
        res = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


# -- records -----------------------------------------------------------------------------------
def record_id(drive: DriveSpec, config: ConfigSpec, version: str) -> str:
    return _hash(json.dumps([drive.drive_id, config.config_hash, version]))


def record_schema():
    """The Parquet schema of a record: failed records hold nulls where an ok one holds numbers."""
    import pyarrow as pa

    f64, i64, s, f64s = pa.float64(), pa.int64(), pa.string(), pa.list_(pa.float64())
    return pa.schema([
        ("record_id", s), ("campaign", s), ("drive_id", s), ("scenario", s), ("scenario_file", s), ("fingerprint", s),
        ("seed", i64), ("profile", s), ("frames_requested", i64), ("width", i64), ("height", i64),
        ("config", s), ("config_source", s), ("config_hash", s), ("code_version", s), ("git_describe", s),
        ("status", s), ("error", s),
        ("frames", i64), ("distance_m", f64),
        ("vo_rel_pct", f64), ("vo_nhc_rel_pct", f64), ("vo_h_rms_m", f64), ("vo_nhc_h_rms_m", f64),
        ("vo_final_pct", f64), ("vo_nhc_final_pct", f64), ("ratio", f64),
        ("nhc_applied_fraction", f64), ("flagged_epochs", i64),
        # with [gnss] enabled (null otherwise): the drive's outages, and each GNSS estimator's
        # horizontal error at their ends, RMS over them (stereovo/outages.py); then per outage, in
        # the drive's order: duration, distance, turning, and each estimator's end error
        ("outages", i64), ("outage_distance_m", f64), ("vo_gnss_outage_end_m", f64),
        ("vo_nhc_gnss_outage_end_m", f64), ("vo_nhc_gnss_outage_worst_pct", f64),
        ("outage_durations_s", f64s), ("outage_distances_m", f64s), ("outage_turning_deg", f64s),
        ("vo_gnss_outage_ends_m", f64s), ("vo_nhc_gnss_outage_ends_m", f64s),
        ("sim_seconds", f64), ("vo_seconds", f64), ("filter_seconds", f64), ("task_seconds", f64), ("task_cpu_seconds", f64),
        ("worker", s), ("finished_utc", s),
    ])  # fmt: skip


def base_record(drive: DriveSpec, config: ConfigSpec, version: str, campaign: str) -> dict:
    return {
        "record_id": record_id(drive, config, version), "campaign": campaign, "drive_id": drive.drive_id,
        "scenario": drive.scenario, "scenario_file": _portable(drive.scenario_file), "fingerprint": drive.fingerprint,
        "seed": drive.seed, "profile": drive.profile, "frames_requested": drive.frames,
        "width": drive.size[0] if drive.size else None, "height": drive.size[1] if drive.size else None,
        "config": config.name, "config_source": config.source, "config_hash": config.config_hash, "code_version": version,
    }  # fmt: skip


def failed_record(drive: DriveSpec, config: ConfigSpec, version: str, campaign: str, error: str) -> dict:
    return base_record(drive, config, version, campaign) | {"status": "failed", "error": error[-4000:], "finished_utc": _utc()}


def _portable(path: str) -> str:
    from stereovo.bench import portable_path

    return portable_path(path)


def _utc() -> str:
    import datetime as dt

    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def write_record(records_dir: Path, record: dict) -> Path:
    """One record as its own Parquet file, written beside and renamed into place (never half written)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    records_dir.mkdir(parents=True, exist_ok=True)
    path = records_dir / f"{record['record_id']}.parquet"
    tmp = records_dir / f".{record['record_id']}.{os.getpid()}.tmp"
    pq.write_table(pa.Table.from_pylist([record], schema=record_schema()), tmp)
    tmp.replace(path)
    return path


def read_records(records_dir: Path, ids: Optional[set[str]] = None):
    """The records in records_dir (only those of ``ids`` if given) as one pyarrow Table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for p in sorted(records_dir.glob("*.parquet")):
        if ids is not None and p.stem not in ids:
            continue
        try:
            tables.append(pq.read_table(p, schema=record_schema()))
        except (OSError, pa.ArrowInvalid):  # a record from an older schema or a torn copy: it runs again
            continue
    return pa.concat_tables(tables) if tables else record_schema().empty_table()


def done_ids(records_dir: Path) -> set[str]:
    """Record ids with status "ok" on disk (failed ones run again)."""
    t = read_records(records_dir)
    return {rid for rid, st in zip(t.column("record_id").to_pylist(), t.column("status").to_pylist()) if st == "ok"}


# -- the task a worker runs --------------------------------------------------------------------
def pin_threads() -> dict:
    """One thread for OpenCV in this process, and what the process runs with (the worker's check)."""
    import cv2

    cv2.setNumThreads(1)
    return {"cv2_threads": cv2.getNumThreads(), **{k: os.environ.get(k) for k in WORKER_ENV}}


def drive_task(drive: DriveSpec, configs: list[ConfigSpec], version: str, campaign: str, drives_root: str,
               keep_drive: bool = False) -> list[dict]:
    """Simulate one drive, run the front end once per front-end setting, then each configuration's
    filter; return one record per configuration. A configuration whose filter fails gets a failed
    record; a failed simulation or front end raises (the client records it for every configuration)."""
    from stereovo.config import Config
    from stereovo.datasets import open_dataset
    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run, run_vo

    t_task, cpu_task = time.perf_counter(), time.process_time()  # CPU: every thread of the process (Mesa's too)
    pin_threads()
    if (mine := code_version()) != version:
        raise StereoVOError(f"worker {socket.gethostname()} runs code {mine}, the campaign {version}: install the same checkout there")
    out = Path(drives_root) / drive.drive_id
    try:
        t0 = time.perf_counter()
        drive_dir = simulate_drive(drive, out)
        sim_seconds = time.perf_counter() - t0
        ds = open_dataset(drive_dir)
        records = []
        for front in dict.fromkeys(c.frontend_hash for c in configs):
            group = [c for c in configs if c.frontend_hash == front]
            motions, vo_seconds = run_vo(ds, Config.from_dict(group[0].data, group[0].name), progress=False,
                                         overlap=False)  # one thread per worker: the workers fill the cores  # fmt: skip
            for c in group:
                rec = base_record(drive, c, version, campaign)
                try:
                    r = run(ds, Config.from_dict(c.data, c.name), progress=False, motions=motions)
                    m_vo, m_nhc = drive_metrics(r.T_enu_vo, ds.reference.T_enu_cam0), drive_metrics(r.T_enu_vo_nhc, ds.reference.T_enu_cam0)
                except Exception as exc:  # noqa: BLE001  (recorded, the next configuration goes on)
                    records.append(rec | {"status": "failed", "error": _describe(exc), "finished_utc": _utc()})
                    continue
                e_vo, e_nhc = m_vo.relative_horizontal_error_pct, m_nhc.relative_horizontal_error_pct
                records.append(rec | {
                    "status": "ok", "frames": len(ds), "distance_m": m_vo.distance_m,
                    "vo_rel_pct": e_vo, "vo_nhc_rel_pct": e_nhc, "vo_h_rms_m": m_vo.horizontal_rms_m,
                    "vo_nhc_h_rms_m": m_nhc.horizontal_rms_m, "vo_final_pct": m_vo.final_horizontal_error_pct,
                    "vo_nhc_final_pct": m_nhc.final_horizontal_error_pct,
                    "ratio": e_nhc / e_vo if e_vo and e_nhc is not None and math.isfinite(e_nhc) else None,
                    "nhc_applied_fraction": float(r.nhc_applied[1:].mean()), "flagged_epochs": len(r.flagged),
                    "sim_seconds": sim_seconds, "vo_seconds": vo_seconds, "filter_seconds": r.filter_seconds,
                    "worker": f"{socket.gethostname()}:{os.getpid()}", "finished_utc": _utc(),
                } | outage_columns(r, ds))  # fmt: skip
        task_seconds, task_cpu = time.perf_counter() - t_task, time.process_time() - cpu_task
        for rec in records:
            rec["task_seconds"], rec["task_cpu_seconds"] = task_seconds, task_cpu
        return records
    finally:
        if not keep_drive:
            shutil.rmtree(out, ignore_errors=True)


def outage_columns(result, ds) -> dict:
    """The record's GNSS columns: null without GNSS, else the outages' count and distance, the RMS
    over them of VO+GNSS's and VO+NHC+GNSS's end errors, VO+NHC+GNSS's worst end error in per
    cent of its outage's distance, and each outage's own figures (lists in the drive's order)."""
    import numpy as np

    from stereovo.gnss import VO_GNSS, VO_NHC_GNSS
    from stereovo.outages import outage_metrics

    if "gnss" not in result.extra:
        return {}
    rows = outage_metrics(result.timestamps, ds.reference.T_enu_cam0, result.extra["gnss"].T_enu, result.extra["gnss_fixes"].outages)
    if not rows:
        return {"outages": 0}

    def ends(name: str) -> list[float]:
        return [r["estimators"][name]["error_end_m"] for r in rows]

    def rms(name: str) -> float:
        return float(np.sqrt(np.mean(np.square(ends(name)))))

    pct = [r["estimators"][VO_NHC_GNSS]["error_end_pct_of_distance"] for r in rows]
    return {"outages": len(rows), "outage_distance_m": float(sum(r["distance_m"] for r in rows)),
            "vo_gnss_outage_end_m": rms(VO_GNSS), "vo_nhc_gnss_outage_end_m": rms(VO_NHC_GNSS),
            "vo_nhc_gnss_outage_worst_pct": max((p for p in pct if p is not None), default=None),
            "outage_durations_s": [r["duration_s"] for r in rows], "outage_distances_m": [r["distance_m"] for r in rows],
            "outage_turning_deg": [r["turning_deg"] for r in rows],
            "vo_gnss_outage_ends_m": ends(VO_GNSS), "vo_nhc_gnss_outage_ends_m": ends(VO_NHC_GNSS)}  # fmt: skip


def simulate_drive(drive: DriveSpec, out: Path) -> Path:
    """The drive on disk (resumed where a kept one exists): ``sim.drive.simulate`` with the seed, and
    the realism profile where it is not the clean world."""
    from sim.drive import simulate

    extra = {} if drive.profile == CLEAN else {"realism": drive.profile}
    return simulate(Path(drive.scenario_file), out, frames=drive.frames, size=drive.size, seed=drive.seed,
                    progress=False, **extra)  # fmt: skip


def _describe(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


# -- the client --------------------------------------------------------------------------------
@dataclass
class CampaignSummary:
    planned: int  # records the campaign plans (drives x configurations)
    skipped: int  # already done before this run
    ok: int  # written ok by this run
    failed: int  # written failed by this run
    drives_run: int
    seconds: float
    out: Path
    report: Optional[Path] = None
    dashboard: Optional[str] = None
    failures: list[str] = field(default_factory=list)


def plan(spec: CampaignSpec, version: str, done: set[str]) -> list[tuple[DriveSpec, list[ConfigSpec]]]:
    """The drives that still have a configuration to run, with those configurations."""
    todo = []
    for d in spec.drives:
        missing = [c for c in spec.configs if record_id(d, c, version) not in done]
        if missing:
            todo.append((d, missing))
    return todo


def make_cluster(workers: int, memory_limit: str = DEFAULT_MEMORY_LIMIT, dashboard: bool = True):
    """A LocalCluster of ``workers`` processes, one thread each, BLAS threads pinned through the
    nanny's environment (set before the worker's interpreter starts), memory bounded per worker."""
    import dask
    from distributed import LocalCluster

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {})) | WORKER_ENV
    if os.environ.get("MUJOCO_GL"):
        env["MUJOCO_GL"] = os.environ["MUJOCO_GL"]
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env, **QUIET_ENGINE}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, memory_limit=memory_limit,
                            dashboard_address=":0" if dashboard else None, worker_dashboard_address=None,
                            silence_logs=40)  # fmt: skip


def _warm_textures(out: Path) -> None:
    """Generate the simulator's textures once here, before the workers race to write the same cache."""
    from sim.textures import ensure_textures
    from sim.windows import texture_cache

    ensure_textures(texture_cache(out))


def run_campaign(spec: CampaignSpec, out: Path, workers: int = 2, scheduler: Optional[str] = None,
                 keep_drives: bool = False, limit: Optional[int] = None, memory_limit: str = DEFAULT_MEMORY_LIMIT,
                 console=None, progress: bool = True, task: Callable[..., list[dict]] = drive_task,
                 report: bool = True) -> CampaignSummary:
    """Run the drives of ``spec`` not done yet into ``out`` and write the report.

    ``limit``: run at most this many drives now (the rest on a later run). ``task``: what a worker
    runs for one drive (default :func:`drive_task`; tests wrap it to fail on purpose).
    """
    from distributed import Client, as_completed
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = console or Console()
    if workers < 1:
        raise StereoVOError(f"--workers {workers}: at least 1")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StereoVOError(f"--out {out}: a file, not a folder")
    records_dir = out / "records"
    version = code_version()
    t_start = time.perf_counter()
    planned = len(spec.drives) * len(spec.configs)
    done = done_ids(records_dir) if records_dir.is_dir() else set()
    all_ids = {record_id(d, c, version) for d in spec.drives for c in spec.configs}
    todo = plan(spec, version, done)
    skipped = len(all_ids & done)
    if limit is not None:
        todo = todo[: max(limit, 0)]
    summary = CampaignSummary(planned, skipped, 0, 0, len(todo), 0.0, out)
    console.print(f"[bold]campaign {escape(spec.name)}[/]: {len(spec.drives)} drives x {len(spec.configs)} configurations "
                  f"= {planned} records; {skipped} done already, {len(todo)} drive(s) to run; code {version}")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    if todo:
        git = git_describe()
        cluster = None
        if scheduler is None:
            _warm_textures(out)
            cluster = make_cluster(workers, memory_limit)
        try:
            client = Client(scheduler or cluster, set_as_default=False, timeout="30s")
        except (OSError, TimeoutError) as exc:
            if cluster is not None:
                cluster.close()
            raise StereoVOError(f"no Dask scheduler at {scheduler or cluster.scheduler_address}: {exc}") from exc
        try:
            summary.dashboard = client.dashboard_link
            console.print(f"Dask dashboard: {summary.dashboard}" + ("" if _has_bokeh() else " (pip install bokeh to serve it)"))
            drives_root = str((out / "drives").resolve())
            futures = {client.submit(task, d, cfgs, version, spec.name, drives_root, keep_drives, key=f"drive-{d.scenario}-{d.seed}-{d.profile}-{d.drive_id}",
                                     pure=False, retries=0): (d, cfgs) for d, cfgs in todo}  # fmt: skip
            columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("drives, {task.fields[failed]} failed"),
                       TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]  # fmt: skip
            with Progress(*columns, console=console, disable=not progress, transient=False) as bar:
                job = bar.add_task(spec.name, total=len(futures), failed=0)
                failed_drives = 0
                for fut in as_completed(futures, loop=client.loop):
                    d, cfgs = futures.pop(fut)  # its result is released once written
                    try:
                        records = fut.result()
                    except Exception as exc:  # noqa: BLE001  (a failed drive is recorded; the campaign goes on)
                        err = _describe(exc)
                        records = [failed_record(d, c, version, spec.name, err) for c in cfgs]
                        summary.failures.append(f"{d.scenario} seed {d.seed} {d.profile}: {err}")
                    for rec in records:
                        rec["git_describe"] = git
                        write_record(records_dir, rec)
                        summary.ok += rec["status"] == "ok"
                        summary.failed += rec["status"] != "ok"
                        if rec["status"] != "ok" and rec.get("error") and not any(rec["error"] in f for f in summary.failures):
                            summary.failures.append(f"{d.scenario} seed {d.seed} {d.profile} [{rec['config']}]: {rec['error']}")
                    failed_drives += any(r["status"] != "ok" for r in records)
                    bar.update(job, advance=1, failed=failed_drives)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
            if (out / "drives").is_dir() and not any((out / "drives").iterdir()):
                (out / "drives").rmdir()
    table = read_records(records_dir, all_ids) if records_dir.is_dir() else None
    if table is not None and table.num_rows:
        _write_table_atomic(table, out / "records.parquet")
        if report:
            from stereovo.campaign_report import write_report

            summary.report = write_report(table, out, spec.name, spec.description, planned)
    summary.seconds = time.perf_counter() - t_start
    return summary


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _write_table_atomic(table, path: Path) -> Path:
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
    return path


def worker_report(client) -> dict:
    """What each worker process runs with (threads, BLAS environment): ``pin_threads`` on every worker."""
    return client.run(pin_threads)
