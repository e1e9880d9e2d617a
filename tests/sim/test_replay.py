"""Replays of real KITTI drives: the simulated car drives the recorded path with the recorded
timing. A short piece runs by default; the paper's three whole drives are marked slow."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from scipy.ndimage import maximum_filter1d

from sim.drive import physics_run, simulate
from sim.replay import read_oxts
from sim.scenario import load_scenario
from stereovo.datasets import KittiRaw
from tests.sim.conftest import scenario_path

pytestmark = pytest.mark.kitti


def _follow(scenario, kitti) -> dict[str, np.ndarray]:
    sc = load_scenario(scenario, kitti_root=kitti)
    run = physics_run(sc)
    packets, stamps = read_oxts(kitti / sc.route["oxts"])
    first = sc.route["first"]
    n = run.default_frames()
    packets, stamps = packets[first : first + n], stamps[first : first + n] - stamps[first]
    e, nn, _ = pymap3d.geodetic2enu(packets[:, 0], packets[:, 1], packets[:, 2], *run.georef)
    # where the recorded positions disagree with the recorded speed (a GNSS jump: drive 0028 jumps
    # ~11 m at packet 1006), the replay follows the speed; judge the path only away from that
    speed = np.hypot(packets[:, 8], packets[:, 9])
    gap = np.r_[0.0, np.cumsum(np.hypot(np.diff(e), np.diff(nn)))] - np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(stamps))]
    bad = np.abs(gap[10:] - gap[:-10]) > 1.0  # over 1 m more or less distance in 1 s than the speed says
    trusted = ~maximum_filter1d(np.r_[bad, np.zeros(10, bool)], size=301)  # no jump within 15 s
    sim_xy, lag = [], []
    for t in run.times(n):
        tr = run.advance(float(t))
        sim_xy.append(tr.p[:2])
        lag.append(run.driver.state.s - run.timing.at(float(t))[0])
    return {"n": n, "times": run.times(n), "stamps": stamps, "real": np.c_[e, nn], "sim": np.array(sim_xy),
            "lag": np.array(lag), "run": run, "trusted": trusted}  # fmt: skip


def test_short_replay_follows_the_real_drive(kitti):
    d = _follow(scenario_path("replay_0018_start"), kitti)
    assert d["n"] == 300
    # frames exposed evenly (the cameras' clock, sim/replay.py exposure_clock), near the record's stamps
    # (the nearest packet of 100 Hz to each image, and the scanner's slow drift over 30 s)
    assert np.ptp(np.diff(d["times"])) < 1e-9 and np.abs(d["times"] - d["stamps"]).max() < 0.015
    assert d["trusted"].all()
    err = np.hypot(*(d["sim"] - d["real"]).T)
    assert err.max() < 1.5, f"simulated car {err.max():.2f} m from the recorded position"
    assert np.median(err) < 0.5
    assert np.abs(d["lag"]).max() < 1.0  # on the recorded timing along the path
    moved = np.hypot(*np.diff(d["real"], axis=0).T).sum()
    assert moved > 150.0


@pytest.mark.render
def test_short_replay_writes_a_drive_the_reader_takes(kitti, tmp_path):
    drive = simulate(scenario_path("replay_0018_start"), tmp_path, frames=6, size=(320, 240), progress=False, kitti_root=kitti)
    ds = KittiRaw(drive)
    packets, stamps = read_oxts(kitti / "reference" / "oxts" / "2011_09_30_drive_0018")
    assert len(ds) == 6
    # the written stamps are the even exposures, which the reader's clock keeps as they are (stereovo.clock)
    assert np.array_equal(ds.timestamps, ds.recorded_timestamps) and np.ptp(np.diff(ds.timestamps)) < 1e-8
    assert np.abs(ds.timestamps - (stamps[:6] - stamps[0])).max() < 0.015
    assert np.allclose(ds.oxts[0, :2], packets[0, :2], atol=1e-9)  # the drive sits where the real one was


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,frames,length",
    [("replay_2011_09_30_drive_0018", 2762, 2205.0), ("replay_2011_09_30_drive_0028", 5177, 4129.0), ("replay_2011_10_03_drive_0034", 4663, 5060.0)],
)
def test_whole_paper_drives_replay(kitti, name, frames, length):
    d = _follow(scenario_path(name), kitti)
    assert d["n"] == frames
    assert abs(d["run"].route.length - length) / length < 0.01  # the paper's lengths
    ok = d["trusted"]
    assert ok.mean() > 0.9
    err = np.hypot(*(d["sim"] - d["real"]).T)[ok]
    assert np.median(err) < 0.5 and np.percentile(err, 99) < 2.0
    assert np.abs(d["lag"]).max() < 2.0
