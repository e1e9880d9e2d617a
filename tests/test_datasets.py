"""The KITTI readers on the real extracts, and every bad input with the message it must give.

Bad drives are built in tmp_path from copies of a few frames of the extracts (copies, not links,
so that nothing written here can reach the shared data).
"""

from __future__ import annotations

import re
import shutil
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

import stereovo.datasets.base as base
from stereovo.datasets import KittiOdometry, KittiRaw, open_dataset
from stereovo.errors import CalibrationError, DatasetError, ImageError

pytestmark = pytest.mark.kitti
N = 5  # frames in the small copies


# --- small copies of the extracts ------------------------------------------------------------------


def make_raw(tmp_path: Path, src: Path, n: int = N) -> Path:
    """``tmp/<date>/<drive>`` with the calibration and the first n frames of the raw extract."""
    date = tmp_path / src.parent.name
    drive = date / src.name
    for f in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        date.mkdir(parents=True, exist_ok=True)
        shutil.copy(src.parent / f, date / f)
    for cam in ("image_00", "image_01"):
        (drive / cam / "data").mkdir(parents=True)
        for i in range(n):
            shutil.copy(src / cam / "data" / f"{i:010d}.png", drive / cam / "data")
        lines = (src / cam / "timestamps.txt").read_text().splitlines()[:n]
        (drive / cam / "timestamps.txt").write_text("\n".join(lines) + "\n")
    (drive / "oxts" / "data").mkdir(parents=True)
    for i in range(n):
        shutil.copy(src / "oxts" / "data" / f"{i:010d}.txt", drive / "oxts" / "data")
    return drive


def make_odometry(tmp_path: Path, src: Path, n: int = N) -> Path:
    """``tmp/sequences/00`` and ``tmp/poses/00.txt`` with the first n frames of the odometry extract."""
    seq = tmp_path / "sequences" / src.name
    for cam in ("image_0", "image_1"):
        (seq / cam).mkdir(parents=True)
        for i in range(n):
            shutil.copy(src / cam / f"{i:06d}.png", seq / cam)
    shutil.copy(src / "calib.txt", seq / "calib.txt")
    (seq / "times.txt").write_text("\n".join((src / "times.txt").read_text().splitlines()[:n]) + "\n")
    (tmp_path / "poses").mkdir()
    poses = (src.parent.parent / "poses" / f"{src.name}.txt").read_text().splitlines()[:n]
    (tmp_path / "poses" / f"{src.name}.txt").write_text("\n".join(poses) + "\n")
    return seq


def edit_line(path: Path, key: str, new_line: str | None) -> None:
    """Replace (or with None drop) the line of ``key:`` in a calibration file."""
    lines = [ln for ln in path.read_text().splitlines()]
    out = [new_line if ln.startswith(key + ":") else ln for ln in lines]
    path.write_text("\n".join(ln for ln in out if ln is not None) + "\n")


@pytest.fixture
def raw(tmp_path, kitti_raw_drive) -> Path:
    return make_raw(tmp_path, kitti_raw_drive)


@pytest.fixture
def odo(tmp_path, kitti_odometry_seq) -> Path:
    return make_odometry(tmp_path, kitti_odometry_seq)


# --- the real extracts -----------------------------------------------------------------------------


def test_raw_extract(kitti_raw_drive):
    ds = KittiRaw(kitti_raw_drive)
    assert len(ds) == 154 and len(ds.timestamps) == 154 and len(ds.reference) == 154
    assert ds.rig.fx == pytest.approx(721.5377) and ds.rig.fy == pytest.approx(721.5377)
    assert ds.rig.baseline == pytest.approx(0.537, abs=1e-3)
    assert (ds.rig.width, ds.rig.height) == (1242, 375)
    dt = np.diff(ds.timestamps)
    assert ds.timestamps[0] == 0.0 and np.all((dt > 0.09) & (dt < 0.12))
    f = ds[10]
    assert f.index == 10 and f.t == pytest.approx(ds.timestamps[10])
    assert f.left.shape == (375, 1242) and f.left.dtype == np.uint8 and f.right.shape == (375, 1242)
    assert f.left_path.name == "0000000010.png" and f.right_path.parent.parent.name == "image_01"
    assert not np.array_equal(f.left, f.right)


