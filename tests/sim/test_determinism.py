"""Same scenario and seed, same images (bit-exact on one machine); interrupted runs resume."""

from __future__ import annotations

import hashlib

import pytest

from sim.drive import simulate
from stereovo.datasets import KittiRaw
from tests.sim.conftest import scenario_path

pytestmark = pytest.mark.render
SIZE = (320, 240)


def _digest(drive, pattern: str) -> dict[str, str]:
    return {p.relative_to(drive).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(drive.glob(pattern)) if p.is_file()}


def test_same_seed_same_images(tmp_path):
    a = simulate(scenario_path("roundabout"), tmp_path / "a", frames=10, size=SIZE, progress=False)
    b = simulate(scenario_path("roundabout"), tmp_path / "b", frames=10, size=SIZE, progress=False)
    for pattern in ("image_0*/data/*.png", "oxts/data/*.txt", "ground_truth/*"):
        da, db = _digest(a, pattern), _digest(b, pattern)
        assert len(da) > 0 and da == db, pattern
    c = simulate(scenario_path("roundabout"), tmp_path / "c", frames=10, size=SIZE, seed=99, progress=False)
    assert _digest(c, "image_00/data/*.png") != _digest(a, "image_00/data/*.png")  # another seed, another world


def test_resume_keeps_frames_and_continues(tmp_path):
    full = simulate(scenario_path("turn_90"), tmp_path / "full", frames=14, size=SIZE, progress=False)
    part = simulate(scenario_path("turn_90"), tmp_path / "part", frames=6, size=SIZE, progress=False)
    first = {p: p.stat().st_mtime_ns for p in part.glob("image_0*/data/*.png")}
    rendered = []
    simulate(scenario_path("turn_90"), tmp_path / "part", frames=14, size=SIZE, progress=False, on_frame=lambda i: rendered.append(i.k) if i.rendered else None)
    assert rendered == list(range(6, 14))  # only the missing frames were rendered
    assert all(p.stat().st_mtime_ns == t for p, t in first.items())  # the earlier ones untouched
    assert _digest(part, "image_0*/data/*.png") == _digest(full, "image_0*/data/*.png")
    assert _digest(part, "oxts/**/*.txt") == _digest(full, "oxts/**/*.txt")
    assert len(KittiRaw(part)) == 14


def test_interrupted_run_leaves_a_readable_drive_and_resumes(tmp_path):
    def stop_at_7(info):
        if info.k == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(scenario_path("s_curve"), tmp_path, frames=12, size=SIZE, progress=False, on_frame=stop_at_7)
    drive = tmp_path / "2030_01_01" / "2030_01_01_drive_0001_sync"
    from stereovo.datasets.kitti_raw import IncompleteDriveWarning

    with pytest.warns(IncompleteDriveWarning):  # a run on it is told the drive stopped early
        ds = KittiRaw(drive)  # consistent: as many OXTS packets and timestamps as image pairs
    assert 6 <= len(ds) <= 8
    simulate(scenario_path("s_curve"), tmp_path, frames=12, size=SIZE, progress=False)
    assert len(KittiRaw(drive)) == 12
    ref = simulate(scenario_path("s_curve"), tmp_path / "ref", frames=12, size=SIZE, progress=False)
    assert _digest(drive, "image_0*/data/*.png") == _digest(ref, "image_0*/data/*.png")


def test_output_of_another_scenario_is_refused(tmp_path):
    simulate(scenario_path("turn_90"), tmp_path, frames=3, size=SIZE, progress=False)
    from sim.drive import SimulationError

    with pytest.raises(SimulationError, match="fingerprint"):
        simulate(scenario_path("s_curve"), tmp_path, frames=3, size=SIZE, progress=False)
    with pytest.raises(SimulationError, match="size"):
        simulate(scenario_path("turn_90"), tmp_path, frames=3, size=(640, 480), progress=False)
