"""Digital twins of the shared KITTI extracts: the rectified geometry of the extract, its motion
replayed (OXTS for the raw drives, the pose file for odometry 00), and the realism profile on a drive
(the clean profile byte-identical to no profile, the kitti profile resumable)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.kitti_calib import read_rectified_geometry
from sim.scenario import load_scenario
from tests.sim.conftest import scenario_path

TWINS = {  # twin -> (calibration file, images of the extract)
    "twin_2011_09_26_drive_0005": ("raw/2011_09_26/calib_cam_to_cam.txt", "raw/2011_09_26/2011_09_26_drive_0005_sync/image_00/data"),
    "twin_2011_09_26_drive_0039": ("raw/2011_09_26/calib_cam_to_cam.txt", "raw/2011_09_26/2011_09_26_drive_0039_sync/image_00/data"),
    "twin_odometry_00": ("odometry/sequences/00/calib.txt", "odometry/sequences/00/image_0"),
}


@pytest.mark.kitti
@pytest.mark.parametrize("name", list(TWINS))
def test_twin_geometry_is_the_extracts(kitti, name):
    calib, images = TWINS[name]
    rig = load_scenario(scenario_path(name), kitti_root=kitti).rig()
    g = read_rectified_geometry(kitti / calib)
    first = cv2.imread(str(sorted((kitti / images).glob("*.png"))[0]), cv2.IMREAD_GRAYSCALE)
    assert (rig.width, rig.height) == (first.shape[1], first.shape[0])
    assert rig.fx == pytest.approx(g.fx, abs=1e-9) and rig.baseline == pytest.approx(g.baseline, abs=1e-8)
    assert (rig.u0, rig.v0) == pytest.approx((g.u0, g.v0), abs=1e-9)
    assert (rig.u0, rig.v0) != ((rig.width - 1) / 2, (rig.height - 1) / 2)  # KITTI's is off the centre


@pytest.mark.kitti
def test_calib_key_reads_the_geometry(kitti, tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[route]\nsegments = [ { straight = 50 } ]\n[camera]\ncalib = "raw/2011_09_26/calib_cam_to_cam.txt"\n')
    rig = load_scenario(p, kitti_root=kitti).rig()
    assert (rig.width, rig.height, rig.fx) == (1242, 375, 721.5377) and rig.u0 == 609.5593
    p.write_text('[route]\nsegments = [ { straight = 50 } ]\n[camera]\ncalib = "odometry/sequences/00/calib.txt"\n')
    from sim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="holds no image size"):
        load_scenario(p, kitti_root=kitti)


@pytest.mark.kitti
def test_odometry_twin_follows_the_pose_file(kitti):
    from sim.drive import physics_run

    sc = load_scenario(scenario_path("twin_odometry_00"), kitti_root=kitti)
    run = physics_run(sc)
    n = run.default_frames()
    P = np.loadtxt(kitti / "odometry/poses/00.txt")[:n].reshape(-1, 3, 4)
    t_real = np.loadtxt(kitti / "odometry/sequences/00/times.txt")[:n]
    # exposed evenly on the line through times.txt (sim/replay.py exposure_clock), which are even to 0.1 ms
    assert n == 100 and np.ptp(np.diff(run.times(n))) < 1e-9 and np.abs(run.times(n) - (t_real - t_real[0])).max() < 2e-3
    rig = sc.rig()
    cams = []
    for t in run.times(n):
        tr = run.advance(float(t))
        cams.append((tr.T_world_veh() @ rig.T_veh_cam0)[:3, 3])
    cams = np.array(cams)
    # the replay puts the rear axle of frame 0 at the origin, heading east: the real camera 0 sits a
    # lever arm from it; its path is (forward, left) of the first camera = (east, north)
    d = P[3, :, 3] - P[0, :, 3]
    h0 = np.arctan2(-d[0], d[2])
    lever = np.array([[np.cos(h0), -np.sin(h0)], [np.sin(h0), np.cos(h0)]]) @ np.asarray(rig.lever_arm[:2])
    c_real = np.c_[P[:, 2, 3], -P[:, 0, 3]] + lever
    c_sim = cams[:, :2]
    err = np.hypot(*(c_sim - c_real).T)
    assert np.max(err) < 1.5 and np.median(err) < 0.5, f"the twin's camera is {np.max(err):.2f} m off the pose file"  # as test_replay
    # mutant: the path read with the wrong axis (x taken as left) is far off
    assert np.max(np.hypot(*(c_sim - np.c_[P[:, 2, 3], P[:, 0, 3]]).T)) > 2.0


def _pngs(drive: Path) -> list[bytes]:
    return [f.read_bytes() for f in sorted((drive / "image_00" / "data").glob("*.png")) + sorted((drive / "image_01" / "data").glob("*.png"))]


@pytest.mark.render
def test_clean_profile_is_byte_identical_and_kitti_resumes(tmp_path):
    from sim.drive import simulate

    kw = dict(frames=4, size=(240, 160), progress=False)
    plain = simulate(scenario_path("straight_200m"), tmp_path / "plain", **kw)
    clean = simulate(scenario_path("straight_200m"), tmp_path / "clean", realism="clean", **kw)
    assert _pngs(plain) == _pngs(clean)
    whole = simulate(scenario_path("straight_200m"), tmp_path / "kitti", realism="kitti", **kw)
    assert _pngs(whole) != _pngs(plain)
    # interrupted after two pairs: the resumed drive is the same, byte for byte (auto-exposure state included)
    part = simulate(scenario_path("straight_200m"), tmp_path / "part", realism="kitti", **kw)
    for k in (2, 3):
        for cam in ("image_00", "image_01"):
            (part / cam / "data" / f"{k:010d}.png").unlink()
    simulate(scenario_path("straight_200m"), tmp_path / "part", realism="kitti", **kw)
    assert _pngs(part) == _pngs(whole)
    from sim.drive import SimulationError

    with pytest.raises(SimulationError, match="fingerprint"):  # another profile into the same folder is refused
        simulate(scenario_path("straight_200m"), tmp_path / "part", realism="clean", **kw)


@pytest.mark.render
def test_kitti_sun_casts_shadows_on_the_ground(tmp_path):
    """Shadows on: the sunlit/shadowed ground splits into two levels, far apart (a dark share of the
    ground below the horizon); with the same low sun and shadows off (the mutant) it does not."""
    from dataclasses import replace

    from sim.drive import simulate

    sc = load_scenario(scenario_path("straight_200m"))
    share = {}
    for shadows in (True, False):
        s = replace(sc, realism={"profile": "kitti", "shadows": shadows, "read_noise": 0.0, "shot_noise": 0.0})
        d = simulate(s, tmp_path / str(shadows), frames=1, size=(480, 320), progress=False)
        img = cv2.imread(str(d / "image_00" / "data" / "0000000000.png"), cv2.IMREAD_GRAYSCALE)
        ground = img[200:, :].astype(float)
        share[shadows] = float((ground < 0.6 * np.median(ground)).mean())
    assert share[True] > 0.05 and share[True] > 3 * share[False], share


def test_a_twin_frame_is_taken_at_its_instant_not_at_the_nearest_physics_step(kitti):
    """A replay's frames fall between the physics' 2 ms steps (its even clock, 103.3 ms apart): each is
    taken at its own instant, so the car's travel between two frames over their interval is the mean of
    its speeds at the two (to 5 mm/s RMS); taken at the nearest step, it errs by tens of mm/s (the mutant)."""
    from sim.drive import physics_run

    run = physics_run(load_scenario(scenario_path("twin_2011_09_26_drive_0005"), kitti_root=kitti))
    t = run.times(run.default_frames())
    h = run.vehicle.model.opt.timestep
    assert np.abs(t / h - np.rint(t / h)).max() > 0.1  # the frames are off the step grid
    p, v, at = [], [], []
    for tk in t:
        tr = run.advance(float(tk))
        p.append(tr.p[:2].copy())
        v.append(np.linalg.norm(tr.v_world[:2]))
        at.append(run.vehicle.data.time)
    p, v, at = np.array(p), np.array(v), np.array(at)
    assert np.abs(at - t).max() < 1e-9
    travel = np.linalg.norm(np.diff(p, axis=0), axis=1)

    def rms_error(dt):
        return float(np.sqrt(np.mean((travel / dt - 0.5 * (v[1:] + v[:-1])) ** 2)))

    assert rms_error(np.diff(t)) < 0.005
    # the mutant: the stamps' intervals where the frames sat on the nearest step
    assert rms_error(np.diff(np.rint(t / h) * h)) > 0.02
