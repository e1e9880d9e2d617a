"""Shared fixtures: where the KITTI extracts are, and skips with a reason where they are not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def kitti_root() -> Path | None:
    """``$STEREOVO_KITTI`` or ``../shared/kitti`` beside the project, whichever exists."""
    env = os.environ.get("STEREOVO_KITTI")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared" / "kitti"]:
        if cand.is_dir():
            return cand
    return None


@pytest.fixture(scope="session")
def kitti() -> Path:
    root = kitti_root()
    if root is None:
        pytest.skip("KITTI extracts not found: set $STEREOVO_KITTI or place them at ../shared/kitti")
    return root


@pytest.fixture(scope="session")
def kitti_raw_drive(kitti) -> Path:
    d = kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0005_sync"
    if not d.is_dir():
        pytest.skip(f"KITTI raw extract {d} not found")
    return d


@pytest.fixture(scope="session")
def kitti_odometry_seq(kitti) -> Path:
    d = kitti / "odometry" / "sequences" / "00"
    if not d.is_dir():
        pytest.skip(f"KITTI odometry extract {d} not found")
    return d
