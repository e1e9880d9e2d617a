"""The stereo tracker on images with known shifts: KLT accuracy, the stereo checks, the circular
check, bucketing; and the odometry's handling of blank frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereovo.camera import StereoRig
from stereovo.config import Config, TrackingConfig
from stereovo.odometry import StereoOdometry
from stereovo.tracking import StereoTracker
from stereovo.types import MotionStatus, StereoFrame

H, W = 376, 1241


def texture(seed: int, shape=(H + 80, W + 160)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.normal(128, 50, (shape[0] // 4, shape[1] // 4))
    img = cv2.resize(img, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return np.clip(cv2.GaussianBlur(img, (0, 0), 1.2), 0, 255).astype(np.uint8)


def shifted(base: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """A W x H window of ``base``, moved by (dx, dy) px (sub-pixel, bilinear): a point at u shows at u - dx."""
    M = np.float32([[1, 0, dx + 80], [0, 1, dy + 40]])
    return cv2.warpAffine(base, M, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def test_shifts_are_recovered_subpixel():
    base = texture(0)
    tr = StereoTracker()
    disparity = 12.0
    tr.process(shifted(base, 0, 0), shifted(base, disparity, 0))
    n0 = len(tr.features)
    assert n0 > 300
    # new stereo matches are checked by the next frame's circular check; nearly all are right already
    assert np.mean(np.abs(tr.features.left[:, 0] - tr.features.right[:, 0] - disparity) < 0.1) > 0.98
    tracks = tr.process(shifted(base, 3.3, -1.7), shifted(base, 3.3 + disparity, -1.7))
    assert len(tracks) > 0.9 * n0
    err = np.linalg.norm(tracks.cur_left - tracks.prev_left - [-3.3, 1.7], axis=1)
    assert np.median(err) < 0.02 and np.quantile(err, 0.99) < 0.1
    d_err = np.abs(tracks.cur_left[:, 0] - tracks.cur_right[:, 0] - disparity)
    assert np.median(d_err) < 0.02 and np.quantile(d_err, 0.99) < 0.1


def test_circular_check_rejects_a_wrong_previous_match():
    base = texture(1)
    tr = StereoTracker()
    tr.process(shifted(base, 0, 0), shifted(base, 10, 0))
    corrupted = tr.features.ids[::5]
    tr.features.right[::5, 0] += 3.0  # these stored right matches are now 3 px off
    tracks = tr.process(shifted(base, 2, 0), shifted(base, 12, 0))
    assert len(tracks) > 0.6 * len(tr.features)
    assert not np.isin(corrupted, tracks.ids).any()


def test_stereo_check_rejects_row_differences_and_negative_disparity():
    base = texture(2)
    tr = StereoTracker(TrackingConfig(max_row_difference=1.5))
    tr.process(shifted(base, 0, 0), shifted(base, 10, 3.0))  # right image 3 px off the epipolar row
    assert len(tr.features) == 0
    tr.reset()
    tr.process(shifted(base, 0, 0), shifted(base, -6, 0))  # right camera "left" of the left one
    assert len(tr.features) == 0


def test_bucketing_caps_features_per_cell_and_spreads_them():
    cfg = TrackingConfig(grid_cols=12, grid_rows=4, max_per_cell=15, max_features=2000)
    tr = StereoTracker(cfg)
    tr.process(shifted(texture(3), 0, 0), shifted(texture(3), 8, 0))
    pts = tr.features.left
    col = np.clip((pts[:, 0] * cfg.grid_cols / W).astype(int), 0, cfg.grid_cols - 1)
    row = np.clip((pts[:, 1] * cfg.grid_rows / H).astype(int), 0, cfg.grid_rows - 1)
    counts = np.bincount(row * cfg.grid_cols + col, minlength=cfg.grid_cols * cfg.grid_rows)
    assert counts.max() <= cfg.max_per_cell
    assert (counts > 0).mean() > 0.9


def test_features_are_replenished_where_they_were_lost():
    base = texture(4)
    tr = StereoTracker(TrackingConfig(max_per_cell=10))
    tr.process(shifted(base, 0, 0), shifted(base, 8, 0))
    n0 = len(tr.features)
    # a large shift pushes a band of features out of the image; new ones fill the band
    tr.process(shifted(base, 60, 0), shifted(base, 68, 0))
    assert len(tr.features) >= 0.95 * n0
    assert tr.features.age.min() == 0 and tr.features.age.max() == 1


def test_blank_frame_is_flagged_with_its_file_and_the_next_frame_bridges_the_gap(tmp_path):
    rig = StereoRig(718.856, 718.856, 607.19, 185.22, 0.5372, W, H)
    vo = StereoOdometry(rig)
    base = texture(5)
    first = StereoFrame(0, 0.0, shifted(base, 0, 0), shifted(base, 20, 0))
    assert vo.step(first).status is MotionStatus.FIRST
    blank = np.full((H, W), 128, np.uint8)
    m = vo.step(StereoFrame(1, 0.1, blank, blank, tmp_path / "0000000001.png", tmp_path / "r1.png"))
    assert m.status is MotionStatus.BAD_FRAME
    assert "0000000001.png" in m.message and "frame 1" in m.message and "blank" in m.message
    m2 = vo.step(StereoFrame(2, 0.2, shifted(base, 1, 0), shifted(base, 21, 0)))
    assert m2.index == 2 and m2.dt == pytest.approx(0.2)
    assert m2.status is not MotionStatus.BAD_FRAME


def test_quality_threshold_is_relative_to_the_whole_image_not_to_the_cells_searched():
    """Shi-Tomasi's quality level is a fraction of the image's strongest corner. A search confined to
    the cells with room must not lower it to the strongest corner of those cells: a faint region (here
    at 4 % contrast, 0.2 % of the corner strength) gets no corners while a textured region is seen.
    (OpenCV's own whole-image search takes the strongest corner outside the existing features' mask,
    so with ``detect_in_free_cells_only = False`` this faint half does get corners.)"""
    img = texture(6)[:H, :W].astype(np.float32)
    faint = np.s_[:, W // 2 :]
    img[faint] = 128 + 0.04 * (img[faint] - 128)
    img = img.astype(np.uint8)
    cfg = TrackingConfig(detect_in_free_cells_only=True, max_features=5000)
    tr = StereoTracker(cfg)
    # the textured half is full: existing features fill every one of its cells to the cap
    xs = np.linspace(4, W // 2 - 4, 6 * 18)
    ys = np.linspace(4, H - 4, 4 * 8)
    existing = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2).astype(np.float32)
    new = tr._detect(img, existing)
    assert (new[:, 0] < W // 2).all()
    # the faint half has corners of its own, which a per-region threshold would have let in
    local = cv2.goodFeaturesToTrack(img[:, W // 2 :], 200, cfg.quality_level, cfg.min_distance, blockSize=cfg.block_size)
    assert local is not None and len(local) > 50


def test_replenishing_on_a_second_thread_changes_no_motion():
    """``StereoOdometry(overlap=True)`` finds a pair's new corners on a second thread while the
    epoch's motion is estimated, and fits the epoch's disparity offset there while the next pair is
    tracked. The motions must be exactly those of the sequential front end: a race (the next pair
    tracked from features not yet replenished, the tracker's state read while it is written, or an
    offset fit joining the estimate at another epoch) changes the tracks and so the motions. The
    offset's floor is 0 here, so that every epoch's fit moves the offset applied."""
    rig = StereoRig(718.856, 718.856, 607.19, 185.22, 0.5372, W, H)
    base = texture(11)
    frames = [StereoFrame(i, 0.1 * i, shifted(base, 2.5 * i, 0.3 * i), shifted(base, 2.5 * i + 20 + 0.2 * i, 0.3 * i))
              for i in range(8)]  # fmt: skip
    cfg = Config()
    cfg.motion.disparity_offset_floor = 0.0
    runs, final, pools = {}, {}, {}
    before = cv2.getNumThreads()
    for overlap in (False, True):
        vo = StereoOdometry(rig, cfg, overlap=overlap, opencv_threads=1)
        track, pools[overlap] = vo.tracker.track, set()

        def seen(*a, _track=track, _pools=pools[overlap], **k):  # OpenCV's pool while the pair is tracked
            _pools.add(cv2.getNumThreads())
            return _track(*a, **k)

        vo.tracker.track = seen
        runs[overlap] = [vo.step(f) for f in frames]
        vo.finish()
        final[overlap] = (vo.disparity_offset.estimate, vo.disparity_offset.epochs)
        assert cv2.getNumThreads() == before  # the process's pool set back after every step
    # overlapping, OpenCV's pool is the one thread asked for; alone, as it was
    assert pools[True] == {1} and pools[False] == {before}
    sequential, overlapped = runs[False], runs[True]
    assert all(m.ok for m in sequential[1:])
    assert len({m.disparity_offset for m in sequential[2:]}) > 1  # the offset applied moves
    assert final[True] == final[False] and final[False][1] == len(frames) - 1
    for a, b in zip(sequential, overlapped):
        assert (a.status, a.inliers, a.tracks) == (b.status, b.inliers, b.tracks)
        np.testing.assert_array_equal(a.T_c_p, b.T_c_p)
        assert a.disparity_offset == b.disparity_offset
