"""The run report on synthetic trajectories: every file written, readable, and with sane values."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from rich.console import Console
from scipy.spatial.transform import Rotation

from stereovo.config import Config
from stereovo.evaluation import DriveMetrics
from stereovo.geometry import inv_T
from stereovo.io import read_kitti_poses, read_metrics_json
from stereovo.paper_tables import PAPER_RESULTS, paper_key_for, write_bench_report
from stereovo.reference import Reference
from stereovo.report import results_table, write_run_report

METRICS_JSON_KEYS = {
    "east_rms_m", "north_rms_m", "horizontal_rms_m", "east_max_m", "north_max_m", "horizontal_max_m",
    "distance_m", "relative_horizontal_error_pct", "final_horizontal_error_m", "final_horizontal_error_pct",
    "kitti_t_err_pct", "kitti_r_err_deg_per_100m",
    "frames", "frames_per_second",
}  # fmt: skip
RUN_FILES = {
    "metrics.json", "errors.csv", "trajectories.png", "errors.png",
    "poses_reference.txt", "poses_vo.txt", "poses_vo_nhc.txt",
    "poses_reference.tum", "poses_vo.tum", "poses_vo_nhc.tum",
}  # fmt: skip
N = 320  # frames of 1 m: long enough for 100-300 m KITTI segments


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def drive(n: int, step: float = 1.0, yaw_rate: float = 0.0) -> np.ndarray:
    """Camera-0 poses in ENU of a car driving ``step`` m per frame, turning ``yaw_rate`` rad per frame."""
    R_enu_cam_north = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # x east, y down, z north
    T, p = np.empty((n, 4, 4)), np.zeros(3)
    for k in range(n):
        T[k] = pose(Rz(yaw_rate * k) @ R_enu_cam_north, p)
        p = p + step * np.array([-math.sin(yaw_rate * k), math.cos(yaw_rate * k), 0.0])
    return T


def turned(T: np.ndarray, rate: float) -> np.ndarray:
    """The trajectory with a heading error growing by ``rate`` rad per epoch about the start."""
    return np.stack([pose(Rz(rate * k), np.zeros(3)) @ T[k] for k in range(len(T))])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    T_ref = drive(N, step=1.0, yaw_rate=0.006)
    ref = Reference(T_ref, np.array([49.011, 8.4236, 115.0]), source="synthetic")
    est = {"vo": turned(T_ref, 2e-4), "vo_nhc": turned(T_ref, 5e-5)}
    t = np.arange(N) * 0.1 + 0.003 * np.sin(np.arange(N))  # uneven, as KITTI's are
    metrics = write_run_report(out, "synthetic", ref, est, t, {"config": Config()}, {"vo": 25.0, "vo_nhc": 24.0})
    return out, T_ref, est, t, metrics


def test_every_file_is_written(run):
    out = run[0]
    assert {p.name for p in out.iterdir()} == RUN_FILES


def test_metrics_json(run):
    out, T_ref, est, _, metrics = run
    data = json.loads((out / "metrics.json").read_text())
    assert set(data) == {"meta", "vo", "vo_nhc"}
    for name in ("vo", "vo_nhc"):
        m = data[name]
        assert set(m) == METRICS_JSON_KEYS
        assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in m.values())
        assert m["frames"] == N
        assert m["distance_m"] == pytest.approx(N - 1)
        assert m["horizontal_rms_m"] == pytest.approx(math.hypot(m["east_rms_m"], m["north_rms_m"]))
        assert m["relative_horizontal_error_pct"] == pytest.approx(100 * m["horizontal_rms_m"] / m["distance_m"])
        assert m["horizontal_max_m"] >= max(m["east_max_m"], m["north_max_m"])
        assert m["final_horizontal_error_pct"] == pytest.approx(100 * m["final_horizontal_error_m"] / m["distance_m"])
        assert m["final_horizontal_error_m"] <= m["horizontal_max_m"]
        assert m["kitti_t_err_pct"] > 0 and m["kitti_r_err_deg_per_100m"] > 0
    assert data["vo"]["frames_per_second"] == 25.0
    # the estimate turning four times faster is four times worse (to first order)
    ratio = data["vo"]["horizontal_rms_m"] / data["vo_nhc"]["horizontal_rms_m"]
    assert ratio == pytest.approx(4.0, rel=0.02)
    meta = data["meta"]
    assert meta["dataset"] == "synthetic" and meta["frames"] == N and meta["reference_source"] == "synthetic"
    assert meta["config"]["nhc"]["yaw_rate_threshold"] == Config().nhc.yaw_rate_threshold
    back, _ = read_metrics_json(out / "metrics.json")
    assert back == metrics


def test_kitti_pose_files(run):
    out, T_ref, est, _, _ = run
    ref_file = read_kitti_poses(out / "poses_reference.txt")
    assert ref_file.shape == (N, 4, 4)
    assert ref_file[0] == pytest.approx(np.eye(4), abs=1e-9)  # KITTI: the frame of the first camera pose
    vo = read_kitti_poses(out / "poses_vo.txt")
    assert vo == pytest.approx(inv_T(T_ref[0]) @ est["vo"], abs=1e-6)
    # the relative poses, which the KITTI metric uses, are those of the ENU estimate
    assert inv_T(vo[5]) @ vo[200] == pytest.approx(inv_T(est["vo"][5]) @ est["vo"][200], abs=1e-6)


def test_tum_pose_files(run):
    out, T_ref, est, t, _ = run
    for name, T in (("reference", T_ref), ("vo_nhc", est["vo_nhc"])):
        text = (out / f"poses_{name}.tum").read_text().splitlines()
        assert text[0].startswith("#")
        rows = np.loadtxt(out / f"poses_{name}.tum")  # what evo reads: t x y z qx qy qz qw
        assert rows.shape == (N, 8)
        assert rows[:, 0] == pytest.approx(t, abs=1e-6)
        assert rows[:, 1:4] == pytest.approx(T[:, :3, 3], abs=1e-6)
        assert np.linalg.norm(rows[:, 4:], axis=1) == pytest.approx(np.ones(N), abs=1e-8)
        R = Rotation.from_quat(rows[:, 4:], scalar_first=False).as_matrix()
        assert R == pytest.approx(T[:, :3, :3], abs=1e-7)


def test_errors_csv(run):
    out, T_ref, est, t, _ = run
    lines = (out / "errors.csv").read_text().splitlines()
    assert lines[0].split(",") == [
        "epoch", "t",
        "vo_east_m", "vo_north_m", "vo_horizontal_m",
        "vo_nhc_east_m", "vo_nhc_north_m", "vo_nhc_horizontal_m",
    ]  # fmt: skip
    data = np.loadtxt(out / "errors.csv", delimiter=",", skiprows=1)
    assert data.shape == (N, 8)
    assert data[:, 0].tolist() == list(range(N)) and data[:, 1] == pytest.approx(t, abs=1e-6)
    d = est["vo"][:, :2, 3] - T_ref[:, :2, 3]
    assert data[:, 2] == pytest.approx(d[:, 0], abs=1e-4) and data[:, 3] == pytest.approx(d[:, 1], abs=1e-4)
    assert data[:, 4] == pytest.approx(np.hypot(d[:, 0], d[:, 1]), abs=1e-4)


@pytest.mark.parametrize("name", ["trajectories.png", "errors.png"])
def test_figures_are_real_images(run, name):
    img = cv2.imread(str(run[0] / name), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 400 and img.shape[1] > 600
    # the paper's colours are drawn: green (VO) and blue (VO+NHC) pixels, and red for the reference
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert np.count_nonzero((g > 120) & (g > r + 40) & (g > b + 40)) > 200
    assert np.count_nonzero((b > 120) & (b > r + 40)) > 200
    if name == "trajectories.png":
        assert np.count_nonzero((r > 150) & (r > g + 60) & (r > b + 60)) > 200


def test_results_table_lists_every_metric(run):
    console = Console(record=True, width=120)
    console.print(results_table(run[4], "synthetic"))
    text = console.export_text()
    for label in ("Horizontal RMS (m)", "Relative horizontal error (%)", "KITTI t_err (%)", "Frames per second"):
        assert label in text
    assert "Stereo VO with NHC" in text and f"{run[4]['vo'].horizontal_rms_m:.2f}" in text


def test_short_drive_has_null_kitti_metric(tmp_path):
    T_ref = drive(60)
    m = write_run_report(tmp_path, "short", T_ref, {"vo": turned(T_ref, 1e-4)})
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["vo"]["kitti_t_err_pct"] is None and m["vo"].kitti_r_err_deg_per_100m is None
    assert data["vo"]["frames_per_second"] is None


def test_mismatched_timestamps_are_refused(tmp_path):
    T_ref = drive(10)
    with pytest.raises(ValueError, match="9 timestamps for 10 reference poses"):
        write_run_report(tmp_path, "x", T_ref, {"vo": T_ref}, np.arange(9) * 0.1)


# --- the paper's numbers and the bench report -----------------------------------------------------------


def test_paper_numbers_are_self_consistent():
    """Catches a typo in the transcription: the paper's horizontal RMS is the root-sum-square of
    east and north (to its rounding), and Table 4 is horizontal RMS over distance."""
    assert set(PAPER_RESULTS) == {"2011_09_30_drive_0018", "2011_09_30_drive_0028", "2011_10_03_drive_0034"}
    for paper in PAPER_RESULTS.values():
        for est in ("vo", "vo_nhc"):
            p = paper[est]
            assert math.hypot(p["east_rms_m"], p["north_rms_m"]) == pytest.approx(p["horizontal_rms_m"], abs=0.011)
            assert p["horizontal_max_m"] >= max(p["east_max_m"], p["north_max_m"]) - 0.005
            rel = 100 * p["horizontal_rms_m"] / paper["distance_m"]
            assert rel == pytest.approx(p["relative_horizontal_error_pct"], abs=0.005)


def test_paper_key_for():
    assert paper_key_for("2011_09_30_drive_0028") == "2011_09_30_drive_0028"
    assert paper_key_for("2011_09_30_drive_0028_sync") == "2011_09_30_drive_0028"
    assert paper_key_for("replay_2011_10_03_drive_0034") == "2011_10_03_drive_0034"
    assert paper_key_for("residential_1") == "2011_09_30_drive_0018"
    assert paper_key_for("straight_200m") is None


def test_bench_report(tmp_path, run):
    metrics = run[4]
    paths = write_bench_report(
        tmp_path,
        {"2011_09_30_drive_0018": metrics, "straight_200m": metrics},
        "KITTI benchmark",
        missing=["2011_10_03_drive_0034"],
    )
    md = paths["markdown"].read_text()
    assert md.startswith("# KITTI benchmark")
    assert "## 2011_09_30_drive_0018 (paper dataset 1, Table 1)" in md
    ours = f"{metrics['vo'].horizontal_rms_m:.2f}"
    assert f"| Horizontal RMS (m) | {ours} | 10.32 | " in md  # ours beside the paper's
    assert "| 2011_09_30_drive_0018 | 319 | 2205 |" in md and "| 0.47 |" in md  # Table 4
    assert "Not run (data not present): 2011_10_03_drive_0034." in md
    assert "## straight_200m" in md and "n/a" in md
    summary = json.loads(paths["json"].read_text())
    d = summary["drives"]["2011_09_30_drive_0018"]
    assert d["paper_drive"] == "2011_09_30_drive_0018" and d["paper"]["vo_nhc"]["horizontal_rms_m"] == 4.92
    assert DriveMetrics.from_dict(d["ours"]["vo"]) == metrics["vo"]
    assert summary["drives"]["straight_200m"]["paper"] is None


def test_an_unreadable_metrics_json_is_one_error_naming_the_file(tmp_path):
    from stereovo.errors import StereoVOError

    for text in (None, "{not json", '{"vo": {"east_rms_m": 1}}'):
        p = tmp_path / "metrics.json"
        if text is None:
            p.unlink(missing_ok=True)
        else:
            p.write_text(text)
        with pytest.raises(StereoVOError, match="metrics.json"):
            read_metrics_json(p)
