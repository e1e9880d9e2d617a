"""Campaigns (stereovo/campaign.py): a tiny campaign on a 2-worker LocalCluster, its resumption,
its failures, the campaign file's checks, and the verdict statistics (stereovo/verdict.py).

Tiny drives: 20 frames at 320x240 (about 2 s each to simulate and estimate). A LocalCluster of two
processes starts in about 3-5 s here (each worker imports MuJoCo, OpenCV and the estimator), so the
rendered tests share one campaign folder and start three clusters in all.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stereovo.errors import StereoVOError

REPO = Path(__file__).resolve().parents[1]


def tiny_campaign(tmp: Path, scenarios=("turn_90", "straight_200m"), seeds=2, profiles=None, extra="") -> Path:
    files = ", ".join(f'"{REPO / "scenarios" / s}.toml"' for s in scenarios)
    prof = "" if profiles is None else "profiles = [" + ", ".join(f'"{p}"' for p in profiles) + "]\n"
    path = tmp / "tiny.toml"
    path.write_text(f'name = "tiny"\nscenarios = [{files}]\nseeds = {seeds}\nframes = 20\nsize = [320, 240]\n{prof}{extra}'
                    f'[configurations]\ndefault = "default"\nrear_axle = "{REPO / "configs" / "sim_rear_axle.toml"}"\n')  # fmt: skip
    return path


def faulty_task(drive, configs, *args, **kwargs):
    """drive_task, except that seed 1 of turn_90 raises on purpose (in the worker)."""
    from stereovo.campaign import drive_task

    if drive.scenario == "turn_90" and drive.seed == 1:
        raise RuntimeError("a task that fails on purpose")
    return drive_task(drive, configs, *args, **kwargs)


# -- the campaign file ---------------------------------------------------------------------------
def test_the_campaign_file_is_checked_before_any_drive(tmp_path):
    from stereovo.campaign import load_campaign

    spec = load_campaign(tiny_campaign(tmp_path))
    assert len(spec.drives) == 4 and [c.name for c in spec.configs] == ["default", "rear_axle"]
    assert len({d.drive_id for d in spec.drives}) == 4 and spec.drives[0].size == (320, 240)
    # the two configurations share the front end (only [nhc] differs) but not the filter
    assert spec.configs[0].frontend_hash == spec.configs[1].frontend_hash
    assert spec.configs[0].config_hash != spec.configs[1].config_hash
    assert len(load_campaign(tiny_campaign(tmp_path), seeds=3).drives) == 6
    both = tiny_campaign(tmp_path, profiles=["clean", "kitti"])
    assert {d.profile for d in load_campaign(both, profiles=["kitti"]).drives} == {"kitti"}
    with pytest.raises(StereoVOError, match="realism profile.*'foggy'.*unknown to the simulator"):
        load_campaign(both, profiles=["foggy"])
    assert {d.scenario for d in load_campaign(tiny_campaign(tmp_path), scenarios=["turn_90"]).drives} == {"turn_90"}
    with pytest.raises(StereoVOError, match=r"scenario\(s\) \['u_turn'\] not in the campaign \(it has: turn_90, straight_200m\)"):
        load_campaign(tiny_campaign(tmp_path), scenarios=["u_turn"])
    with pytest.raises(StereoVOError, match="unknown keys.*'sedes'"):
        load_campaign(tiny_campaign(tmp_path, extra="sedes = 3\n"))
    with pytest.raises(StereoVOError, match="realism profile.*'foggy'.*unknown to the simulator"):
        load_campaign(tiny_campaign(tmp_path, profiles=["clean", "foggy"]))
    with pytest.raises(StereoVOError, match="no_such_scenario.toml not found"):
        load_campaign(tiny_campaign(tmp_path, scenarios=("turn_90", "no_such_scenario")))
    bad = tiny_campaign(tmp_path).read_text().replace("sim_rear_axle.toml", "missing.toml")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(StereoVOError, match=r"\[configurations\] rear_axle: config file .*missing.toml not found"):
        load_campaign(tmp_path / "bad.toml")


def test_the_repository_campaigns_load():
    from stereovo.campaign import load_campaign
    from stereovo.verdict import MIN_PAIRS

    gain = load_campaign(REPO / "campaigns" / "nhc_gain.toml")
    suite = {"straight_200m", "turn_90", "s_curve", "roundabout", "stop_and_go", "u_turn", "hill", "misaligned_mount"}
    profiles = {"clean", "kitti"}  # the clean world and the KITTI-like sensor
    assert {d.scenario for d in gain.drives} == suite and len(gain.drives) == len(suite) * MIN_PAIRS * len(profiles)
    assert {d.profile for d in gain.drives} == profiles
    assert [c.name for c in gain.configs] == ["default", "rear_axle"]
    assert {d.size for d in gain.drives} == {(640, 480)}  # the size its committed records were made at
    long = load_campaign(REPO / "campaigns" / "long_routes.toml")
    assert {d.scenario for d in long.drives} == {"residential_1", "residential_2", "residential_3"}
    assert len({d.seed for d in long.drives}) >= MIN_PAIRS
    gnss = load_campaign(REPO / "campaigns" / "gnss_outages.toml")  # issue 17: both GNSS scenarios
    assert {d.scenario for d in gnss.drives} == {"gnss_tunnel", "gnss_urban_canyon"}
    assert all(c.data.get("gnss", {}).get("enabled") for c in gnss.configs) and len({d.seed for d in gnss.drives}) >= MIN_PAIRS


def test_the_record_key_changes_with_what_shapes_the_result(tmp_path):
    from stereovo.campaign import load_campaign, record_id

    a = load_campaign(tiny_campaign(tmp_path))
    b = load_campaign(tiny_campaign(tmp_path), frames=30)
    d, c = a.drives[0], a.configs[0]
    assert record_id(d, c, "v1") == record_id(load_campaign(tiny_campaign(tmp_path)).drives[0], c, "v1")
    assert record_id(d, c, "v1") != record_id(d, c, "v2")  # code version
    assert record_id(d, c, "v1") != record_id(d, a.configs[1], "v1")  # configuration
    assert record_id(d, c, "v1") != record_id(b.drives[0], c, "v1")  # frames
    assert record_id(d, c, "v1") != record_id(a.drives[1], c, "v1")  # seed


# -- a tiny campaign on a LocalCluster -----------------------------------------------------------
@pytest.mark.render
def test_a_tiny_campaign_runs_resumes_and_reports(tmp_path):
    """Stopped after its first drive (``limit=1``, as a kill would leave it) and run again: the
    second run skips exactly the records the first wrote, and the campaign ends with 4 drives x 2
    configurations, a combined table and a report."""
    import pyarrow.parquet as pq

    from stereovo.campaign import load_campaign, run_campaign

    spec = load_campaign(tiny_campaign(tmp_path))
    out = tmp_path / "out"
    first = run_campaign(spec, out, workers=2, limit=1, progress=False)
    written = sorted(p.name for p in (out / "records").glob("*.parquet"))
    assert (first.ok, first.failed, first.skipped, first.drives_run) == (2, 0, 0, 1) and len(written) == 2
    second = run_campaign(spec, out, workers=2, progress=False)
    assert (second.skipped, second.ok, second.failed, second.drives_run) == (2, 6, 0, 3)
    assert set(written) <= {p.name for p in (out / "records").glob("*.parquet")}
    table = pq.read_table(out / "records.parquet")
    assert table.num_rows == 8 and set(table.column("status").to_pylist()) == {"ok"}
    rows = table.to_pylist()
    assert {(r["scenario"], r["seed"], r["config"]) for r in rows} == {
        (s, k, c) for s in ("turn_90", "straight_200m") for k in (0, 1) for c in ("default", "rear_axle")}
    assert all(r["frames"] == 20 and r["distance_m"] > 10 and 0 < r["vo_rel_pct"] < 50 for r in rows)
    # one front end per drive: the two configurations of a drive share VO's error exactly
    by_drive = {}
    for r in rows:
        by_drive.setdefault(r["drive_id"], set()).add(r["vo_rel_pct"])
    assert all(len(v) == 1 for v in by_drive.values())
    # the seed changes the world: different drives, different VO errors
    assert len({r["vo_rel_pct"] for r in rows}) == 4
    assert not (out / "drives").exists()  # drives deleted after use
    report = (out / "report.md").read_text()
    assert "| turn_90 | clean | rear_axle | 2 |" in report and "too few drives" in report
    assert (out / "figures" / "ratios.png").stat().st_size > 0 and (out / "figures" / "errors_turn_90.png").exists()
    third = run_campaign(spec, out, workers=2, progress=False)  # nothing left: no cluster, nothing run
    assert (third.skipped, third.drives_run, third.ok) == (8, 0, 0)
    import pyarrow.dataset as ds  # records/ is a Parquet dataset too (DuckDB: read_parquet('records/*.parquet'))

    assert ds.dataset(out / "records", format="parquet").count_rows() == 8


@pytest.mark.render
def test_a_failing_task_is_recorded_and_the_others_finish(tmp_path):
    import pyarrow.parquet as pq

    from stereovo.campaign import load_campaign, run_campaign

    spec = load_campaign(tiny_campaign(tmp_path, scenarios=("turn_90",)))
    out = tmp_path / "out"
    s = run_campaign(spec, out, workers=2, progress=False, task=faulty_task, keep_drives=True)
    assert (s.ok, s.failed, s.drives_run) == (2, 2, 2)
    rows = pq.read_table(out / "records.parquet").to_pylist()
    failed = [r for r in rows if r["status"] == "failed"]
    assert {r["seed"] for r in failed} == {1} and all("fails on purpose" in r["error"] for r in failed)
    assert "## Failures" in (out / "report.md").read_text()
    assert any((out / "drives").iterdir())  # --keep-drives
    # the next run retries the failed drive only, on a running scheduler (--scheduler ADDRESS)
    from stereovo.campaign import make_cluster

    with make_cluster(1, dashboard=False) as cluster:
        again = run_campaign(spec, out, scheduler=cluster.scheduler_address, progress=False)
    assert (again.skipped, again.ok, again.failed, again.drives_run) == (2, 2, 0, 1)
    assert {r["status"] for r in pq.read_table(out / "records.parquet").to_pylist()} == {"ok"}


@pytest.mark.render
def test_the_workers_run_one_thread_each():
    from distributed import Client

    from stereovo.campaign import make_cluster, worker_report

    with make_cluster(2, dashboard=False) as cluster, Client(cluster) as client:
        info = client.scheduler_info(n_workers=-1)["workers"]
        assert len(info) == 2 and all(w["nthreads"] == 1 for w in info.values())
        assert all(w["memory_limit"] == 3 * 2**30 for w in info.values())
        for report in worker_report(client).values():
            assert report["cv2_threads"] == 1 and report["OMP_NUM_THREADS"] == "1" and report["OPENBLAS_NUM_THREADS"] == "1"


# -- the verdict -----------------------------------------------------------------------------------
def _pairs(gain: float, n: int = 10, noise: float = 0.05, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    e_vo = rng.uniform(0.01, 0.05, n)
    return e_vo, e_vo * gain * np.exp(rng.normal(0.0, noise, n))


def verdict_failures(verdict_of) -> list[str]:
    """The verdict properties, for any rule ``verdict_of(e_vo, e_nhc) -> str`` (the mutants' too)."""
    from stereovo.verdict import HELPS, HURTS, NO_EFFECT

    bad = []
    if (v := verdict_of(*_pairs(0.7))) != HELPS:
        bad.append(f"a clear 0.7 gain over 10 pairs: {v}")
    if (v := verdict_of(*_pairs(1.0 / 0.7))) != HURTS:
        bad.append(f"a clear 1.43 loss: {v}")
    for seed in range(1, 6):  # 1.0 +- noise: the geometric mean lands a little below or above 1
        if (v := verdict_of(*_pairs(1.0, noise=0.05, seed=seed))) != NO_EFFECT:
            bad.append(f"1.0 +- 5 % noise (seed {seed}): {v}")
    # most drives a little better, one 3x worse: the rank test rejects "no effect", the interval of the
    # geometric mean (1.05) straddles 1: not a detectable gain
    e_vo = np.ones(12)
    e_nhc = np.r_[np.full(11, 0.95), 3.0] * np.exp(np.random.default_rng(2).normal(0.0, 0.001, 12))
    if (v := verdict_of(e_vo, e_nhc)) != NO_EFFECT:
        bad.append(f"one outlier against eleven small gains: {v}")
    return bad


def test_the_verdict_states_a_clear_gain_and_no_effect_in_noise():
    from stereovo.verdict import paired_ratio, verdict

    assert verdict_failures(lambda a, b: verdict(paired_ratio(a, b))) == []
    r = paired_ratio(*_pairs(0.7))
    assert 0.65 < r.geometric_mean < 0.75 and r.ci_low < r.geometric_mean < r.ci_high < 1.0 and r.p_value < 0.01
    assert r.n == 10


def test_verdicts_that_ignore_the_interval_or_the_test_fail():
    """Mutants: a verdict from the geometric mean alone, one from the signed-rank test alone (it
    ignores the interval), and one from the interval alone with too few drives each fail."""
    from stereovo.verdict import HELPS, HURTS, NO_EFFECT, paired_ratio

    def from_mean(a, b):
        gm = paired_ratio(a, b).geometric_mean
        return HELPS if gm < 1 else HURTS

    def ignoring_ci(a, b):
        r = paired_ratio(a, b)
        return NO_EFFECT if r.p_value >= 0.05 else (HELPS if r.geometric_mean < 1 else HURTS)

    assert verdict_failures(from_mean)
    assert any("outlier" in f for f in verdict_failures(ignoring_ci))


def test_too_few_drives_give_no_verdict():
    from stereovo.verdict import TOO_FEW, paired_ratio, smallest_signed_rank_p, verdict, verdict_line

    r = paired_ratio(*_pairs(0.7, n=5))  # a clear gain, but 5 pairs: the rank test's floor is 0.0625
    assert smallest_signed_rank_p(5) == 0.0625 and r.p_value >= 0.0625 - 1e-12
    assert verdict(r) == TOO_FEW and "0.0625" in verdict_line(r)
    empty = paired_ratio([0.1, math.nan], [math.nan, 0.2])
    assert empty.n == 0 and "no pair" in verdict_line(empty)


def test_the_realism_profile_is_passed_to_the_simulator(tmp_path, monkeypatch):
    """Today's simulator knows "clean" only; one whose simulate takes ``realism`` and lists its
    profiles (sim.realism.PROFILES) gets the profile's name, and "clean" stays today's call."""
    import sys
    import types

    import sim.drive
    from stereovo.campaign import known_profiles, load_campaign, simulate_drive

    calls = []

    def fake_simulate(scenario, out, frames=None, size=None, seed=None, progress=True, kitti_root=None, on_frame=None, realism="clean"):
        calls.append({"seed": seed, "realism": realism, "frames": frames, "size": size})
        return Path(out)

    monkeypatch.setattr(sim.drive, "simulate", fake_simulate)
    monkeypatch.setitem(sys.modules, "sim.realism", types.SimpleNamespace(PROFILES={"clean": None, "kitti": None}))
    assert known_profiles() == ("clean", "kitti")
    spec = load_campaign(tiny_campaign(tmp_path, scenarios=("turn_90",), seeds=1, profiles=["clean", "kitti"]))
    for d in spec.drives:
        simulate_drive(d, tmp_path / d.drive_id)
    assert calls == [{"seed": 0, "realism": "clean", "frames": 20, "size": (320, 240)},
                     {"seed": 0, "realism": "kitti", "frames": 20, "size": (320, 240)}]
    with pytest.raises(StereoVOError, match=r"'foggy'.*it knows: clean, kitti"):
        load_campaign(tiny_campaign(tmp_path, profiles=["foggy"]))


def test_the_code_version_follows_the_code_that_makes_the_numbers(tmp_path):
    """Editing the estimator or the simulator changes the records' code version (they run again);
    editing a module that only presents them (the CLI, the report) does not."""
    from stereovo.campaign import source_hash

    for rel in ("stereovo/filter.py", "stereovo/cli.py", "stereovo/campaign_report.py", "sim/drive.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x = 1\n")
    h0 = source_hash(tmp_path)
    for rel in ("stereovo/cli.py", "stereovo/campaign_report.py"):
        (tmp_path / rel).write_text("x = 2\n")
        assert source_hash(tmp_path) == h0, rel
    for rel in ("stereovo/filter.py", "sim/drive.py"):
        (tmp_path / rel).write_text("x = 3\n")
        assert source_hash(tmp_path) != h0, rel
        h0 = source_hash(tmp_path)


def test_the_command_refuses_an_unknown_profile_before_any_drive(tmp_path):
    from typer.testing import CliRunner

    from stereovo.cli import app

    res = CliRunner().invoke(app, ["campaign", str(tiny_campaign(tmp_path, profiles=["foggy"])), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "realism profile(s) ['foggy'] unknown to the simulator (it knows: clean" in res.output
    assert not (tmp_path / "out").exists()


@pytest.mark.render
def test_a_gnss_drive_records_its_outages_and_the_report_judges_them(tmp_path):
    """A configuration with [gnss] enabled on a drive with an outage: the record holds the outage's
    end errors of VO+GNSS and VO+NHC+GNSS; one without GNSS leaves those columns null."""
    import pyarrow as pa

    from stereovo.campaign import code_version, drive_task, load_campaign, record_schema
    from stereovo.campaign_report import write_report

    scenario = tmp_path / "gnss_straight.toml"
    scenario.write_text('name = "gnss_straight"\nseed = 3\n[speed]\ncruise = 8.0\ninitial = 8.0\n'
                        '[route]\nsegments = [ { straight = 60 } ]\n'
                        '[gnss]\nreceiver = "dgps"\nrate_hz = 1.0\noutages = [[1.5, 3.5]]\n')  # fmt: skip
    camp = tmp_path / "gnss.toml"
    camp.write_text(f'name = "gnss"\nscenarios = ["{scenario}"]\nseeds = 1\nframes = 40\nsize = [320, 240]\n'
                    f'[configurations]\ndefault = "default"\ngnss = "{REPO / "configs" / "gnss.toml"}"\n')  # fmt: skip
    spec = load_campaign(camp)
    records = drive_task(spec.drives[0], spec.configs, code_version(), "gnss", str(tmp_path / "drives"))
    by = {r["config"]: r for r in records}
    assert by["default"]["status"] == by["gnss"]["status"] == "ok", records
    assert by["default"].get("outages") is None  # no GNSS: its columns stay null
    g = by["gnss"]
    assert g["outages"] == 1 and 10.0 < g["outage_distance_m"] < 25.0  # about 2 s at 8 m/s
    assert 0.0 < g["vo_gnss_outage_end_m"] < 5.0 and 0.0 < g["vo_nhc_gnss_outage_end_m"] < 5.0
    assert g["vo_nhc_gnss_outage_worst_pct"] == pytest.approx(100.0 * g["vo_nhc_gnss_outage_end_m"] / g["outage_distance_m"])
    # each outage's own figures: one outage, so its end errors are the RMS over the drive's outages
    assert g["vo_gnss_outage_ends_m"] == pytest.approx([g["vo_gnss_outage_end_m"]])
    assert g["vo_nhc_gnss_outage_ends_m"] == pytest.approx([g["vo_nhc_gnss_outage_end_m"]])
    assert g["outage_distances_m"] == pytest.approx([g["outage_distance_m"]]) and 1.5 < g["outage_durations_s"][0] < 2.5
    assert by["default"].get("vo_nhc_gnss_outage_ends_m") is None
    report = write_report(pa.Table.from_pylist(records, schema=record_schema()), tmp_path / "out", "gnss").read_text()
    assert "## GNSS outages" in report and "| gnss_straight | clean | gnss | 1 | 1 |" in report
    end_pct = 100.0 * g["vo_nhc_gnss_outage_ends_m"][0] / g["outage_distances_m"][0]
    assert f"(mostly straight) | {g['vo_gnss_outage_ends_m'][0]:.2f} | {g['vo_nhc_gnss_outage_ends_m'][0]:.2f} | {end_pct:.2f} / {end_pct:.2f} |" in report
    assert "| gnss_straight | clean | default | 1 | 1 |" not in report  # the configuration without GNSS has no row
