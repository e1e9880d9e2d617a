"""Render models over a window of the world around the car, rebuilt as it moves on.

The world is cut into square cells of ``CELL_M``; the render model for a cell holds every map tile
within reach of the view from anywhere in the cell (cell half-diagonal + zfar + margin). Which model
renders a frame therefore depends only on the car's position at that frame, never on the history of
the run, so a resumed run renders bit-identical frames. Memory stays bounded by the window, not by
the route's length. The last two models are kept, for cars that hover near a cell border.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from sim import props
from sim.rig import RigSpec
from sim.scene import TILE_M, RenderWorld, SceneOptions, build_render_world, tiles_within
from sim.textures import TextureSpec
from sim.world import World

CELL_M = 80.0


class RenderWindows:
    """``get(xy)`` returns the render model for the cell containing world point ``xy``."""

    def __init__(self, world: World, textures: dict[str, TextureSpec], rig: RigSpec, options: SceneOptions, keep: int = 2):
        self.world = world
        self.textures = textures
        self.rig = rig
        self.options = options
        self.keep = keep
        self.radius = CELL_M / math.sqrt(2.0) + options.zfar + TILE_M * 0.25
        self._models: OrderedDict[tuple[int, int], RenderWorld] = OrderedDict()
        self.builds = 0
        self._car = props.car_local("paint")

    @staticmethod
    def cell(xy: np.ndarray) -> tuple[int, int]:
        return (int(math.floor(xy[0] / CELL_M)), int(math.floor(xy[1] / CELL_M)))

    def get(self, xy: np.ndarray) -> RenderWorld:
        c = self.cell(xy)
        if c in self._models:
            self._models.move_to_end(c)
            return self._models[c]
        center = (np.array(c, dtype=float) + 0.5) * CELL_M
        keys = [k for k in tiles_within(center, self.radius) if k in self.world.items]
        tiles = {k: self.world.tile_meshes(k) for k in keys}
        z0 = float(self.world.height(center[None, :])[0])
        rw = build_render_world(
            tiles, self.textures, self.rig, origin=np.array([center[0], center[1], z0]), options=self.options,
            car_meshes=self._car if self.options.moving_cars else None,
        )  # fmt: skip
        self.builds += 1
        self._models[c] = rw
        while len(self._models) > self.keep:
            self._models.popitem(last=False)
        return rw


def release_free_memory() -> None:
    """Hand memory freed by a dropped render model back to the system (glibc keeps it otherwise,
    fragmented, and the process would look as if it grew with every rebuild). No-op elsewhere."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def texture_cache(out: Path) -> Path:
    """Where generated textures are kept (generated once, then reused by every drive):
    ``$STEREOVO_SIM_CACHE``, else ``$XDG_CACHE_HOME/stereovo/textures`` (``~/.cache``), else
    beside the drives in ``<out>/.sim_cache/textures`` when the home cache is not writable."""
    env = os.environ.get("STEREOVO_SIM_CACHE")
    if env:
        return Path(env) / "textures"
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "stereovo" / "textures"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    return Path(out) / ".sim_cache" / "textures"
