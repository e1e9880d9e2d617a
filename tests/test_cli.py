"""The command line end to end: `stereovo run` on the KITTI extracts writes every file with sane
values; bad input ends in a clear message or a flagged epoch; `simulate` writes a readable drive."""

from __future__ import annotations

import json
import os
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


@pytest.mark.parametrize("cmd", [[], ["run"], ["eval"], ["simulate"], ["demo"], ["bench"], ["calibrate"]])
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
    # the disparity offset the front end estimated (results/kitti/disparity_offset.md: -0.25 / +0.04 px)
    offset = data["meta"]["disparity_offset_px"]
    assert offset < -0.15 if which == "raw" else 0.03 < offset < 0.1
    assert f"stereo disparity offset estimated: {offset:+.3f} px" in r.output
    # the frames' clock (stereovo/clock.py): a raw drive's arrival stamps scatter about it by 0.7 ms,
    # an odometry sequence's times.txt by well under 0.1 ms
    clock = data["meta"]["frame_clock"]
    assert 0.4 < clock["offset_std_ms"] < 1.5 if which == "raw" else clock["offset_std_ms"] < 0.2
    assert ("frame clock: the recorded stamps sit" in r.output) == (clock["offset_max_ms"] > 0)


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


def test_error_messages_print_square_brackets_as_written(tmp_path):
    """The error printer used rich markup: "unknown key 'x' in [tracking]" printed as "... in ", and a
    path holding "[/x]" ended in a rich MarkupError traceback instead of the message."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[tracking]\nx = 1\n")
    r = invoke("run", tmp_path, "--config", cfg, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "unknown key 'x' in [tracking]" in r.output
    odd = tmp_path / "[/x]" / "[speed]"
    odd.mkdir(parents=True)
    r = invoke("run", odd, "--out", tmp_path / "out")
    assert r.exit_code == 2 and f"{odd} is neither a KITTI raw drive" in r.output
    assert "Traceback" not in r.output and "MarkupError" not in r.output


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
    from stereovo.io import read_pose_file
    from stereovo.scoring import place_in_reference

    T_ref = mercator_reference(open_dataset(drive))
    readme = drive_metrics(place_in_reference(read_pose_file(poses)[0], T_ref), T_ref)
    assert readme.final_horizontal_error_pct == pytest.approx(0.86, abs=0.005)
    assert readme.relative_horizontal_error_pct == pytest.approx(0.44, abs=0.005)


def test_eval_against_the_rates_reference(kitti, kitti_raw_drive, kitti_odometry_seq, tmp_path):
    """`eval --reference-from rates` scores libviso2 on raw 0005 against the OXTS record's rates
    dead-reckoned (1.11 % RMS of the distance, as bench.reference_error builds that reference in
    results/kitti/reference_error.md) instead of its wandering positions (2.54 %); on an odometry sequence, with no OXTS record, it is a one-line error
    before anything is scored; the ground truth's extrapolated start of sequence 00 is named in metrics.json."""
    poses = kitti / "anchors" / "libviso2" / "2011_09_26_drive_0005.txt"
    if not poses.is_file():
        pytest.skip(f"{poses} not found")
    r = invoke("eval", poses, "--reference", kitti_raw_drive, "--reference-from", "rates", "--out", tmp_path / "rates")
    assert r.exit_code == 0, r.output
    got = json.loads((tmp_path / "rates" / "metrics.json").read_text())
    assert got["estimate"]["relative_horizontal_error_pct"] == pytest.approx(1.11, abs=0.01)
    assert "rates dead-reckoned" in got["meta"]["reference_source"] and got["meta"]["reference_note"] is None
    r = invoke("eval", kitti / "anchors" / "libviso2" / "odometry_00.txt", "--reference", kitti_odometry_seq,
               "--reference-from", "rates", "--out", tmp_path / "odo")  # fmt: skip
    assert r.exit_code == 2 and "needs an OXTS record" in r.output and not (tmp_path / "odo").exists()
    r = invoke("eval", kitti / "anchors" / "libviso2" / "odometry_00.txt", "--reference", kitti_odometry_seq, "--out", tmp_path / "odo")
    assert r.exit_code == 0, r.output
    assert "first 13 increments" in json.loads((tmp_path / "odo" / "metrics.json").read_text())["meta"]["reference_note"]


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
    from stereovo.io import read_pose_file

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
    # fewer frames into the same drive: nothing is deleted, and the command says what it kept
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path, "--frames", 2, "--size", "346x258", "--no-progress")
    assert r.exit_code == 0, r.output
    assert "already held 4 frames; all 4 are kept" in " ".join(r.output.split())
    assert len(open_dataset(drive)) == 4


