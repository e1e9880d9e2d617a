"""stereovo.io: the atomic writer, and the files written read back as they were."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereovo.io import load_motions, read_pose_file, save_motions, write_atomic, write_kitti_poses, write_text_atomic, write_tum_poses
from stereovo.types import Motion, MotionStatus


def interrupted(writer, path: Path) -> None:
    """``writer(path, write)`` with a write that puts half its text down, then fails."""

    def write(target: Path) -> None:
        target.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        writer(path, write)


def plain_write(path: Path, write) -> Path:
    """The mutant: writes straight into the target."""
    write(Path(path))
    return Path(path)


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary_one(tmp_path):
    target = tmp_path / "results.md"
    write_text_atomic(target, "old\n")
    interrupted(write_atomic, target)
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.md"]
    interrupted(plain_write, target)  # the check can fail: a plain write leaves half a file
    assert target.read_text() == "half"


def test_the_written_file_has_a_plain_files_permissions(tmp_path):
    umask = os.umask(0o022)
    try:
        path = write_text_atomic(tmp_path / "sub" / "a.json", "{}\n")
    finally:
        os.umask(umask)
    assert path.read_text() == "{}\n" and (path.stat().st_mode & 0o777) == 0o644


def test_motions_come_back_as_they_were_saved(tmp_path):
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    motions = [
        Motion(0, 0.0, 0.0, status=MotionStatus.FIRST, message="first frame"),
        Motion(1, 0.1, 0.1, rng.normal(size=3), rng.normal(size=3), A @ A.T, 120, 150, 0.31, disparity_offset=0.12),
        Motion(2, 0.2, 0.1, tracks=3, status=MotionStatus.FEW_FEATURES, message="frame 2: 3 usable stereo tracks"),
    ]
    save_motions(tmp_path / "motions.npz", motions)
    back = load_motions(tmp_path / "motions.npz")
    assert len(back) == 3 and back[2].R_pnp is None and back[0].status is MotionStatus.FIRST
    for a, b in zip(motions, back):
        assert (a.index, a.t, a.dt, a.inliers, a.tracks, a.status, a.message, a.disparity_offset) == \
            (b.index, b.t, b.dt, b.inliers, b.tracks, b.status, b.message, b.disparity_offset)
        np.testing.assert_array_equal(a.angles, b.angles)
        np.testing.assert_array_equal(a.T, b.T)
    np.testing.assert_array_equal(motions[1].R_pnp, back[1].R_pnp)
    # a file written before the disparity offset existed reads with the offset 0
    z = dict(np.load(tmp_path / "motions.npz"))
    del z["disparity_offset"]
    np.savez(tmp_path / "old.npz", **z)
    assert [m.disparity_offset for m in load_motions(tmp_path / "old.npz")] == [0.0, 0.0, 0.0]


def test_kitti_and_tum_pose_files_read_back(tmp_path):
    rng = np.random.default_rng(8)
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(5, 3))).as_matrix()
    T[:, :3, 3] = rng.normal(size=(5, 3)) * 100
    t = 0.1 * np.arange(5)
    P, times, lines = read_pose_file(write_kitti_poses(tmp_path / "p.txt", T), "kitti")
    assert times is None and list(lines) == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(P, T, rtol=1e-8, atol=1e-7)  # %.9e
    Q, times, lines = read_pose_file(write_tum_poses(tmp_path / "p.tum", t, T), "tum")
    assert list(lines) == [2, 3, 4, 5, 6]  # after the header comment
    np.testing.assert_allclose(times, t)
    np.testing.assert_allclose(Q, T, atol=1e-7)  # %.9f
