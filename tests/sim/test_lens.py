"""The lens and the rectification (sim/lens.py): the raw image and its rectification are each other's
inverse in geometry (so a perfect calibration moves no pixel), the rectified image is softer at its
borders than at its centre as KITTI's is, and a calibration error of the rectification moves the
borders' pixels; each measured on the output beside a mutant the measurement must catch."""

from __future__ import annotations

import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.lens import Lens, LensRig, raw_map
from sim.rig import RigSpec
from sim.sensor import PROFILES, Realism, SensorPipeline, describe, lens_rig, realism_from

#: KITTI's rectified geometry of 2011_09_26, and the realism table with its real lenses
RIG = RigSpec(1242, 375, fx=721.5377, principal_point=(609.5593, 172.854))
TABLE = tomllib.loads((Path(__file__).parents[2] / "scenarios" / "realism" / "kitti_2011_09_26_lens.toml").read_text())
KITTI = realism_from(TABLE)


def _white_texture(seed: int = 0) -> np.ndarray:
    """Noise with power up to the pixel's Nyquist frequency (a mildly smoothed white texture), grey 40-215."""
    rng = np.random.default_rng(seed)
    x = cv2.GaussianBlur(rng.uniform(0, 255, (RIG.height, RIG.width)).astype(np.float32), (0, 0), 0.6)
    return ((x - x.min()) / (x.max() - x.min()) * 175 + 40).astype(np.float32)


def test_the_maps_are_each_others_inverse():
    lr = lens_rig(RIG, KITTI)
    u, v = np.meshgrid(np.arange(RIG.width, dtype=np.float32), np.arange(RIG.height, dtype=np.float32))
    for cam in (0, 1):
        mx, my = lr.to_rect[cam]
        back_u = cv2.remap(lr.to_raw[cam][0], mx, my, cv2.INTER_LINEAR)
        back_v = cv2.remap(lr.to_raw[cam][1], mx, my, cv2.INTER_LINEAR)
        assert np.hypot(back_u - u, back_v - v).max() < 0.01
    # mutant: OpenCV's default undistortion (5 iterations) is not converged at KITTI's borders
    lens = lr.lenses[0]
    pts = np.stack(np.meshgrid(np.arange(0, lr.raw_size[0], 8.0), np.arange(0, lr.raw_size[1], 8.0)), -1).reshape(-1, 1, 2)
    five = cv2.undistortPoints(pts, lr.K_raw[0], np.asarray(lens.distortion), R=lens.R_rect, P=RIG.K).reshape(-1, 2)
    good = raw_map(RIG, lens, lr.K_raw[0], lr.raw_size)
    iy, ix = pts[:, 0, 1].astype(int), pts[:, 0, 0].astype(int)
    assert np.abs(five[:, 0] - good[0][iy, ix]).max() > 0.05


