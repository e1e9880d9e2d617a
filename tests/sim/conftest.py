"""Fixtures of the testbench tests: scenario paths and small simulated drives."""

from __future__ import annotations

from pathlib import Path

import pytest

import sim.gl  # noqa: F401  (picks MuJoCo's GL backend before anything imports mujoco)

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"
SHORT = ("straight_200m", "turn_90", "s_curve", "roundabout", "stop_and_go", "u_turn", "hill", "misaligned_mount")


@pytest.fixture(scope="session")
def scenarios_dir() -> Path:
    return SCENARIOS


def scenario_path(name: str) -> Path:
    return SCENARIOS / f"{name}.toml"
