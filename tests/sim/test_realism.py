"""The realism profile (sim/sensor.py): deterministic for a seed, each effect does what it says
(measured on the output, each beside a mutant the measurement must catch), bad names are clear
errors, and the clean profile leaves the drive byte-identical."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.rig import RigSpec
from sim.sensor import PROFILES, Realism, SensorPipeline, realism_from

RIG = RigSpec(320, 120, fx=300.0, principal_point=(150.0, 50.0))


def _texture(seed: int = 0) -> np.ndarray:
    """A smooth random texture (blurred noise) with room below white: grey 60-190."""
    rng = np.random.default_rng(seed)
    x = cv2.GaussianBlur(rng.uniform(0, 255, (RIG.height, RIG.width)).astype(np.float32), (0, 0), 3.0)
    x = (x - x.min()) / (x.max() - x.min()) * 130 + 60
    return np.rint(x).astype(np.uint8)


def _only(**strengths) -> Realism:
    return Realism(profile="test", **strengths)


def test_kitti_profile_is_deterministic_for_a_seed():
    img = _texture()
    a = SensorPipeline(PROFILES["kitti"], RIG, seed=4).process(0, img, img)
    b = SensorPipeline(PROFILES["kitti"], RIG, seed=4).process(0, img, img)
    c = SensorPipeline(PROFILES["kitti"], RIG, seed=5).process(0, img, img)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def _noise_matches(out: np.ndarray, img: np.ndarray, sigma: float) -> bool:
    d = out.astype(float) - img.astype(float)
    return abs(d.std() - sigma) < 0.1 * sigma and abs(d.mean()) < 0.1


def test_shot_and_read_noise_have_the_configured_spread(monkeypatch):
    img = np.full((RIG.height, RIG.width), 100, np.uint8)
    r = _only(shot_noise=0.09, read_noise=2.0)
    out, _ = SensorPipeline(r, RIG, seed=1).process(0, img, img)
    assert _noise_matches(out, img, np.sqrt(0.09 * 100 + 2.0**2))
    # mutant: no noise added -> the measurement says so
    import sim.sensor as sensor

    monkeypatch.setattr(sensor, "sensor_noise", lambda x, r, normal: x)
    out_m, _ = SensorPipeline(r, RIG, seed=1).process(0, img, img)
    assert not _noise_matches(out_m, img, np.sqrt(0.09 * 100 + 2.0**2))


def test_noise_raises_the_benchmarks_high_pass_estimate():
    from bench.fidelity import noise_sigma

    img = _texture()
    out, _ = SensorPipeline(_only(read_noise=1.5), RIG, seed=2).process(0, img, img)
    assert noise_sigma(img) < 0.5 and abs(noise_sigma(out) - 1.5) < 0.25


def _row_shift(right: np.ndarray, left: np.ndarray) -> float:
    """Median vertical shift of ``right`` against ``left`` (pixels, > 0: down) of Shi-Tomasi corners
    matched by KLT, as the tracker's stereo matches measure it (bench.vo_bias)."""
    pts = cv2.goodFeaturesToTrack(left, 400, 0.01, 6)
    pts = pts[(pts[:, 0, 1] > 10) & (pts[:, 0, 1] < left.shape[0] - 10)]  # away from the replicated borders
    p_r, st, _ = cv2.calcOpticalFlowPyrLK(left, right, pts, None, winSize=(15, 15), maxLevel=2)
    ok = st[:, 0] == 1
    assert ok.sum() > 50
    return float(np.median(p_r[ok, 0, 1] - pts[ok, 0, 1]))


@pytest.mark.parametrize("dv", [-0.3, 0.7])
def test_vertical_disparity_moves_the_right_rows_by_the_configured_amount(dv):
    img = _texture(3)
    left, right = SensorPipeline(_only(vertical_disparity_px=dv), RIG, seed=0).process(0, img, img)
    assert np.array_equal(left, img)  # the left camera is the reference
    assert abs(_row_shift(right, left) - dv) < 0.05
    # mutant: the shift of the opposite sign is told apart
    _, wrong = SensorPipeline(_only(vertical_disparity_px=-dv), RIG, seed=0).process(0, img, img)
    assert abs(_row_shift(wrong, left) - dv) > 0.3