def test_simulate_rejects_a_bad_size(tmp_path):
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path, "--size", "big")
    assert r.exit_code == 2 and "WxH" in r.output


@pytest.mark.parametrize("cmd", [["run"], ["simulate"], ["bench"], ["demo"]])
def test_help_shows_flags_as_flags(cmd):
    """typer's rich help printed "<bool>" beside --progress/--no-progress, --sim and even --help."""
    r = invoke(*cmd, "--help")
    assert r.exit_code == 0 and "<bool>" not in r.output, r.output
    assert "--help " in r.output


def test_help_states_the_size_limits_and_that_out_is_replaced():
    assert "16 to 8192 pixels" in " ".join(invoke("simulate", "--help").output.split())
    for cmd in ("run", "eval"):
        text = " ".join(invoke(cmd, "--help").output.split())
        assert "replaced whole" in text, (cmd, text)


@pytest.mark.parametrize("args, message", [
    (["--sim", "--realism", "foggy"], "--realism 'foggy': not a realism profile (known: clean, kitti)"),
    (["--sim", "--only", "residential_9"], "--only residential_9: not a simulated route"),
    (["--sim", "--size", "12x4"], "--size 12x4: each side must be 16 to 8192 pixels"),
    (["--kitti-root", "somewhere", "--realism", "kitti"], "--realism, --size, --world-style and --only choose the simulated routes"),
    (["--kitti-root", "somewhere", "--world-style", "kitti"], "--realism, --size, --world-style and --only choose the simulated routes"),
    (["--sim", "--world-style", "alpine"], "--world-style = 'alpine' is not a world style (known: kitti, suburban)"),
])  # fmt: skip
def test_bench_sim_options_are_checked_before_any_route_is_simulated(args, message, tmp_path):
    r = invoke("bench", *args, "--drives-dir", tmp_path / "drives", "--out", tmp_path / "out")
    assert r.exit_code == 2 and message in r.output, r.output
    assert not (tmp_path / "drives").exists() and not (tmp_path / "out").exists()


@pytest.mark.parametrize("size", ["100000x100000", "20000x16", "8x8"])
def test_simulate_refuses_sizes_beyond_the_cap_before_rendering(size, tmp_path, monkeypatch):
    """Old code: 100000x100000 ended in a MemoryError and left a skeleton drive that blocked the same
    --out; 20000x16 in a framebuffer error (the scenario file's 8192 cap was skipped by --size)."""
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path / "out", "--size", size, "--no-progress")
    assert r.exit_code == 2, r.output
    assert r.output.strip() == f"error: --size {size}: each side must be 16 to 8192 pixels"
    assert not (tmp_path / "out").exists()
    from sim.rig import RigSpec  # the Python API refuses it too, before any physics or rendering

    w, h = (int(x) for x in size.split("x"))
    with pytest.raises(ValueError, match="each side must be 16 to 8192 pixels"):
        RigSpec(width=w, height=h)


def test_simulate_with_another_seed_into_an_existing_drive_is_one_line(tmp_path):
    """Old code: an uncaught SimulationError traceback. The drive's sim_meta.json is written by hand
    (as the simulator writes it before the first image), so nothing is rendered."""
    pytest.importorskip("sim.gl", reason="the simulator needs MuJoCo")
    from sim.drive import simulator_version
    from sim.kitti_writer import drive_dir
    from sim.scenario import load_scenario

    sc = load_scenario(SCENARIOS / "turn_90.toml")
    drive = drive_dir(tmp_path, sc.date, sc.drive)
    drive.mkdir(parents=True)
    meta = {"fingerprint": sc.fingerprint(), "seed": sc.seed, "size": [346, 258], "simulator": simulator_version()}
    (drive / "sim_meta.json").write_text(json.dumps(meta))
    r = invoke("simulate", SCENARIOS / "turn_90.toml", "--out", tmp_path, "--size", "346x258", "--seed", sc.seed + 1,
               "--no-progress")  # fmt: skip
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "seed" in lines[0] and str(drive) in lines[0], r.output
    assert sorted(p.name for p in drive.iterdir()) == ["sim_meta.json"]  # nothing rendered or written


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