def test_odometry_extract(kitti_odometry_seq):
    ds = KittiOdometry(kitti_odometry_seq)
    assert len(ds) == 100 and len(ds.reference) == 100
    assert ds.rig.fx == pytest.approx(718.856) and ds.rig.u0 == pytest.approx(607.1928)
    assert ds.rig.baseline == pytest.approx(0.5372, abs=1e-4)
    assert (ds.rig.width, ds.rig.height) == (1241, 376)
    dt = np.diff(ds.timestamps)
    assert np.all((dt > 0.09) & (dt < 0.12))
    assert ds[0].left.shape == (376, 1241)
    # the reference is the ground-truth file, turned so that the car starts heading north
    gt = np.loadtxt(kitti_odometry_seq.parent.parent / "poses" / "00.txt")[:, [3, 7, 11]]
    p = ds.reference.T_enu_cam0[:, :3, 3]
    assert p[:, 0] == pytest.approx(gt[:, 0]) and p[:, 1] == pytest.approx(gt[:, 2])  # east = x, north = z
    assert p[:, 2] == pytest.approx(-gt[:, 1])  # up = -y


def test_layout_detection(kitti, kitti_raw_drive, kitti_odometry_seq, tmp_path):
    assert isinstance(open_dataset(kitti_raw_drive), KittiRaw)
    date = tmp_path / kitti_raw_drive.parent.name  # a date folder with one drive (links into the extract)
    date.mkdir()
    for f in kitti_raw_drive.parent.glob("calib_*.txt"):
        (date / f.name).symlink_to(f)
    (date / kitti_raw_drive.name).symlink_to(kitti_raw_drive, target_is_directory=True)
    assert isinstance(open_dataset(date), KittiRaw)
    (date / "2011_09_26_drive_9999_sync").symlink_to(kitti_raw_drive, target_is_directory=True)
    with pytest.raises(DatasetError, match="holds 2 drives, name one"):
        open_dataset(date)
    assert isinstance(open_dataset(kitti_odometry_seq), KittiOdometry)
    assert isinstance(open_dataset(kitti / "odometry"), KittiOdometry)  # a root with one sequence
    assert isinstance(open_dataset(kitti_raw_drive, kind="kitti_raw"), KittiRaw)


def test_frames_are_streamed_lazily(kitti_raw_drive, monkeypatch):
    reads: list[str] = []
    real_imread = cv2.imread

    def counting_imread(path, *args):
        reads.append(Path(path).name)
        return real_imread(path, *args)

    monkeypatch.setattr(base.cv2, "imread", counting_imread)
    ds = KittiRaw(kitti_raw_drive)
    assert reads == []  # opening reads no image
    it = iter(ds)
    assert isinstance(it, types.GeneratorType)
    frames = [next(it) for _ in range(3)]
    assert reads == [f"{i:010d}.png" for i in range(3) for _ in (0, 1)]  # left and right, one frame at a time
    assert [f.index for f in frames] == [0, 1, 2]
    # nothing image-sized is held by the dataset
    assert not any(isinstance(v, np.ndarray) and v.ndim == 2 and v.size > 1e5 for v in vars(ds).values())


def test_limit_restricts_frames_and_reference(kitti_raw_drive):
    ds = KittiRaw(kitti_raw_drive).limit(100, 20)
    assert len(ds) == 20 and ds.timestamps[0] == 0.0 and ds[0].left_path.name == "0000000100.png"
    assert len(ds.reference) == 20 and ds.reference.T_enu_cam0[0, :3, 3] == pytest.approx(np.zeros(3), abs=1e-6)
    assert ds.oxts.shape == (20, 30) and ds.oxts[0] == pytest.approx(KittiRaw(kitti_raw_drive).oxts[100])


