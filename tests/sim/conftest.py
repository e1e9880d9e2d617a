"""Fixtures of the testbench tests: scenario paths and small simulated drives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import sim.gl  # noqa: F401  (picks MuJoCo's GL backend before anything imports mujoco)

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"
SHORT = ("straight_200m", "turn_90", "s_curve", "roundabout", "stop_and_go", "u_turn", "hill", "misaligned_mount")


@pytest.fixture(scope="session", autouse=True)
def _texture_cache(tmp_path_factory):
    """One texture cache for the whole session (generated once), outside the user's home."""
    old = os.environ.get("STEREOVO_SIM_CACHE")
    os.environ["STEREOVO_SIM_CACHE"] = str(tmp_path_factory.mktemp("sim_cache"))
    yield
    if old is None:
        os.environ.pop("STEREOVO_SIM_CACHE", None)
    else:
        os.environ["STEREOVO_SIM_CACHE"] = old


@pytest.fixture(scope="session")
def scenarios_dir() -> Path:
    return SCENARIOS


def scenario_path(name: str) -> Path:
    return SCENARIOS / f"{name}.toml"