def _path_length(poses_file: Path) -> float:
    p = np.loadtxt(poses_file)[:, [3, 7, 11]]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@pytest.mark.kitti
def test_blank_frames_do_not_lengthen_the_vo_nhc_path(kitti_odometry_seq, tmp_path):
    """Blank frames are flagged and coasted over; the motion after each bridges the gap and must not
    count the coasted 0.1 s again. Old code, 100 frames with 5 blanked: VO+NHC path 87.1 m against
    82.6 m clean (here 30 frames with 3 blanked: 26.9 m against 24.4 m)."""
    clean = _copy_odometry(kitti_odometry_seq, tmp_path / "clean", frames=30)
    blank = _copy_odometry(kitti_odometry_seq, tmp_path / "blank", frames=30)
    for k in (8, 15, 22):
        cv2.imwrite(str(blank / "image_0" / f"{k:06d}.png"), np.zeros((376, 1241), np.uint8))
    for seq in (clean, blank):
        r = invoke("run", seq, "--out", seq.parent / "out", "--no-progress")
        assert r.exit_code == 0, r.output
    flagged = json.loads((blank.parent / "out" / "metrics.json").read_text())["meta"]["flagged_epochs"]
    assert [e["index"] for e in flagged] == [8, 15, 22]
    L_clean, L_blank = (_path_length(s.parent / "out" / "poses_vo_nhc.txt") for s in (clean, blank))
    assert L_blank == pytest.approx(L_clean, abs=0.1), (L_blank, L_clean)


def _swap_cameras(seq: Path) -> None:
    (seq / "image_0").rename(seq / "tmp")
    (seq / "image_1").rename(seq / "image_0")
    (seq / "tmp").rename(seq / "image_1")


@pytest.mark.kitti
def test_run_where_nothing_is_tracked_fails_and_says_why(kitti_odometry_seq, tmp_path):
    """image_0 and image_1 swapped: no positive disparity, no stereo track. Old code flagged 99 of 99
    epochs, exited 0 and wrote metrics.json with VO 61.8 % and VO+NHC 5.9 % (pure coasting)."""
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=12)
    _swap_cameras(seq)
    r = runner.invoke(app, ["run", str(seq), "--out", str(tmp_path / "out"), "--no-progress"])
    assert r.exit_code == 2, r.output
    assert "only 0 of 11 epochs produced a motion" in r.output and "cameras swapped" in r.output
    assert "calibration" in r.output and "[tracking]/[motion]" in r.output  # markup kept as text
    assert "Traceback" not in r.output
    assert not (tmp_path / "out").exists()  # nothing written


@pytest.mark.kitti
def test_untracked_front_end_stops_early(kitti_odometry_seq, tmp_path, monkeypatch):
    """With no motion in the first ABORT_UNTRACKED_AFTER epochs the VO pass stops there, not at the end."""
    import stereovo.pipeline as pipeline
    from stereovo.config import Config
    from stereovo.errors import StereoVOError

    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=12)
    _swap_cameras(seq)
    monkeypatch.setattr(pipeline, "ABORT_UNTRACKED_AFTER", 4)
    with pytest.raises(StereoVOError, match=r"only 0 of 4 epochs produced a motion \(stopped early; 4 few_features\)"):
        pipeline.run_vo(open_dataset(seq), Config(), progress=False)


def test_check_tracked_refuses_under_half():
    """The threshold: fewer than half of the epochs after the first with a motion is refused."""
    import types as _types

    from stereovo.errors import StereoVOError
    from stereovo.pipeline import MIN_TRACKED_FRACTION, check_tracked
    from stereovo.types import Motion, MotionStatus

    ds = _types.SimpleNamespace(root=Path("drive"), rig=_types.SimpleNamespace(baseline=0.54, fx=718.9))

    def stream(ok: int, bad: int):
        first = [Motion(0, 0.0, 0.0, status=MotionStatus.FIRST)]
        return first + [Motion(i, 0.1 * i, 0.1) for i in range(1, ok + 1)] + [
            Motion(ok + i, 0.1, 0.1, status=MotionStatus.RANSAC_FAILED, message=f"frame {ok + i}: no fit") for i in range(1, bad + 1)]

    assert MIN_TRACKED_FRACTION == 0.5
    check_tracked(ds, stream(5, 5))  # half: accepted
    with pytest.raises(StereoVOError, match=r"only 4 of 10 epochs produced a motion \(under 50%; 6 ransac_failed\)"):
        check_tracked(ds, stream(4, 6))
    check_tracked(ds, stream(1, 60), final=False)  # early check: one motion is enough to go on