def test_small_copies_read(raw, odo):
    assert len(KittiRaw(raw)) == N and len(KittiOdometry(odo)) == N


# --- bad input: images ---------------------------------------------------------------------------------


def test_missing_image_names_file_and_frame(raw):
    ds = KittiRaw(raw)
    missing = raw / "image_00" / "data" / "0000000003.png"
    missing.unlink()
    with pytest.raises(ImageError, match=rf"frame 3: image {re.escape(str(missing))}: file not found"):
        list(ds)


def test_right_image_missing_names_the_file(raw):
    (raw / "image_01" / "data" / "0000000002.png").unlink()
    with pytest.raises(DatasetError) as exc:
        KittiRaw(raw)
    msg = str(exc.value)
    assert "left/right image counts differ (5 in" in msg and "4 in" in msg
    assert str(raw / "image_01" / "data" / "0000000002.png") in msg


def test_left_image_missing_names_the_file(odo):
    (odo / "image_0" / "000004.png").unlink()
    with pytest.raises(DatasetError, match="missing from the left camera") as exc:
        KittiOdometry(odo)
    assert str(odo / "image_0" / "000004.png") in str(exc.value)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_png_names_file_and_frame(raw, damage):
    ds = KittiRaw(raw)
    bad = raw / "image_01" / "data" / "0000000001.png"
    data = bad.read_bytes()
    bad.write_bytes(b"this is not a PNG" if damage == "garbage" else data[: len(data) // 2])
    ds[0]  # the frames before are fine
    with pytest.raises(ImageError, match=rf"frame 1: image {re.escape(str(bad))}: cannot be decoded"):
        ds[1]


def test_image_of_the_wrong_size_is_named(raw):
    bad = raw / "image_00" / "data" / "0000000004.png"
    cv2.imwrite(str(bad), np.zeros((50, 100), np.uint8))
    with pytest.raises(ImageError, match=r"frame 4: .*0000000004.png: size 100x50 differs from the calibration's 1242x375"):
        KittiRaw(raw)[4]


def test_16_bit_png_is_refused_naming_file_and_bit_depth(raw):
    """12-bit data in a 16-bit PNG: OpenCV kept its top 8 bits, so the old loader gave a near-black
    frame (grey levels 0-15, mean 5 instead of 89 on KITTI 00 frame 0) that only showed as
    "0 usable stereo tracks"."""
    bad = raw / "image_00" / "data" / "0000000002.png"
    img = cv2.imread(str(bad), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(bad), img.astype(np.uint16) * 16)  # 12-bit values, largest 4080
    ds = KittiRaw(raw)
    with pytest.raises(ImageError, match=rf"frame 2: image {re.escape(str(bad))}: is a 16-bit image \(largest value \d+, i.e. 12-bit data\)"):
        ds[2]
    ds[3]  # 8-bit images are read as before


def test_16_bit_first_image_stops_the_odometry_reader(odo):
    bad = odo / "image_0" / "000000.png"
    cv2.imwrite(str(bad), np.full((376, 1241), 1000, np.uint16))
    with pytest.raises(ImageError, match=r"000000.png: is a 16-bit image \(largest value 1000, i.e. 10-bit data\)"):
        KittiOdometry(odo)


# --- bad input: calibration ----------------------------------------------------------------------------


def test_calibration_value_that_does_not_parse(raw):
    calib = raw.parent / "calib_cam_to_cam.txt"
    edit_line(calib, "P_rect_00", "P_rect_00: 7.215377e+02 0.0 6.095593e+02 x.0 0 7.215377e+02 1.728540e+02 0 0 0 1 0")
    with pytest.raises(CalibrationError) as exc:
        KittiRaw(raw)
    msg = str(exc.value)
    assert str(calib) in msg and "'P_rect_00'" in msg and "x.0" in msg


def test_calibration_key_missing(raw):
    calib = raw.parent / "calib_cam_to_cam.txt"
    edit_line(calib, "S_rect_00", None)
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(calib))}: key 'S_rect_00' missing"):
        KittiRaw(raw)


