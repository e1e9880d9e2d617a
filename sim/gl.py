"""Choose MuJoCo's off-screen OpenGL backend before ``mujoco`` is imported, then import it.

MuJoCo reads ``MUJOCO_GL`` once, when the package is first imported, so every module of ``sim``
imports mujoco through here (``from sim.gl import mujoco``). A user's own ``MUJOCO_GL`` is respected.
Otherwise EGL is tried (Mesa's llvmpipe on a machine without a GPU, the vendor driver with one) in a
short subprocess, because a failed EGL start cannot be undone inside this process; OSMesa is the
fallback.
"""

from __future__ import annotations

import os
import subprocess
import sys

_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"


def _egl_works(timeout_s: float = 60.0) -> bool:
    env = dict(os.environ, MUJOCO_GL="egl")
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return res.returncode == 0


def choose_backend() -> str:
    """Set ``MUJOCO_GL`` (unless the user did, or mujoco is already imported) and return it."""
    if "mujoco" not in sys.modules and not os.environ.get("MUJOCO_GL"):
        os.environ["MUJOCO_GL"] = "egl" if _egl_works() else "osmesa"
    return os.environ.get("MUJOCO_GL", "")


BACKEND = choose_backend()

import mujoco  # noqa: E402  (must follow the backend choice)

__all__ = ["BACKEND", "choose_backend", "mujoco"]