def _copy_raw(src: Path, dst: Path, frames: int = 3) -> Path:
    """``dst/<date>/<drive>`` with the calibration and the first frames of the raw extract."""
    date = dst / src.parent.name
    drive = date / src.name
    date.mkdir(parents=True)
    for f in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        shutil.copy(src.parent / f, date / f)
    for sub in ("image_00", "image_01", "oxts"):
        (drive / sub / "data").mkdir(parents=True)
        ext = "txt" if sub == "oxts" else "png"
        for i in range(frames):
            shutil.copy(src / sub / "data" / f"{i:010d}.{ext}", drive / sub / "data")
        lines = (src / sub / "timestamps.txt").read_text().splitlines()[:frames]
        (drive / sub / "timestamps.txt").write_text("\n".join(lines) + "\n")
    return drive


def _nan_in(path: Path, key: str | None, position: int, row: int = 0) -> None:
    """nan in place of the number at ``position`` of the line ``key:`` (or of row ``row`` if key is None)."""
    lines = path.read_text().splitlines()
    i = row if key is None else next(j for j, ln in enumerate(lines) if ln.startswith(key + ":"))
    head, values = (key + ":", lines[i].split(":", 1)[1].split()) if key else ("", lines[i].split())
    values[position] = "nan"
    lines[i] = (head + " " if head else "") + " ".join(values)
    path.write_text("\n".join(lines) + "\n")


def _config(toml: str):
    def make(drive: Path) -> list[str]:
        cfg = drive.parent / "c.toml"
        cfg.write_text(toml + "\n")
        return ["--config", str(cfg)]

    return make


# (name, layout, how to break the copy -> extra CLI args, words the one-line error must hold)
BROKEN = [
    ("weighting typo", "odometry", _config('[motion]\nweighting = "identiy"'), ["c.toml", "[motion] weighting", "identiy"]),
    ("ransac -5", "odometry", _config("[motion]\nransac_iterations = -5"), ["c.toml", "[motion] ransac_iterations"]),
    ("ransac 0", "odometry", _config("[motion]\nransac_iterations = 0"), ["c.toml", "[motion] ransac_iterations"]),
    ("ransac 50.7", "odometry", _config("[motion]\nransac_iterations = 50.7"), ["c.toml", "ransac_iterations", "50.7"]),
    ("max_features -1", "odometry", _config("[tracking]\nmax_features = -1"), ["c.toml", "[tracking] max_features"]),
    ("nan P1", "odometry", lambda d: _nan_in(d / "calib.txt", "P1", 3), ["calib.txt", "'P1'", "non-finite"]),
    ("nan pose", "odometry", lambda d: _nan_in(d.parents[1] / "poses" / "00.txt", None, 3, row=2), ["00.txt", "row 2", "non-finite"]),
    ("nan time", "odometry", lambda d: _nan_in(d / "times.txt", None, 0, row=2), ["times.txt", "row 2", "not a finite time"]),
    ("16-bit image", "odometry", lambda d: cv2.imwrite(str(d / "image_0" / "000000.png"), np.full((376, 1241), 4000, np.uint16)),
     ["000000.png", "16-bit", "12-bit"]),
    ("nan R_rect_00", "raw", lambda d: _nan_in(d.parent / "calib_cam_to_cam.txt", "R_rect_00", 4),
     ["calib_cam_to_cam.txt", "'R_rect_00'", "non-finite"]),
    ("nan imu_to_velo", "raw", lambda d: _nan_in(d.parent / "calib_imu_to_velo.txt", "R", 0),
     ["calib_imu_to_velo.txt", "'R'", "non-finite"]),
    ("nan P_rect_01", "raw", lambda d: _nan_in(d.parent / "calib_cam_to_cam.txt", "P_rect_01", 3),
     ["calib_cam_to_cam.txt", "'P_rect_01'", "non-finite"]),
]  # fmt: skip