def test_calibration_wrong_count(raw):
    calib = raw.parent / "calib_velo_to_cam.txt"
    edit_line(calib, "T", "T: -4.069766e-03 -7.631618e-02")
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(calib))}: key 'T' has 2 numbers, expected 3"):
        KittiRaw(raw)


def test_calibration_file_missing_is_named(raw):
    (raw.parent / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(raw.parent / 'calib_cam_to_cam.txt'))}: file not found"):
        open_dataset(raw)


def _nan_at(path: Path, key: str, position: int) -> None:
    """Put nan in place of the number at ``position`` of ``key:`` in a calibration file."""
    line = next(ln for ln in path.read_text().splitlines() if ln.startswith(key + ":"))
    values = line.split(":", 1)[1].split()
    values[position] = "nan"
    edit_line(path, key, f"{key}: " + " ".join(values))


@pytest.mark.parametrize(
    "file, key, position",
    [("calib_cam_to_cam.txt", "R_rect_00", 4), ("calib_imu_to_velo.txt", "R", 0), ("calib_imu_to_velo.txt", "T", 1),
     ("calib_cam_to_cam.txt", "P_rect_01", 3)],
)  # fmt: skip
def test_non_finite_raw_calibration_is_named_when_read(raw, file, key, position):
    """NaN in R_rect_00 or calib_imu_to_velo.txt: old code passed the det check (abs(nan - 1) > 1e-3 is
    False) and ended in LinAlgError "SVD did not converge"; NaN in P_rect_01 gave "baseline nan m"."""
    path = raw.parent / file
    _nan_at(path, key, position)
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(path))}: key '{key}' holds a non-finite number"):
        KittiRaw(raw)


def test_nan_baseline_in_odometry_calibration_is_named_when_read(odo):
    """NaN in P1's fourth number (the baseline): old code opened the sequence with "baseline nan m",
    tracked nothing (99 of 99 epochs flagged) and reported VO 61.8 %, VO+NHC 5.9 % as results."""
    _nan_at(odo / "calib.txt", "P1", 3)
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(odo / 'calib.txt'))}: key 'P1' holds a non-finite number"):
        KittiOdometry(odo)


def test_stereo_rig_refuses_non_finite_projections():
    from stereovo.camera import StereoRig

    P = np.array([[718.856, 0, 607.19, 0], [0, 718.856, 185.2, 0], [0, 0, 1, 0]])
    P1 = P.copy()
    P1[0, 3] = np.nan
    with pytest.raises(CalibrationError, match="non-finite"):
        StereoRig.from_projections(P, P1, (1241, 376), "calib.txt")


def test_odometry_calibration_that_does_not_parse(odo):
    edit_line(odo / "calib.txt", "P1", "P1: 7.188560000000e+02 0.0 six 0 0 0 0 0 0 0 1 0")
    with pytest.raises(CalibrationError, match=rf"{re.escape(str(odo / 'calib.txt'))}: line 2, key 'P1'"):
        KittiOdometry(odo)


def test_odometry_calibration_line_without_key(odo):
    with open(odo / "calib.txt", "a") as fh:
        fh.write("7.1 0 0\n")
    with pytest.raises(CalibrationError, match="line 3 is not 'key: values'"):
        KittiOdometry(odo)


# --- bad input: OXTS --------------------------------------------------------------------------------


def test_oxts_row_count_mismatch(raw):
    (raw / "oxts" / "data" / "0000000004.txt").unlink()
    with pytest.raises(DatasetError, match=rf"OXTS rows do not match the frames: 4 packets in {re.escape(str(raw / 'oxts' / 'data'))} for 5 images"):
        KittiRaw(raw)


def test_oxts_packet_with_missing_fields_names_file_and_frame(raw):
    bad = raw / "oxts" / "data" / "0000000002.txt"
    bad.write_text(" ".join(bad.read_text().split()[:29]) + "\n")
    with pytest.raises(DatasetError, match=rf"OXTS packet {re.escape(str(bad))} \(frame 2\) has 29 fields, expected 30"):
        KittiRaw(raw)


