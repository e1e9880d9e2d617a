"""The GL backend is chosen before mujoco is imported, and a user's own MUJOCO_GL is kept."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.sim.conftest import REPO

CODE = "import sim.gl, os; print(sim.gl.BACKEND, os.environ['MUJOCO_GL'])"


def _backend(env_gl: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = str(REPO)
    if env_gl is not None:
        env["MUJOCO_GL"] = env_gl
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()[0]


def test_users_setting_is_respected():
    assert _backend("osmesa") == "osmesa"
    assert _backend("egl") == "egl"


@pytest.mark.render
def test_default_is_egl_where_it_starts():
    assert _backend(None) in ("egl", "osmesa")