@pytest.mark.kitti
@pytest.mark.parametrize("name, layout, damage, words", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_input_is_one_line_naming_the_culprit_with_exit_code_2(name, layout, damage, words, kitti_raw_drive,
                                                                      kitti_odometry_seq, tmp_path):  # fmt: skip
    """Each of these used to end in a traceback (LinAlgError, ValueError, TypeError) or in a normal
    report of nonsense (NaN baseline, max_features = -1, 16-bit images read as near-black)."""
    if layout == "raw":
        drive = _copy_raw(kitti_raw_drive, tmp_path / "kitti")
    else:
        drive = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    extra = damage(drive)
    out = tmp_path / "out"
    r = runner.invoke(app, ["run", str(drive), "--out", str(out), "--no-progress", *(extra if isinstance(extra, list) else [])])
    assert r.exit_code == 2, (r.output, r.exception)
    assert "Traceback" not in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()  # stopped before anything was written
    if extra:  # the configuration is checked before the drive is even opened
        assert "frames," not in r.stdout


# -- the results folder: checked before the compute, written whole or not at all ----------------------


def _old_results(out: Path) -> dict[str, bytes]:
    """An earlier run's folder (what a run writes, with recognisable content)."""
    out.mkdir(parents=True)
    files = {"metrics.json": b'{"old": true}\n', "poses_vo.txt": b"old poses\n", "trajectories.png": b"old png"}
    for name, data in files.items():
        (out / name).write_bytes(data)
    return files


def _folder(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in out.iterdir()}


def _no_partial_left(parent: Path) -> None:
    left = [p.name for p in parent.iterdir() if ".partial-" in p.name or ".old-" in p.name or ".stereovo-probe" in p.name]
    assert not left, left


@pytest.mark.kitti
@pytest.mark.parametrize("fails", ["errors.csv", "trajectories.png", "ctrl-c"])
@pytest.mark.parametrize("earlier", [True, False], ids=["over-an-earlier-run", "new-out"])
def test_a_run_that_fails_while_writing_leaves_out_as_it_was(fails, earlier, kitti_odometry_seq, tmp_path, monkeypatch):
    """Old code wrote metrics.json first, then the poses, the CSV and the figures into OUT itself: a
    failure (full disk) or Ctrl-C midway left a complete-looking metrics.json beside missing files, or
    a new metrics.json beside an earlier run's poses and figures."""
    import stereovo.report as report

    def boom(*args, **kwargs):
        if fails == "ctrl-c":
            raise KeyboardInterrupt
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report, "plot_trajectories" if fails != "errors.csv" else "write_errors_csv", boom)
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    out = tmp_path / "results" / "out"
    before = _old_results(out) if earlier else None
    r = runner.invoke(app, ["run", str(seq), "--out", str(out), "--no-progress"])
    if fails == "ctrl-c":
        assert r.exit_code != 0 and not isinstance(r.exception, OSError), r.output
    else:
        assert r.exit_code == 2, (r.output, r.exception)
        assert "No space left on device" in r.stderr and str(out) in r.stderr and "left as it was" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    if earlier:
        assert _folder(out) == before
    else:
        assert not out.exists()
    _no_partial_left(out.parent)


@pytest.mark.kitti
def test_a_run_replaces_an_earlier_runs_folder_whole(kitti_odometry_seq, tmp_path):
    """Old code wrote over the files one by one and kept whatever else the folder held."""
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    out = tmp_path / "out"
    _old_results(out)
    (out / "poses_libviso2.txt").write_text("an earlier run's extra estimator\n")
    r = invoke("run", seq, "--out", out, "--no-progress")
    assert r.exit_code == 0, r.output
    assert "poses_libviso2.txt" not in _folder(out)
    assert json.loads((out / "metrics.json").read_text())["vo"]["frames"] == 3
    assert set(_folder(out)) == {*FILES, "poses_reference.tum"}
    _no_partial_left(tmp_path)


@pytest.mark.kitti
def test_an_eval_that_fails_while_writing_leaves_out_as_it_was(kitti_odometry_seq, kitti, tmp_path, monkeypatch):
    import stereovo.report as report

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report, "plot_errors", boom)
    out = tmp_path / "out"
    before = _old_results(out)
    r = runner.invoke(app, ["eval", str(kitti / "anchors" / "libviso2" / "odometry_00.txt"), "--reference", str(kitti_odometry_seq),
                            "--out", str(out)])  # fmt: skip
    assert r.exit_code == 2, (r.output, r.exception)
    assert "No space left on device" in r.stderr and str(out) in r.stderr
    assert _folder(out) == before
    _no_partial_left(tmp_path)