def test_oxts_packet_that_does_not_parse(raw):
    bad = raw / "oxts" / "data" / "0000000001.txt"
    bad.write_text(bad.read_text().replace(" ", " nope ", 1))
    with pytest.raises(DatasetError, match=rf"OXTS packet {re.escape(str(bad))} \(frame 1\) does not parse"):
        KittiRaw(raw)


def test_oxts_names_out_of_step_with_the_images(raw):
    data = raw / "oxts" / "data"
    (data / "0000000002.txt").rename(data / "0000000005.txt")  # same count, a gap at frame 2
    with pytest.raises(DatasetError, match=r"frame 2 is image .*0000000002.png but OXTS packet .*0000000003.txt"):
        KittiRaw(raw)


# --- bad input: timestamps --------------------------------------------------------------------------


def test_blank_timestamps_file(raw):
    ts = raw / "image_00" / "timestamps.txt"
    ts.write_text("\n\n")
    with pytest.raises(DatasetError, match=rf"timestamps file {re.escape(str(ts))} is empty \(5 frames need 5 rows\)"):
        KittiRaw(raw)


def test_truncated_timestamps_file(raw):
    ts = raw / "image_00" / "timestamps.txt"
    lines = ts.read_text().splitlines()
    ts.write_text("\n".join(lines[:3]) + "\n")
    with pytest.raises(DatasetError, match=rf"timestamps file {re.escape(str(ts))} has 3 rows for 5 frames"):
        KittiRaw(raw)


def test_timestamps_file_cut_inside_a_row(raw):
    ts = raw / "image_00" / "timestamps.txt"
    lines = ts.read_text().splitlines()
    ts.write_text("\n".join(lines[:4] + [lines[4][:15]]) + "\n")  # "2011-09-26 13:0"
    with pytest.raises(DatasetError, match=rf"timestamps file {re.escape(str(ts))}: row 4 \('2011-09-26 13:0'\) does not parse"):
        KittiRaw(raw)


def test_timestamps_going_backwards(odo):
    (odo / "times.txt").write_text("0.0\n0.1\n0.3\n0.2\n0.4\n")
    with pytest.raises(DatasetError, match="time does not increase at row 3"):
        KittiOdometry(odo)


def test_blank_odometry_times(odo):
    (odo / "times.txt").write_text("")
    with pytest.raises(DatasetError, match=rf"times file {re.escape(str(odo / 'times.txt'))} is empty"):
        KittiOdometry(odo)


def test_odometry_pose_file_too_short(odo):
    poses = odo.parent.parent / "poses" / "00.txt"
    poses.write_text("\n".join(poses.read_text().splitlines()[:3]) + "\n")
    with pytest.raises(DatasetError, match=rf"pose file {re.escape(str(poses))} has 3 rows for 5 frames"):
        KittiOdometry(odo)


def test_empty_odometry_pose_file(odo):
    poses = odo.parent.parent / "poses" / "00.txt"
    poses.write_text("\n")
    with pytest.raises(DatasetError, match=rf"pose file {re.escape(str(poses))} is empty"):
        KittiOdometry(odo)


def test_odometry_poses_are_matched_to_the_images_by_name(odo):
    """A frame missing from both cameras (and its times.txt row): the reference must skip its pose.
    Old code matched by position, shifting the reference by one frame from the gap on (on the
    100 frames of 00 with frame 50 gone: VO horizontal RMS 1.12 m instead of 1.47 m)."""
    for cam in ("image_0", "image_1"):
        (odo / cam / "000003.png").unlink()
    times = (odo / "times.txt").read_text().splitlines()
    (odo / "times.txt").write_text("\n".join(times[:3] + times[4:]) + "\n")
    ds = KittiOdometry(odo)
    gt = np.loadtxt(odo.parent.parent / "poses" / "00.txt")[:, [3, 7, 11]]
    p = ds.reference.T_enu_cam0[:, :3, 3]
    assert len(ds) == len(ds.reference) == 4
    assert p[:, 0] == pytest.approx(gt[[0, 1, 2, 4], 0]) and p[:, 1] == pytest.approx(gt[[0, 1, 2, 4], 2])
    assert ds.limit(2).reference.T_enu_cam0.shape == (2, 4, 4)


