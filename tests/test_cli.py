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


@pytest.mark.parametrize("cmd", [[], ["run"], ["eval"], ["simulate"], ["demo"], ["bench"]])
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
# -- stereovo eval -----------------------------------------------------------------------------------


@pytest.mark.kitti
def test_eval_of_runs_own_poses_reproduces_runs_metrics(kitti_raw_drive, tmp_path):
    """20 frames from frame 30 of raw 0005: `eval` on the KITTI and TUM pose files `run` wrote gives
    run's metrics.json figures (to the files' printed precision), and writes the same kinds of files."""
    r = invoke("run", kitti_raw_drive, "--first", 30, "--frames", 20, "--out", tmp_path / "run", "--no-progress")
    assert r.exit_code == 0, r.output
    ran = json.loads((tmp_path / "run" / "metrics.json").read_text())
    for est in ("vo", "vo_nhc"):
        for fmt in ("kitti", "tum"):
            out = tmp_path / f"eval-{est}-{fmt}"
            poses = tmp_path / "run" / f"poses_{est}.{'txt' if fmt == 'kitti' else 'tum'}"
            r = invoke("eval", poses, "--reference", kitti_raw_drive, "--format", fmt, "--first", 30, "--frames", 20,
                       "--out", out, "--name", est)  # fmt: skip
            assert r.exit_code == 0, r.output
            got = json.loads((out / "metrics.json").read_text())[est]
            assert set(got) == METRIC_KEYS and got["frames"] == 20 and got["frames_per_second"] is None
            for key, value in ran[est].items():
                if key != "frames_per_second" and value is not None:
                    assert got[key] == pytest.approx(value, rel=1e-6, abs=1e-6), (est, fmt, key)
            for name in ("errors.csv", "trajectories.png", "errors.png", f"poses_{est}.txt"):
                assert (out / name).stat().st_size > 0, name


def mercator_reference(ds) -> np.ndarray:
    """The ground truth of the evaluator the anchor README's figures come from: camera-0 poses from OXTS
    as KITTI's raw devkit builds them (spherical Mercator, scale cos(lat0)), in the first camera's frame,
    errors in its x-z plane: placed as an odometry sequence's poses are (Reference.from_camera_poses)."""
    from scipy.spatial.transform import Rotation

    from stereovo.geometry import inv_T, make_T
    from stereovo.reference import Reference

    o, er = ds.oxts, 6378137.0
    scale = np.cos(np.radians(o[0, 0]))
    t = np.stack([scale * np.radians(o[:, 1]) * er, scale * er * np.log(np.tan(np.radians(90 + o[:, 0]) / 2)), o[:, 2]], 1)
    R = Rotation.from_euler("ZYX", o[:, [5, 4, 3]]).as_matrix()
    T = np.stack([make_T(R[i], t[i]) for i in range(len(o))]) @ inv_T(ds.T_cam0_imu)
    return Reference.from_camera_poses(inv_T(T[0]) @ T).T_enu_cam0


@pytest.mark.kitti
def test_eval_of_the_libviso2_anchor_on_raw_0039(kitti, tmp_path):
    """The anchor's README quotes 0.86 % final and 0.44 % RMS of the distance on 0039. This package's
    ECEF reference gives 1.02 % and 0.53 % for the same file: the README's evaluator builds its ground
    truth as KITTI's devkit does, in a spherical Mercator projection whose east and north scales differ
    from the ellipsoid's by 0.19 % and 0.10 % at 49 deg N, so its path is turned by ~1.4 mrad against
    the OXTS attitude on this north-east heading, which shifts 1.7 m of error by ~0.25 m. The same
    scoring code on that Mercator ground truth gives the README's figures, to their rounding."""
    drive = kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0039_sync"
    poses = kitti / "anchors" / "libviso2" / "2011_09_26_drive_0039.txt"
    if not (drive.is_dir() and poses.is_file()):
        pytest.skip(f"{drive} or {poses} not found")
    r = invoke("eval", poses, "--reference", drive, "--out", tmp_path, "--name", "libviso2")
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "metrics.json").read_text())["libviso2"]
    assert m["frames"] == 188 and m["distance_m"] == pytest.approx(163.4, abs=0.05)
    assert m["final_horizontal_error_pct"] == pytest.approx(1.02, abs=0.005)
    assert m["relative_horizontal_error_pct"] == pytest.approx(0.53, abs=0.005)
    assert (tmp_path / "trajectories.png").stat().st_size > 0

    from stereovo.evaluation import drive_metrics
    from stereovo.scoring import place_in_reference, read_pose_file

    T_ref = mercator_reference(open_dataset(drive))
    readme = drive_metrics(place_in_reference(read_pose_file(poses)[0], T_ref), T_ref)
    assert readme.final_horizontal_error_pct == pytest.approx(0.86, abs=0.005)
    assert readme.relative_horizontal_error_pct == pytest.approx(0.44, abs=0.005)


