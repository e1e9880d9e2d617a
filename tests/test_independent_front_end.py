"""bench.independent_front_end's SIFT front end: its circle of descriptor matches gives the tracks a
known image motion and disparity make, and its gates keep what a rectified pair cannot match out."""

from __future__ import annotations

import cv2
import numpy as np

from bench.independent_front_end import SiftFrontEnd, stereo_gate, temporal_gate


def _scene(seed: int = 0, size: tuple[int, int] = (160, 480)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, size).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _shift(img: np.ndarray, du: float, dv: float = 0.0) -> np.ndarray:
    M = np.float32([[1, 0, du], [0, 1, dv]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def test_the_circle_gives_the_tracks_of_a_known_motion_and_disparity():
    """A textured plane seen 12 px apart by the pair, moving 6 px right and 2 px down between frames:
    every track's disparity is 12 and its motion (6, 2), within SIFT's localisation, in both pairs
    (a mismatched pairing errs by whole pixels)."""
    scene = _scene()
    fe = SiftFrontEnd()
    assert len(fe.process(scene, _shift(scene, -12.0))) == 0  # first pair: no tracks yet
    nxt = _shift(scene, 6.0, 2.0)
    tr = fe.process(nxt, _shift(nxt, -12.0))
    assert len(tr) > 50
    disparity = tr.prev_left[:, 0] - tr.prev_right[:, 0]
    motion = tr.cur_left - tr.prev_left
    inside = (tr.prev_left[:, 0] > 20) & (tr.prev_left[:, 0] < 440)
    assert np.median(np.abs(disparity[inside] - 12.0)) < 0.1
    assert np.median(np.abs(motion[inside] - [6.0, 2.0])) < 0.1
    assert np.percentile(np.abs(tr.cur_left[inside, 0] - tr.cur_right[inside, 0] - 12.0), 95) < 0.5


def test_gates_keep_rows_disparities_and_windows():
    left = np.array([[100.0, 50.0]])
    right = np.array([[90.0, 51.0], [90.0, 52.0], [101.0, 50.0], [-150.0, 50.0]])
    assert stereo_gate(left, right).tolist() == [[True, False, False, False]]  # row within 1.5, 0.5 <= d <= 200
    assert temporal_gate(left, np.array([[210.0, 50.0], [230.0, 50.0], [100.0, 120.0]])).tolist() == [[True, False, False]]


def test_border_residuals_report_each_border_on_its_own():
    """Far points moved 0.3 px right at the right border only, at the motion the epoch was fitted
    with: the right border's mean is +0.3, the left border's and the centre's 0; swapping the sides
    (the mutant) would put it at the left."""
    from stereovo.camera import StereoRig
    from stereovo.tracking import StereoTracks
    from stereovo.types import Motion, MotionStatus

    from bench.independent_front_end import border_residuals

    rig = StereoRig(700.0, 700.0, 600.0, 180.0, 0.54, 1200, 360)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-25, 25, 600), rng.uniform(-3, 3, 600), rng.uniform(20, 60, 600)])
    prev_l, prev_r = rig.project(X), rig.project(X, right=True)
    Xc = X + [0.0, 0.0, -1.0]  # 1 m forward
    cur_l, cur_r = rig.project(Xc), rig.project(Xc, right=True)
    inside = (prev_l[:, 0] > 0) & (prev_l[:, 0] < 1200) & (cur_l[:, 0] > 0) & (cur_l[:, 0] < 1200)
    right = (cur_l[:, 0] - rig.u0) / rig.fx > 0.5
    cur_l[right, 0] += 0.3
    cur_r[right, 0] += 0.3
    k = inside
    tr = StereoTracks(np.arange(k.sum()), prev_l[k].astype(np.float32), prev_r[k].astype(np.float32), cur_l[k].astype(np.float32), cur_r[k].astype(np.float32))
    m = Motion(1, 0.1, 0.1, angles=np.zeros(3), T=np.array([0.0, 0.0, -1.0]), status=MotionStatus.OK)
    m.disparity_offset = 0.0
    b = border_residuals([m], [tr], rig)
    assert b["right_n"] > 20 and b["left_n"] > 20
    assert abs(b["right"] - 0.3) < 0.01 and abs(b["left"]) < 0.01 and abs(b["centre"]) < 0.01