def test_odometry_pose_file_without_the_last_frame_names_it(odo):
    """Frames named past the pose file's end are refused, naming the frame (not a shifted reference)."""
    for cam in ("image_0", "image_1"):
        shutil.move(odo / cam / "000004.png", odo / cam / "000007.png")
    with pytest.raises(DatasetError, match=r"has 5 rows for 5 frames \(the last image, .*000007.png, is frame 7\)"):
        KittiOdometry(odo)


def test_odometry_image_name_that_is_no_frame_number(odo):
    for cam in ("image_0", "image_1"):
        shutil.move(odo / cam / "000004.png", odo / cam / "frame_x.png")
    with pytest.raises(DatasetError, match=r"frame_x.png: the name is not a frame number"):
        KittiOdometry(odo)


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_non_finite_odometry_pose_names_the_row(odo, value):
    """NaN in poses/00.txt: old code read it and ended in a LinAlgError (or NaN metrics)."""
    poses = odo.parent.parent / "poses" / "00.txt"
    rows = poses.read_text().splitlines()
    rows[2] = " ".join([value] + rows[2].split()[1:])
    poses.write_text("\n".join(rows) + "\n")
    with pytest.raises(DatasetError, match=rf"pose file {re.escape(str(poses))}: row 2 holds a non-finite number"):
        KittiOdometry(odo)


def test_non_finite_odometry_time_names_the_row(odo):
    """NaN in times.txt passes "diff <= 0" (old code accepted it and ended with NaN dt downstream)."""
    (odo / "times.txt").write_text("0.0\n0.1\nnan\n0.3\n0.4\n")
    with pytest.raises(DatasetError, match=r"times.txt: row 2 \('nan'\) is not a finite time"):
        KittiOdometry(odo)


# --- bad input: layout ------------------------------------------------------------------------------


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="neither a KITTI raw drive"):
        open_dataset(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "nowhere")


def test_incomplete_simulated_drive_warns_and_stays_readable(kitti_raw_drive, tmp_path):
    """A stopped `stereovo simulate` leaves sim_meta.json with complete = false: a run on it is told."""
    import json

    from stereovo.datasets.kitti_raw import IncompleteDriveWarning

    date = tmp_path / kitti_raw_drive.parent.name
    date.mkdir()
    for f in kitti_raw_drive.parent.glob("calib_*.txt"):
        (date / f.name).symlink_to(f)
    drive = date / kitti_raw_drive.name
    drive.mkdir()
    for sub in ("image_00", "image_01", "oxts"):
        (drive / sub).symlink_to(kitti_raw_drive / sub, target_is_directory=True)
    (drive / "sim_meta.json").write_text(json.dumps({"complete": False, "frames": 154}))
    with pytest.warns(IncompleteDriveWarning, match="incomplete simulated drive"):
        assert len(KittiRaw(drive)) == 154
    (drive / "sim_meta.json").write_text(json.dumps({"complete": True, "frames": 154}))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", IncompleteDriveWarning)
        KittiRaw(drive)


def test_nan_in_an_oxts_pose_field_names_the_packet(kitti_raw_drive, tmp_path):
    from stereovo.errors import DatasetError
    from stereovo.reference import read_oxts_folder

    oxts = tmp_path / "oxts"
    shutil.copytree(kitti_raw_drive / "oxts", oxts)
    f = sorted((oxts / "data").glob("*.txt"))[3]
    fields = f.read_text().split()
    fields[0] = "nan"  # latitude
    f.write_text(" ".join(fields))
    with pytest.raises(DatasetError, match=rf"{f.name}.*frame 3.*lat not a finite number"):
        read_oxts_folder(oxts)