def _unwritable(tmp_path: Path) -> Path:
    """A folder in which nothing can be created: a read-only folder, or for root (who writes anywhere) /sys."""
    if os.geteuid() == 0:
        return Path("/sys") / "stereovo-out"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return ro / "out"


OUT_CASES = {
    "an existing file": (lambda seq, tmp: tmp.joinpath("out.txt").write_text("x") and tmp / "out.txt", "is a file, not a folder"),
    "a read-only location": (lambda seq, tmp: _unwritable(tmp), "cannot create a folder in"),
    "inside the image folder": (lambda seq, tmp: seq / "image_0" / "out", "is inside the image folder"),
    "a folder of other files": (lambda seq, tmp: tmp.joinpath("notes").mkdir() or tmp.joinpath("notes", "todo.txt").write_text("x")
                                and tmp / "notes", "'todo.txt', which no run writes"),
    "the drive itself": (lambda seq, tmp: seq, "'calib.txt' (and 3 more), which no run writes"),
}  # fmt: skip


@pytest.mark.kitti
@pytest.mark.parametrize("case", list(OUT_CASES))
def test_a_bad_out_is_refused_before_the_first_frame(case, kitti_odometry_seq, tmp_path, monkeypatch):
    """Old code ran the whole VO pass first, then failed on OUT (FileExistsError, PermissionError
    tracebacks), wrote the results among the images, or wrote them into any folder at all."""
    import stereovo.pipeline as pipeline

    def no_vo(*args, **kwargs):
        raise AssertionError("the VO pass ran before OUT was checked")

    monkeypatch.setattr(pipeline, "run", no_vo)
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    make, words = OUT_CASES[case]
    out = make(seq, tmp_path)
    before = sorted(p.name for p in seq.rglob("*"))
    r = runner.invoke(app, ["run", str(seq), "--out", str(out), "--no-progress"])
    assert r.exit_code == 2, (r.output, r.exception)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --out {out}") and words in lines[0], r.stderr
    assert sorted(p.name for p in seq.rglob("*")) == before


@pytest.mark.kitti
def test_eval_refuses_an_out_that_holds_the_poses_it_scores(kitti_odometry_seq, kitti, tmp_path):
    """``eval runs/x/poses_vo.txt --out runs/x`` would replace the run being scored."""
    run_dir = tmp_path / "x"
    run_dir.mkdir()
    poses = run_dir / "poses_vo.txt"
    shutil.copy(kitti / "anchors" / "libviso2" / "odometry_00.txt", poses)
    r = runner.invoke(app, ["eval", str(poses), "--reference", str(kitti_odometry_seq), "--out", str(run_dir)])
    assert r.exit_code == 2 and "holds the input" in r.stderr and str(poses) in r.stderr, r.output
    assert sorted(p.name for p in run_dir.iterdir()) == ["poses_vo.txt"]


# -- drives without ground truth ---------------------------------------------------------------------

REFERENCE_METRICS = METRIC_KEYS - {"frames", "frames_per_second"}


@pytest.mark.kitti
def test_run_on_a_drive_without_ground_truth_writes_poses_and_says_there_is_no_reference(kitti_odometry_seq, tmp_path):
    """KITTI odometry 11-21 and a user's own drives have no poses/XX.txt. Old code refused them ("no
    reference (OXTS or poses file) to evaluate against"). The VO and VO+NHC poses do not depend on the
    reference: they are those of the same frames run with the poses file, to the files' precision."""
    with_poses = _copy_odometry(kitti_odometry_seq, tmp_path / "with", frames=20)
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "without", frames=20)
    shutil.rmtree(seq.parents[1] / "poses")
    out = tmp_path / "out"
    r = invoke("run", seq, "--out", out, "--frames", 15, "--initial-speed", 8.3, "--no-progress")
    assert r.exit_code == 0, r.output
    assert "no reference" in r.output and "not computed" in r.output and "estimated horizontal path" in r.output
    names = {p.name for p in out.iterdir()}
    assert names == {"metrics.json", "motions.npz", "trajectories.png", "poses_vo.txt", "poses_vo_nhc.txt", "poses_vo.tum",
                     "poses_vo_nhc.tum"}  # fmt: skip
    data = json.loads((out / "metrics.json").read_text())
    assert data["meta"]["reference_source"] is None and "no reference" in data["meta"]["reference"]
    assert "8.3 m/s" in data["meta"]["initial_velocity"]
    for est in ("vo", "vo_nhc"):
        m = data[est]
        assert set(m) == METRIC_KEYS and m["frames"] == 15 and m["frames_per_second"] > 0
        assert all(m[k] is None for k in REFERENCE_METRICS), {k: m[k] for k in REFERENCE_METRICS}
        assert 8 < data["meta"]["path_length_m"][est] < 14
        tum = np.loadtxt(out / f"poses_{est}.tum")
        assert tum.shape == (15, 8) and np.all(np.isfinite(tum))
    assert len(load_motions_npz(out)) == 15

    r = invoke("run", with_poses, "--out", tmp_path / "ref", "--frames", 15, "--no-progress")
    assert r.exit_code == 0, r.output
    for est in ("vo", "vo_nhc"):
        ours, theirs = (np.loadtxt(d / f"poses_{est}.txt") for d in (out, tmp_path / "ref"))
        assert ours.shape == (15, 12) and np.allclose(ours, theirs, atol=1e-5), est