def _shift(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    (dx, dy), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    return np.array([dx, dy])


def _round_trip(lr: LensRig, img: np.ndarray, cam: int) -> np.ndarray:
    return lr.rectify(lr.raw_image(img, cam), cam)


def test_a_perfect_calibration_moves_no_pixel_and_an_error_moves_the_borders():
    img = cv2.GaussianBlur(_white_texture(1), (0, 0), 1.5)
    lr = lens_rig(RIG, KITTI)
    wrong = lens_rig(RIG, realism_from({**TABLE, "lens_k1_error": [0.01, 0.01]}))
    rows = slice(100, 228)
    for cols in (slice(20, 148), slice(557, 685), slice(1100, 1228)):  # left border, centre, right border
        for cam in (0, 1):
            # phase correlation of a patch against its resampled, slightly softer self: good to a few hundredths
            assert np.abs(_shift(img[rows, cols], _round_trip(lr, img, cam)[rows, cols])).max() < 0.06
    # mutant: the rectification's k1 off by 0.01 moves the borders' content by pixels, the centre's hardly
    left = _shift(img[rows, slice(20, 148)], _round_trip(wrong, img, 0)[rows, slice(20, 148)])
    centre = _shift(img[rows, slice(557, 685)], _round_trip(wrong, img, 0)[rows, slice(557, 685)])
    assert abs(left[0]) > 1.0 and abs(centre[0]) < 0.2


def _hf_share(x: np.ndarray) -> float:
    from bench.fidelity import high_frequency_share

    return high_frequency_share(x, 64)


def test_the_rectified_image_is_softer_at_its_borders():
    from bench.fidelity import centre_and_borders

    img = _white_texture(2)
    c0, b0 = centre_and_borders(img)
    flat = _hf_share(b0) / _hf_share(c0)
    c, b = centre_and_borders(_round_trip(lens_rig(RIG, KITTI), img, 0))
    assert 0.9 < flat < 1.1  # the texture itself is alike everywhere
    assert _hf_share(b) / _hf_share(c) < 0.85  # this texture 0.75; KITTI's real frames 0.47-0.48
    # mutant: a lens without distortion (the raw image a plain 1.36x enlargement) softens all alike
    plain = LensRig(RIG, tuple(Lens(lens.focal_ratio, (0.0,) * 5, lens.rotation_mrad) for lens in lens_rig(RIG, KITTI).lenses))
    c, b = centre_and_borders(_round_trip(plain, img, 0))
    assert _hf_share(b) / _hf_share(c) > 0.95


def test_the_sensor_acts_on_the_raw_image():
    """Noise added on the raw sensor and rectified: independent between neighbouring pixels at the
    centre (the raw image shrunk 1.36x), correlated at the borders (enlarged 1.37x)."""
    flat = np.full((RIG.height, RIG.width), 120, np.uint8)
    from dataclasses import replace

    r = replace(KITTI, profile="test", shot_noise=0.0, read_noise=4.0, prnu=0.0, dsnu=0.0, vignetting=0.0, defocus_sigma_px=0.0,
                auto_exposure_target=0.0, contrast=1.0, gain_mismatch=0.0, exposure_s=0.0)  # fmt: skip
    out, _ = SensorPipeline(r, RIG, seed=3).process(0, flat, flat)
    assert out.shape == (RIG.height, RIG.width) and out.dtype == np.uint8
    d = out.astype(float) - 120.0

    def corr(block):
        return np.corrcoef(block[:, :-1].ravel(), block[:, 1:].ravel())[0, 1]

    assert corr(d[:, 560:680]) < 0.2 < 0.35 < corr(np.hstack([d[:, :60], d[:, -60:]]))  # 0.07 and 0.46 here


def test_lens_off_leaves_the_description_and_on_names_it():
    assert not any(k.startswith("lens_") for k in describe(Realism(profile="x")))
    assert describe(KITTI)["lens_focal_ratio"] == list(KITTI.lens_focal_ratio)
    assert lens_rig(RIG, Realism()) is None
    assert not PROFILES["kitti"].has_lens  # a lens belongs to its camera's geometry, not to a profile


def test_a_lens_that_does_not_invert_over_the_image_is_a_clear_error():
    """KITTI's lens polynomial folds back beyond its 1242x375 field: at the paper's 1384x1032 it is refused."""
    with pytest.raises(ValueError, match=r"does not invert over the 1384x1032 image .* px off at pixel"):
        lens_rig(RigSpec(1384, 1032), KITTI)


@pytest.mark.parametrize("key, value, words", [
    ("lens_focal_ratio", [0.1, 1.3], "lens_focal_ratio"),
    ("lens_distortion_left", [3.0, 0, 0, 0, 0], "lens_distortion_left"),
    ("lens_k1_error", [0.5, 0.0], "lens_k1_error"),
    ("lens_rotation_right_mrad", [1, 2], "list of 3 numbers"),
])  # fmt: skip
def test_bad_lens_strengths_are_errors_that_name_the_key(key, value, words):
    with pytest.raises(ValueError, match=words):
        realism_from({**TABLE, key: value})