def _row_shifts(right: np.ndarray, left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each matched corner's x y (normalised coordinates of RIG) and its row shift right - left (px)."""
    pts = cv2.goodFeaturesToTrack(left, 600, 0.01, 5)
    pts = pts[(pts[:, 0, 1] > 10) & (pts[:, 0, 1] < left.shape[0] - 10) & (pts[:, 0, 0] > 10) & (pts[:, 0, 0] < left.shape[1] - 10)]
    p_r, st, _ = cv2.calcOpticalFlowPyrLK(left, right, pts, None, winSize=(15, 15), maxLevel=2)
    ok = st[:, 0] == 1
    assert ok.sum() > 50
    x, y = (pts[ok, 0, 0] - RIG.u0) / RIG.fx, (pts[ok, 0, 1] - RIG.v0) / RIG.fy
    return x * y, p_r[ok, 0, 1] - pts[ok, 0, 1]


@pytest.mark.parametrize("e", [-6.0, 12.0])
def test_vertical_disparity_field_grows_as_x_y(e):
    """The rectification's residual field: right rows move by e x y. The fitted slope of the row
    shifts on x y is e, and a mutant with the field's sign flipped (or with x y taken in pixels
    instead of normalised coordinates) is told apart."""
    img = _texture(5)
    left, right = SensorPipeline(_only(vertical_disparity_xy_px=e), RIG, seed=0).process(0, img, img)
    assert np.array_equal(left, img)
    xy, dv = _row_shifts(right, left)
    slope, intercept = np.polyfit(xy, dv, 1)
    assert abs(slope - e) < 0.1 * abs(e) and abs(intercept) < 0.05
    _, wrong = SensorPipeline(_only(vertical_disparity_xy_px=-e), RIG, seed=0).process(0, img, img)
    assert abs(np.polyfit(*_row_shifts(wrong, left), 1)[0] - e) > abs(e)
    # with the homography too: the field moves rows on top of the constant residual
    _, both = SensorPipeline(_only(vertical_disparity_xy_px=e, vertical_disparity_px=0.5), RIG, seed=0).process(0, img, img)
    slope_b, intercept_b = np.polyfit(*_row_shifts(both, left), 1)
    assert abs(slope_b - e) < 0.1 * abs(e) and abs(intercept_b - 0.5) < 0.05


def test_gain_mismatch_and_vignetting():
    img = np.full((RIG.height, RIG.width), 100, np.uint8)
    left, right = SensorPipeline(_only(gain_mismatch=0.05), RIG, seed=0).process(0, img, img)
    assert abs(right.mean() / left.mean() - 1.05) < 0.01
    left, _ = SensorPipeline(_only(vignetting=0.3), RIG, seed=0).process(0, img, img)
    assert left[50, 150] == 100 and abs(float(left[-1, -1]) - 70.0) <= 1.0  # the farthest corner loses 30 %


def test_auto_exposure_follows_the_scene_with_a_lag(tmp_path):
    dark = np.full((RIG.height, RIG.width), 50, np.uint8)
    p = SensorPipeline(_only(auto_exposure_target=100.0, auto_exposure_lag_frames=2.0), RIG, seed=0, state_dir=tmp_path)
    means = [p.process(k, dark, dark)[0].mean() for k in range(12)]
    assert means[0] == 50 and 50 < means[1] < means[3] < means[11]  # lags, then approaches
    assert abs(means[11] - 100) < 3
    # resumed at frame 6 from the written state: the same images as without the interruption
    q = SensorPipeline(p.r, RIG, seed=0, state_dir=tmp_path)
    assert q.process(6, dark, dark)[0].mean() == means[6]
    with pytest.raises(FileNotFoundError, match="frame 19"):
        SensorPipeline(p.r, RIG, seed=0, state_dir=tmp_path).process(20, dark, dark)


def test_clean_profile_returns_the_images_untouched():
    img = _texture()
    left, right = SensorPipeline(PROFILES["clean"], RIG, seed=0).process(3, img, img)
    assert left is img and right is img
    assert PROFILES["clean"].is_clean and not PROFILES["kitti"].is_clean


@pytest.mark.parametrize(("table", "message"), [
    ({"profile": "kity"}, "'kity' is not a profile"),
    ({"profile": "kitti", "noise": 1.0}, "unknown key 'noise'"),
    ({"profile": "kitti", "read_noise": "high"}, "read_noise must be a number"),
    ({"profile": "kitti", "vignetting": 2.0}, r"vignetting = 2.0 is outside"),
    ({"profile": "kitti", "right_rotation_mrad": [1.0]}, "right_rotation_mrad must be a list of 3"),
])  # fmt: skip
def test_bad_profiles_and_keys_are_named(table, message):
    with pytest.raises(ValueError, match=message):
        realism_from(table)


def test_scenario_realism_table(tmp_path):
    from sim.scenario import ScenarioError, load_scenario

    base = "[route]\nsegments = [ { straight = 50 } ]\n"
    p = tmp_path / "a.toml"
    p.write_text(base)
    clean = load_scenario(p)
    p.write_text(base + '[realism]\nprofile = "clean"\n')
    assert load_scenario(p).fingerprint() == clean.fingerprint()  # clean: the drive is the same drive
    p.write_text(base + '[realism]\nprofile = "kitti"\nread_noise = 2.0\n')
    sc = load_scenario(p)
    assert realism_from(sc.realism).read_noise == 2.0 and sc.fingerprint() != clean.fingerprint()
    p.write_text(base + '[realism]\nprofile = "kitti"\nsharpness = 2.0\n')
    with pytest.raises(ScenarioError, match=r"a\.toml.*unknown key 'sharpness'"):
        load_scenario(p)


def test_timestamp_jitter_is_white_with_the_configured_spread():
    p = SensorPipeline(_only(timestamp_jitter_s=0.001), RIG, seed=3)
    e = np.array([p.time_stamp_error(k) for k in range(2000)])
    assert abs(e.std() - 0.001) < 1e-4 and abs(np.corrcoef(e[1:], e[:-1])[0, 1]) < 0.1
    assert p.time_stamp_error(17) == SensorPipeline(p.r, RIG, seed=3).time_stamp_error(17)  # per frame: resumable
    assert not SensorPipeline(PROFILES["clean"], RIG, seed=3).jitter


def test_unknown_realism_option_is_refused_before_any_work(tmp_path):
    from typer.testing import CliRunner

    from stereovo.cli import app
    from tests.sim.conftest import scenario_path

    res = CliRunner().invoke(app, ["simulate", str(scenario_path("straight_200m")), "--out", str(tmp_path / "d"), "--realism", "kity"])
    assert res.exit_code == 2 and "--realism 'kity'" in res.output and "not a profile" in res.output
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(("value", "message"), [(1.5, "must be a whole number"), (8, "supersample = 8.0 is outside")])
def test_supersample_must_be_a_small_whole_factor(value, message):
    with pytest.raises(ValueError, match=message):
        realism_from({"profile": "kitti", "supersample": value})


def test_supersample_off_keeps_the_drives_fingerprint():
    """Drives rendered before pixel integration existed describe their profile without it."""
    from dataclasses import replace

    from sim.sensor import describe

    assert "supersample" not in describe(PROFILES["kitti"])
    assert "vertical_disparity_xy_px" not in describe(PROFILES["clean"])  # nor the field, where it is off
    assert describe(PROFILES["kitti"])["vertical_disparity_xy_px"] == 5.7
    assert describe(replace(PROFILES["kitti"], supersample=2.0))["supersample"] == 2.0


def _first_pair(tmp_path, name: str, realism: dict):
    from dataclasses import replace

    from sim.drive import simulate
    from sim.scenario import load_scenario
    from stereovo.datasets import open_dataset
    from tests.sim.conftest import scenario_path

    sc = replace(load_scenario(scenario_path("straight_200m")), realism=realism)
    ds = open_dataset(simulate(sc, tmp_path / name, frames=1, size=(320, 240), progress=False))
    f = ds[0]
    return f.left.astype(np.float64), f.right.astype(np.float64)


def _project(rig: RigSpec, X: np.ndarray) -> np.ndarray:
    return np.c_[rig.fx * X[:, 0] / X[:, 2] + rig.u0, rig.fy * X[:, 1] / X[:, 2] + rig.v0]


@pytest.mark.parametrize("s", [2, 3])
def test_integrated_pixels_keep_the_camera_geometry(s):
    """A pixel of the image is the mean of an s x s block of the large render (pixels s u .. s u + s - 1),
    whose centre s u + (s - 1) / 2 must see what the pixel's centre sees: every point projects to
    u_small = (u_large + 1/2) / s - 1/2. Mutant: the principal point scaled without the half pixel
    (u0' = s u0) moves the view by (s - 1) / (2 s) of a pixel."""
    from dataclasses import replace

    from sim.sensor import integrate_pixels, render_size_rig

    rig = RigSpec(320, 120, fx=300.0, principal_point=(150.3, 50.7))
    big = render_size_rig(rig, _only(supersample=float(s)))
    assert (big.width, big.height) == (s * rig.width, s * rig.height)
    X = np.random.default_rng(0).uniform([-20, -3, 4], [20, 3, 60], (200, 3))
    np.testing.assert_allclose((_project(big, X) + 0.5) / s - 0.5, _project(rig, X), atol=1e-9)
    mutant = replace(big, principal_point=(s * rig.u0, s * rig.v0))
    assert np.abs((_project(mutant, X) + 0.5) / s - 0.5 - _project(rig, X)).min() > 0.9 * (s - 1) / (2 * s)
    # the blocks: a large image constant on each s x s block integrates to those constants
    blocks = np.random.default_rng(1).integers(0, 256, (rig.height, rig.width)).astype(np.uint8)
    np.testing.assert_array_equal(integrate_pixels(np.kron(blocks, np.ones((s, s), np.uint8)), rig), blocks)
    assert render_size_rig(rig, _only()) is rig


def test_a_supersampled_drive_is_written_at_its_own_size_and_shows_the_same_scene(tmp_path):
    sampled = _first_pair(tmp_path, "sampled", {"profile": "clean"})
    integrated = _first_pair(tmp_path, "integrated", {"profile": "clean", "supersample": 2})
    for a, b in zip(sampled, integrated):
        assert a.shape == b.shape == (240, 320)
        assert np.abs(cv2.GaussianBlur(a, (0, 0), 2) - cv2.GaussianBlur(b, (0, 0), 2)).mean() < 3.0
        assert np.abs(a - b).mean() > 0.1  # and a different image: the renderer did draw it larger
