"""The command line end to end: `stereovo run` on the KITTI extracts writes every file with sane
values; bad input ends in a clear message or a flagged epoch; `simulate` writes a readable drive."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from stereovo.cli import app
from stereovo.datasets import open_dataset

runner = CliRunner()
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
METRIC_KEYS = {
    "east_rms_m", "north_rms_m", "horizontal_rms_m", "east_max_m", "north_max_m", "horizontal_max_m",
    "distance_m", "relative_horizontal_error_pct", "final_horizontal_error_m", "final_horizontal_error_pct",
    "kitti_t_err_pct", "kitti_r_err_deg_per_100m",
    "frames", "frames_per_second",
}  # fmt: skip
FILES = ("metrics.json", "poses_vo.txt", "poses_vo_nhc.txt", "poses_reference.txt", "poses_vo.tum", "poses_vo_nhc.tum",
         "errors.csv", "trajectories.png", "errors.png", "motions.npz")  # fmt: skip


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("cmd", [[], ["run"], ["simulate"], ["demo"], ["bench"]])
def test_every_command_has_help(cmd):
    r = invoke(*cmd, "--help")
    assert r.exit_code == 0 and "Usage" in r.output


@pytest.mark.kitti
@pytest.mark.parametrize("which", ["raw", "odometry"])
def test_run_writes_every_file_with_sane_values(which, kitti_raw_drive, kitti_odometry_seq, tmp_path):
    drive, frames, dist = {"raw": (kitti_raw_drive, 154, 69.4), "odometry": (kitti_odometry_seq, 100, 84.1)}[which]
    r = invoke("run", drive, "--out", tmp_path, "--no-progress")
    assert r.exit_code == 0, r.output
    for name in FILES:
        assert (tmp_path / name).stat().st_size > 0, name
    data = json.loads((tmp_path / "metrics.json").read_text())
    for est in ("vo", "vo_nhc"):
        m = data[est]
        assert set(m) == METRIC_KEYS
        assert m["frames"] == frames
        assert m["distance_m"] == pytest.approx(dist, rel=0.01)
        assert 0 < m["relative_horizontal_error_pct"] < 10
        assert m["horizontal_rms_m"] <= m["horizontal_max_m"]
        assert m["kitti_t_err_pct"] is None  # under 100 m: no KITTI segment fits
        assert m["frames_per_second"] > 1
    poses = np.loadtxt(tmp_path / "poses_vo_nhc.txt")
    assert poses.shape == (frames, 12)
    assert "Stereo VO" in r.output and "Horizontal RMS" in r.output  # the results table


def _copy_odometry(src, dst, frames=12):
    seq = dst / "sequences" / "00"
    for cam in ("image_0", "image_1"):
        (seq / cam).mkdir(parents=True)
        for i in range(frames):
            shutil.copy(src / cam / f"{i:06d}.png", seq / cam / f"{i:06d}.png")
    shutil.copy(src / "calib.txt", seq / "calib.txt")
    (seq / "times.txt").write_text("\n".join(src.joinpath("times.txt").read_text().split()[:frames]) + "\n")
    (dst / "poses").mkdir()
    (dst / "poses" / "00.txt").write_text("\n".join((src.parents[1] / "poses" / "00.txt").read_text().splitlines()[:frames]) + "\n")
    return seq


@pytest.mark.kitti
def test_corrupt_and_blank_images_flag_their_epochs_and_the_run_goes_on(kitti_odometry_seq, tmp_path):
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti")
    (seq / "image_1" / "000004.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    cv2.imwrite(str(seq / "image_0" / "000007.png"), np.full((376, 1241), 90, np.uint8))
    r = invoke("run", seq, "--out", tmp_path / "out", "--no-progress")
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "out" / "metrics.json").read_text())["meta"]
    flagged = {e["index"]: e for e in meta["flagged_epochs"]}
    assert set(flagged) == {4, 7}
    assert flagged[4]["status"] == "bad_frame" and "000004.png" in flagged[4]["message"] and "frame 4" in flagged[4]["message"]
    assert flagged[7]["status"] == "bad_frame" and "000007.png" in flagged[7]["message"] and "blank" in flagged[7]["message"]
    assert np.loadtxt(tmp_path / "out" / "poses_vo.txt").shape == (12, 12)  # nothing lost


@pytest.mark.kitti
def test_missing_right_image_is_a_clear_error(kitti_odometry_seq, tmp_path):
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti")
    (seq / "image_1" / "000006.png").unlink()
    r = invoke("run", seq, "--out", tmp_path / "out", "--no-progress")
    assert r.exit_code == 2
    assert "000006.png" in r.output and "right" in r.output
    assert "Traceback" not in r.output


@pytest.mark.kitti
def test_calibration_that_does_not_parse_is_a_clear_error(kitti_odometry_seq, tmp_path):
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    (seq / "calib.txt").write_text("P0: 718.8 0 607.19 zero\nP1: 1 2 3\n")
    r = invoke("run", seq, "--out", tmp_path / "out", "--no-progress")
    assert r.exit_code == 2 and "calib.txt" in r.output and "P0" in r.output


def test_run_on_a_folder_that_is_no_drive_is_a_clear_error(tmp_path):
    r = invoke("run", tmp_path, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "neither a KITTI raw drive" in r.output


def test_bad_config_is_a_clear_error(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[nhc]\nyaw_rate_treshold = 0.1\n")
    r = invoke("run", tmp_path, "--config", cfg, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "yaw_rate_treshold" in r.output and "c.toml" in r.output


@pytest.mark.render
def test_simulate_writes_a_drive_the_reader_opens(tmp_path):
    pytest.importorskip("sim.gl", reason="the simulator needs MuJoCo")  # picks the GL backend first
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path, "--frames", 4, "--size", "346x258", "--no-progress")
    assert r.exit_code == 0, r.output
    drive = next(tmp_path.glob("*/*_drive_*_sync"))
    ds = open_dataset(drive)
    assert len(ds) == 4 and (ds.rig.width, ds.rig.height) == (346, 258)
    assert ds.reference is not None and len(ds.reference) == 4


def test_simulate_rejects_a_bad_size(tmp_path):
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path, "--size", "big")
    assert r.exit_code == 2 and "WxH" in r.output


@pytest.mark.render
def test_demo_runs_end_to_end(tmp_path):
    """The README's first command, shortened to 25 frames: simulate, run both, write table and figures."""
    pytest.importorskip("sim.gl", reason="the demo needs MuJoCo")
    r = invoke("demo", "--out", tmp_path, "--frames", 25)
    assert r.exit_code == 0, r.output
    for name in ("metrics.json", "trajectories.png", "errors.png"):
        assert (tmp_path / "results" / name).stat().st_size > 0
    assert "Stereo VO with NHC" in r.output
    data = json.loads((tmp_path / "results" / "metrics.json").read_text())
    assert data["vo"]["frames"] == 25 and data["vo_nhc"]["distance_m"] > 15