def load_motions_npz(out: Path):
    from stereovo.io import load_motions

    return load_motions(out / "motions.npz")


def test_initial_speed_sets_the_start_of_a_drive_without_reference():
    """Forward along camera z, no turn; old code had no way to give it (always zero)."""
    from stereovo.pipeline import start_state

    ds = type("NoRef", (), {"reference": None, "__len__": lambda self: 4})()
    ref, v0, w0 = start_state(ds, 7.5)
    assert np.allclose(v0, [0.0, 0.0, 7.5]) and np.allclose(w0, 0.0) and len(ref) == 4
    assert np.allclose(start_state(ds)[1], 0.0)


@pytest.mark.kitti
def test_a_speed_that_is_no_number_is_refused_before_the_vo(kitti_odometry_seq, tmp_path, monkeypatch):
    import stereovo.pipeline as pipeline

    monkeypatch.setattr(pipeline, "run", lambda *a, **k: pytest.fail("the VO pass ran"))
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=3)
    r = runner.invoke(app, ["run", str(seq), "--out", str(tmp_path / "out"), "--initial-speed", "nan", "--no-progress"])
    assert r.exit_code == 2 and "--initial-speed nan" in r.stderr, r.output


def test_a_cached_drive_of_another_mujoco_is_left_aside_not_refused(tmp_path, monkeypatch):
    """Old code: the suite's cache key held the simulator's version but not MuJoCo's, so a cache
    written under MuJoCo 4.0.1 made every scenario test fail with 'was written with simulator = ...'
    once 4.1.0 was installed. The cache's drive for the new MuJoCo must be another folder, and the
    old folder must be left as it was. Nothing is rendered: only the keys are compared."""
    pytest.importorskip("sim.gl", reason="the simulator needs MuJoCo")
    import sim.drive
    from stereovo import simulated

    monkeypatch.setenv("STEREOVO_CACHE", str(tmp_path))
    scenario = SCENARIOS / "turn_90.toml"
    old_key = simulated.drive_key(scenario)
    monkeypatch.setattr(sim.drive.mujoco, "__version__", sim.drive.mujoco.__version__ + ".post1")
    new_key = simulated.drive_key(scenario)
    assert new_key != old_key
    assert simulated.drive_key(scenario) == new_key  # a key, not a draw


