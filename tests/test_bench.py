"""Bench reports on made-up numbers: the long-route targets table and its reading (stereovo.bench.targets_markdown), the KITTI odometry overall figure."""

import json
import shutil
from types import SimpleNamespace as NS

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereovo.bench import targets_markdown


def _run(vo: float, nhc: float) -> dict:
    return {"vo": NS(relative_horizontal_error_pct=vo), "vo_nhc": NS(relative_horizontal_error_pct=nhc)}


def _diag(bias_cut: float) -> dict:
    # VO: yaw-rate bias -0.1 mrad/s that builds all of its -2 degree end heading error; NHC halves the
    # noise and removes ``bias_cut`` of the bias, and what is left builds all of its heading error
    left = 1 - bias_cut
    return {
        "nhc_applied": 0.8, "vx_rms_vo": 0.012, "vx_rms_nhc": 0.006,
        "wy_mean_vo": -1e-4, "wy_mean_nhc": -1e-4 * left, "wy_std_vo": 4e-4, "wy_std_nhc": 2e-4,
        "yaw_from_bias_vo_deg": -2.0, "heading_error_end_vo_deg": -2.0, "heading_error_end_nhc_deg": -2.0 * left,
    }  # fmt: skip


def test_targets_table_and_reading():
    runs = {"residential_1": _run(0.4, 0.16), "residential_2": _run(0.3, 0.25), "replay_x": _run(0.1, 0.09)}
    diags = {"residential_1": _diag(0.6), "residential_2": _diag(0.2), "replay_x": _diag(0.1)}
    md = targets_markdown(runs, diags)
    assert "| residential_1 | 0.400 | 0.160 | 0.40 | yes | yes |" in md
    assert "| residential_2 | 0.300 | 0.250 | 0.83 | no | no |" in md
    assert "| replay_x | 0.100" not in md  # the targets are the long routes' only
    assert "noise (std) by 50-50 %" in md and "bias (mean) by 20-60 %" in md
    assert "builds 100-100 % of VO's heading error" in md
    assert md.rstrip().endswith("That remaining bias is what keeps residential_2 above half of VO's error.")


def test_reading_names_no_route_when_every_ratio_is_met():
    runs = {"residential_1": _run(0.4, 0.16)}
    md = targets_markdown(runs, {"residential_1": _diag(0.6)})
    assert "above half of VO's error" not in md


# -- the KITTI odometry benchmark's overall figure --------------------------------------------------


def _segments(t_errs, r_errs):
    return np.array([(10 * i, 100.0, t, r) for i, (t, r) in enumerate(zip(t_errs, r_errs))])


def test_overall_kitti_error_is_the_mean_over_all_segments_not_over_sequences():
    from stereovo.evaluation import kitti_overall_error

    a = _segments([0.01, 0.01, 0.01], [1e-4, 1e-4, 1e-4])  # three segments at 1 %
    b = _segments([0.05], [5e-4])  # one segment at 5 %
    overall = kitti_overall_error([a, b])
    assert overall.t_err == pytest.approx(0.02)  # (3 * 1 % + 5 %) / 4, the devkit's getStats(total_err)
    assert overall.t_err != pytest.approx((0.01 + 0.05) / 2)  # not the mean of the sequences' figures
    assert overall.r_err == pytest.approx(2e-4)
    assert overall.t_err_pct == pytest.approx(2.0) and len(overall.segments) == 4
    # a sequence without segments (shorter than 100 m) adds nothing; none at all is None
    assert kitti_overall_error([a, np.empty((0, 4)), b]).t_err == pytest.approx(0.02)
    assert kitti_overall_error([np.empty((0, 4))]) is None and kitti_overall_error([]) is None


def test_overall_kitti_error_of_one_sequence_is_its_own():
    from stereovo.evaluation import kitti_odometry_error, kitti_overall_error, kitti_segment_errors
    from stereovo.geometry import make_T

    # 300 m straight at 1 m a frame, the estimate 1 % long and turning 0.1 mrad a frame
    ref = np.stack([make_T(np.eye(3), np.array([0.0, 0.0, float(k)])) for k in range(300)])
    est = np.stack([make_T(Rotation.from_rotvec([0.0, 1e-4 * k, 0.0]).as_matrix(), np.array([0.0, 0.0, 1.01 * k])) for k in range(300)])
    one = kitti_odometry_error(ref, est)
    overall = kitti_overall_error([kitti_segment_errors(ref, est)])
    assert overall.t_err == pytest.approx(one.t_err) and overall.r_err == pytest.approx(one.r_err)


def _odometry_summary(sequences: dict) -> dict:
    return {"title": "t", "root": "/r", "config_file": None, "sequences": sequences, "skipped": {"11": "no ground truth"},
            "overall": {"frames": 1100, "length_m": 884.1, "segments": 70,
                        "vo": {"t_err_pct": 1.5, "r_err_deg_per_100m": 0.4}, "vo_nhc": {"t_err_pct": 1.25, "r_err_deg_per_100m": 0.35}}}  # fmt: skip