def _bad_line(lines: list[str], k: int, fields: list[str]) -> list[str]:
    return lines[:k] + [" ".join(fields)] + lines[k + 1 :]


@pytest.mark.kitti
@pytest.mark.parametrize(
    "case, fmt, line, words",
    [
        ("too few rows", "kitti", 99, ["ends after 99 poses", "100 frames"]),
        ("too many rows", "kitti", 101, ["pose 101 of 101", "100 frames"]),
        ("wrong count of numbers", "kitti", 8, ["11 numbers", "12"]),
        ("not a number", "kitti", 8, ["'x1'", "not a number"]),
        ("nan", "kitti", 8, ["'nan'", "not a finite number"]),
        ("scaled rotation", "kitti", 8, ["not a rotation"]),
        ("reflection", "kitti", 8, ["not a rotation", "det -1"]),
        ("tum quaternion", "tum", 9, ["quaternion", "not a rotation"]),
    ],
)
def test_eval_bad_pose_files_are_one_line_errors(case, fmt, line, words, kitti_odometry_seq, kitti, tmp_path):
    good = (kitti / "anchors" / "libviso2" / "odometry_00.txt").read_text().splitlines()
    if fmt == "tum":  # the same poses as TUM lines, after one comment line
        from scipy.spatial.transform import Rotation

        P = np.loadtxt(kitti / "anchors" / "libviso2" / "odometry_00.txt").reshape(-1, 3, 4)
        q = Rotation.from_matrix(P[:, :, :3]).as_quat()
        good = ["# t x y z qx qy qz qw"] + [" ".join(f"{v:.9f}" for v in [0.1 * k, *P[k, :, 3], *q[k]]) for k in range(len(P))]
    k = line - 1  # the line spoiled, from 0
    f = good[min(k, len(good) - 1)].split()
    lines = {
        "too few rows": good[:99],
        "too many rows": good + [good[-1]],
        "wrong count of numbers": _bad_line(good, k, f[:11]),
        "not a number": _bad_line(good, k, ["x1"] + f[1:]),
        "nan": _bad_line(good, k, f[:3] + ["nan"] + f[4:]),
        "scaled rotation": _bad_line(good, k, [f"{2 * float(v):.9e}" for v in f]),
        "reflection": _bad_line(good, k, [f"{-float(v):.9e}" if i in (0, 4, 8) else v for i, v in enumerate(f)]),
        "tum quaternion": _bad_line(good, k, f[:4] + [f"{2 * float(v):.9f}" for v in f[4:]]),
    }[case]
    bad = tmp_path / "poses.txt"
    bad.write_text("\n".join(lines) + "\n")
    r = invoke("eval", bad, "--reference", kitti_odometry_seq, "--format", fmt, "--out", tmp_path / "out")
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert str(bad) in r.output and f"line {line}:" in r.output, r.output
    for w in words:
        assert w in r.output, (w, r.output)
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_eval_of_a_missing_pose_file_is_a_clear_error(tmp_path):
    from stereovo.scoring import read_pose_file

    with pytest.raises(Exception, match="pose file .*nothing.txt: cannot be read"):
        read_pose_file(tmp_path / "nothing.txt")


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