def test_a_cached_drive_is_simulated_under_a_lock_others_wait_on(tmp_path, monkeypatch):
    """Two processes sharing the cache (the suite's xdist workers, two benchmarks) must not render
    into one drive folder at once: while one simulates, the drive's lock is held, so another's
    ``flock`` on it would wait (here: fails at once with LOCK_NB), and it is free again after."""
    pytest.importorskip("sim.gl", reason="the simulator needs MuJoCo")
    import fcntl

    import sim
    from stereovo import simulated

    monkeypatch.setenv("STEREOVO_CACHE", str(tmp_path))
    scenario = SCENARIOS / "turn_90.toml"
    out = tmp_path / "drives" / f"turn_90-{simulated.drive_key(scenario)}"
    lock = out.parent / f"{out.name}.lock"

    def try_lock():
        with open(lock, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False
            fcntl.flock(f, fcntl.LOCK_UN)
            return True

    seen = []

    def fake_simulate(scenario_path, root, **kw):
        assert Path(root) == out
        seen.append(try_lock())
        return Path(root)

    monkeypatch.setattr(sim, "simulate", fake_simulate)
    assert simulated.simulated_drive(scenario) == out
    assert seen == [False], "the drive was simulated without its lock held"
    assert try_lock(), "the lock outlived the simulation"


@pytest.mark.parametrize("style", [None, "kitti"])
def test_bench_sim_renders_each_route_with_the_profile_and_size_asked_for(tmp_path, monkeypatch, style):
    """--realism / --size / --world-style reach the simulator, and such drives go to folders of their own."""
    import stereovo.simulated

    seen = []

    def fake(scenario, root, kitti_root=None, progress=False, realism=None, size=None, world_style=None):
        seen.append((scenario.stem, Path(root).name, realism, size, world_style))
        raise FileNotFoundError("not simulated in this test")

    monkeypatch.setattr(stereovo.simulated, "simulated_drive", fake)
    extra = ["--world-style", style] if style else []
    r = invoke("bench", "--sim", "--realism", "kitti", "--size", "1242x375", "--only", "residential_2", *extra,
               "--drives-dir", tmp_path / "drives", "--out", tmp_path / "out")  # fmt: skip
    assert r.exit_code == 2 and "no simulated route could be run" in r.output, r.output
    folder = "residential_2-kitti-1242x375" + ("-kitti-streets" if style else "")
    assert seen == [("residential_2", folder, "kitti", (1242, 375), style)]


@pytest.mark.kitti
def test_calibrate_writes_the_scale_that_takes_the_yaw_bias_out(kitti_raw_drive, tmp_path):
    """On raw 0005 VO's yaw rate runs left of the OXTS gyros by several standard errors; run with the
    scale that calibrate writes, its bias is within 1.5 of its standard error of zero."""
    from stereovo.config import Config
    from stereovo.datasets import open_dataset
    from stereovo.pipeline import run_vo
    from stereovo.right_scale import yaw_rate_bias

    out = tmp_path / "rig.toml"
    r = invoke("calibrate", kitti_raw_drive, "--out", out, "--no-progress")
    assert r.exit_code == 0, r.output
    cfg = Config.from_toml(out)
    ds = open_dataset(kitti_raw_drive).use_reference("rates")
    biases = {}
    for name, c in (("default", Config()), ("calibrated", cfg)):
        biases[name] = yaw_rate_bias(ds, run_vo(ds, c, progress=False)[0])
    assert abs(biases["default"][0]) > 3 * biases["default"][1], biases
    assert abs(biases["calibrated"][0]) < 1.5 * biases["calibrated"][1], (cfg.motion.right_column_scale, biases)


def test_calibrate_refuses_what_it_cannot_use_before_running(kitti_odometry_seq, tmp_path):
    r = invoke("calibrate", kitti_odometry_seq, "--no-progress")  # the gyros' reference: a raw drive's OXTS
    assert r.exit_code == 2 and "OXTS" in r.output
    r = invoke("calibrate", kitti_odometry_seq, "--out", tmp_path, "--no-progress")
    assert r.exit_code == 2 and "a folder" in r.output


@pytest.mark.kitti
def test_calibrate_writes_nothing_where_the_drive_cannot_tell_the_scale(kitti_odometry_seq, tmp_path):
    """40 frames of sequence 00 against its poses: the bias known to about 1 mrad/s, too loosely to place
    the zero; a clear error, and no file."""
    out = tmp_path / "rig.toml"
    r = invoke("calibrate", kitti_odometry_seq, "--reference-from", "poses", "--frames", 40, "--out", out, "--no-progress")
    assert r.exit_code == 2 and "does not tell the scale" in r.output, r.output
    assert not out.exists()


@pytest.mark.kitti
def test_run_keeps_the_recorded_stamps_when_told_and_refuses_an_unknown_clock(kitti_odometry_seq, tmp_path):
    seq = _copy_odometry(kitti_odometry_seq, tmp_path / "kitti", frames=12)
    r = invoke("run", seq, "--out", tmp_path / "rec", "--no-progress", "--clock", "recorded")
    assert r.exit_code == 0, r.output
    clock = json.loads((tmp_path / "rec" / "metrics.json").read_text())["meta"]["frame_clock"]
    assert clock["clock"] == "recorded" and clock["offset_max_ms"] == 0.0 and "frame clock:" not in r.output
    r = invoke("run", seq, "--out", tmp_path / "gps", "--no-progress", "--clock", "gps")
    assert r.exit_code == 2 and "unknown clock 'gps'" in r.output and not (tmp_path / "gps").exists()