def test_odometry_table_prints_numbers_and_says_why_a_short_sequence_has_none():
    from stereovo.bench import odometry_markdown

    def est(t, r, rel):
        return {"t_err_pct": t, "r_err_deg_per_100m": r, "relative_horizontal_error_pct": rel}

    md = odometry_markdown(_odometry_summary({
        "00": {"frames": 100, "length_m": 84.1, "segments": 0, "vo": est(None, None, 1.755), "vo_nhc": est(None, None, 1.731)},
        "05": {"frames": 1000, "length_m": 800.0, "segments": 70, "vo": est(1.5, 0.4, 0.9), "vo_nhc": est(1.25, 0.35, 0.5)},
    }))  # fmt: skip
    short = "n/a: shorter than 100 m"
    assert f"| 00 | 100 | 84.1 | 0 | {short} | {short} | {short} | {short} | 1.755 | 1.731 |" in md
    assert "| 05 | 1000 | 800.0 | 70 | 1.50 | 0.400 | 1.25 | 0.350 | 0.900 | 0.500 |" in md
    assert "| **overall** | 1100 | 884.1 | 70 | 1.50 | 0.400 | 1.25 | 0.350 |" in md
    assert "| 0.00 |" not in md and "- 11: no ground truth" in md


# -- stereovo bench --kitti-odometry on the shared extract's layout ---------------------------------


def _invoke(*args):
    from typer.testing import CliRunner

    from stereovo.cli import app

    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.kitti
def test_bench_kitti_odometry_on_the_extract_matches_run(kitti, kitti_odometry_seq, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the scratch run folders go to ./runs
    r = _invoke("bench", "--kitti-odometry", kitti / "odometry", "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    seq = summary["sequences"]["00"]
    assert seq["frames"] == 100 and seq["length_m"] == pytest.approx(84.1, abs=0.5) and seq["segments"] == 0
    assert summary["skipped"] == {}
    for est in ("vo", "vo_nhc"):
        assert seq[est]["t_err_pct"] is None and seq[est]["r_err_deg_per_100m"] is None  # no 100 m segment
        assert summary["overall"][est]["t_err_pct"] is None
        assert np.loadtxt(tmp_path / "out" / "poses" / est / "00.txt").shape == (100, 12)
    md = (tmp_path / "out" / "results.md").read_text()
    assert "| 00 | 100 | 84.1 | 0 | n/a: shorter than 100 m |" in md
    # the relative horizontal error is stereovo run's on the same sequence
    r = _invoke("run", kitti_odometry_seq, "--out", tmp_path / "run", "--no-progress")
    assert r.exit_code == 0, r.output
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    for est in ("vo", "vo_nhc"):
        assert seq[est]["relative_horizontal_error_pct"] == pytest.approx(metrics[est]["relative_horizontal_error_pct"], rel=1e-12)
        assert f"| {seq[est]['relative_horizontal_error_pct']:.3f} |" in md
    # the published poses are run's KITTI pose files (the devkit's input)
    assert (tmp_path / "out" / "poses" / "vo_nhc" / "00.txt").read_text() == (tmp_path / "run" / "poses_vo_nhc.txt").read_text()


@pytest.mark.kitti
def test_bench_kitti_odometry_lists_a_sequence_without_poses_as_skipped(kitti_odometry_seq, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "odometry"
    seq = root / "sequences" / "00"
    for cam in ("image_0", "image_1"):  # 12 frames of the extract, with their poses
        (seq / cam).mkdir(parents=True)
        for i in range(12):
            shutil.copy(kitti_odometry_seq / cam / f"{i:06d}.png", seq / cam / f"{i:06d}.png")
    shutil.copy(kitti_odometry_seq / "calib.txt", seq / "calib.txt")
    (seq / "times.txt").write_text("\n".join((kitti_odometry_seq / "times.txt").read_text().split()[:12]) + "\n")
    (root / "poses").mkdir()
    gt = (kitti_odometry_seq.parents[1] / "poses" / "00.txt").read_text().splitlines()[:12]
    (root / "poses" / "00.txt").write_text("\n".join(gt) + "\n")
    shutil.copytree(seq, root / "sequences" / "11")  # a test sequence: images, no poses
    r = _invoke("bench", "--kitti-odometry", root, "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert list(summary["sequences"]) == ["00"] and list(summary["skipped"]) == ["11"]
    assert str(root / "poses" / "11.txt") in summary["skipped"]["11"]
    md = (tmp_path / "out" / "results.md").read_text()
    assert "| 00 | 12 |" in md and "- 11: no ground truth" in md and "| 11 |" not in md
    assert not (tmp_path / "out" / "poses" / "vo" / "11.txt").exists()
    assert not list((tmp_path / "out").rglob(".*.tmp"))  # written through temporary files, renamed


@pytest.mark.parametrize("make", ["empty", "missing", "empty sequences folder", "only a test sequence"])
def test_bench_kitti_odometry_without_sequences_is_one_line_exit_2(make, tmp_path):
    root = tmp_path / "odo"
    if make != "missing":
        root.mkdir()
    if make in ("empty sequences folder", "only a test sequence"):
        (root / "sequences").mkdir()
        (root / "poses").mkdir()
    if make == "only a test sequence":  # nothing to score: an error that says why, not an empty table
        (root / "sequences" / "11" / "image_0").mkdir(parents=True)
    r = _invoke("bench", "--kitti-odometry", root, "--out", tmp_path / "out")
    assert r.exit_code == 2
    assert len(r.output.strip().splitlines()) == 1 and str(root) in r.output and "Traceback" not in r.output
    assert not (tmp_path / "out").exists()
    if make == "only a test sequence":
        assert str(root / "poses" / "11.txt") in r.output


def test_bench_kitti_odometry_runs_alone(tmp_path):
    r = _invoke("bench", "--kitti-odometry", tmp_path, "--sim", "--out", tmp_path / "out")
    assert r.exit_code == 2 and "--kitti-odometry runs alone" in r.output
    r = _invoke("bench")
    assert r.exit_code == 2 and "--kitti-odometry ROOT" in r.output


def test_a_configurations_runs_are_kept_apart_from_the_defaults(tmp_path, monkeypatch):
    """``stereovo bench --sim --config X --reuse-motions`` must not take the default run's motions:
    each configuration's run folder is its own (the drive, which no configuration changes, is shared).
    The drive and the run are stand-ins here: what is checked is where each run goes and what it reuses."""
    import stereovo.app
    import stereovo.bench as bench
    import stereovo.paper_tables
    import stereovo.simulated

    seen = []

    def run_drive(drive, run_dir, config, title, reuse_motions):
        seen.append((run_dir, reuse_motions and (run_dir / "motions.npz").exists()))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "motions.npz").write_bytes(b"")
        return {}

    monkeypatch.setattr(stereovo.simulated, "complete_drive", lambda d: d)
    monkeypatch.setattr(stereovo.simulated, "simulated_drive", lambda scenario, d, *a, **k: d)
    monkeypatch.setattr(stereovo.app, "run_drive", run_drive)
    monkeypatch.setattr(bench, "_keep_small", lambda run_dir, dest: None)
    monkeypatch.setattr(bench, "rate_diagnostics", lambda drive, run_dir, config: {})
    monkeypatch.setattr(bench, "targets_markdown", lambda runs, diagnostics: "")
    report = tmp_path / "report.md"
    monkeypatch.setattr(stereovo.paper_tables, "write_bench_report", lambda out, *a, **k: {"markdown": report})
    scenario = tmp_path / "residential_1.toml"
    config = tmp_path / "centre_rotation.toml"
    config.write_text("[motion]\nrotation_from = \"centre\"\n")
    common = dict(scratch=tmp_path / "runs", scenarios=[scenario], reuse_motions=True)
    bench.bench_sim(tmp_path / "out", tmp_path / "drives", None, **common)
    bench.bench_sim(tmp_path / "out", tmp_path / "drives", config, **common)
    (default_dir, reused_default), (config_dir, reused_other) = seen
    assert default_dir != config_dir and config_dir.name.endswith("centre_rotation")
    assert not reused_other  # the default's motions were there, and were not taken


def test_scenario_drives_take_the_drive_this_simulator_makes_not_a_stale_one(tmp_path, monkeypatch):
    """Two hill drives in the cache, one keyed by an older MuJoCo: the benchmarks must read the one the
    current simulator's key names (``stereovo.simulated.drive_key``), whichever sorts last (the mutant:
    the last by name, as before)."""
    pytest.importorskip("sim.gl", reason="the drive key names the MuJoCo version")  # picks the GL backend first
    from bench.extracts import REPO, scenario_drives
    from stereovo.simulated import drive_key

    monkeypatch.setenv("STEREOVO_CACHE", str(tmp_path))
    current = f"hill-{drive_key(REPO / 'scenarios' / 'hill.toml')}"
    for name in (current, "hill-ffffffffffff"):  # the stale one sorts last
        drive = tmp_path / "drives" / name / "2030_01_01" / "2030_01_01_drive_0001_sync"
        drive.mkdir(parents=True)
        (drive / "sim_meta.json").write_text(json.dumps({"complete": True}))
    found = scenario_drives()
    assert found["sim hill"].parents[1].name == current
    assert sorted((tmp_path / "drives").glob("hill-*/*/*_sync"))[-1].parents[1].name != current  # the mutant's pick
    assert "sim straight_200m" not in found  # not in this cache: left out, not taken from elsewhere


def test_kept_metrics_name_no_folder_of_this_machine(tmp_path):
    """The results folder's copy of a run's metrics names its drive and its reference's folder without
    the machine's layout (they were kept as absolute paths under the drives folder)."""
    from stereovo.bench import _keep_small

    drive = tmp_path / "drives" / "residential_1-kitti-1242x375" / "2030_01_01" / "2030_01_01_drive_0031_sync"
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"meta": {"drive": str(drive), "reference_source": str(drive / "oxts")}}))
    _keep_small(run, tmp_path / "kept")
    text = (tmp_path / "kept" / "metrics.json").read_text()
    assert str(tmp_path) not in text
    meta = json.loads(text)["meta"]
    assert meta["reference_source"] == "residential_1-kitti-1242x375/2030_01_01/2030_01_01_drive_0031_sync/oxts"
