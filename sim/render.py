"""Off-screen stereo rendering of a render model with MuJoCo's OpenGL renderer (EGL or OSMesa).

The two cameras are drawn one after the other into a framebuffer of exactly one image: MuJoCo
clears its viewport with a scissor, and Mesa's llvmpipe clears a whole framebuffer far faster than
a part of one (measured: 2.4 ms against 6.4 ms per 1384x1032 image). Static scenery outside the view
(by map tile) is hidden for the frame by zeroing its alpha, which MuJoCo's scene builder skips.
Shadows, reflections, skybox, haze and multisampling are off: on a software renderer each of them
costs a full extra pass or more.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from sim.gl import mujoco
from sim.rig import RigSpec
from sim.scene import SKY_RGBA, RenderWorld

try:  # PyOpenGL comes with mujoco's EGL/OSMesa backends; without it textures keep MuJoCo's filter
    from OpenGL import GL
except ImportError:  # pragma: no cover
    GL = None

#: texture minification filters by name (MuJoCo's own is trilinear, "linear_mipmap_linear")
MIN_FILTERS = {
    "linear_mipmap_linear": 0x2703,
    "linear_mipmap_nearest": 0x2701,
    "nearest_mipmap_nearest": 0x2700,
}


#: the sun's shadow box follows the car in steps of this many metres (a box that moved every frame
#: would slide the shadow map's texels, and their aliasing, over the surfaces: flicker VO would track)
SUN_STEP_M = 10.0
#: the sun (a directional light) stands this far up-sun of the box's centre
SUN_DISTANCE_M = 60.0


class StereoRenderer:
    """Renders grey stereo pairs (and, on request, camera-0 depth) of a ``RenderWorld``."""

    def __init__(self, rig: RigSpec, min_filter: str = "linear_mipmap_nearest", max_geom: int = 20000):
        self.rig = rig
        self.W, self.H = rig.width, rig.height
        self.min_filter = min_filter
        self.max_geom = max_geom
        self.ctx = mujoco.GLContext(self.W, self.H)
        self.ctx.make_current()
        self.world: RenderWorld | None = None
        self.shadows = False
        self.con: mujoco.MjrContext | None = None
        self.scn: mujoco.MjvScene | None = None
        self.vopt = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.rgb = np.empty((2, self.H, self.W, 3), np.uint8)
        self.rect = mujoco.MjrRect(0, 0, self.W, self.H)
        self.half_hfov = rig.half_hfov
        self.sky = self._sky_image()
        self.gl_renderer = ""
        if GL is not None:
            try:
                self.gl_renderer = GL.glGetString(GL.GL_RENDERER).decode()
            except Exception:  # noqa: BLE001 - informational only
                self.gl_renderer = "unknown"

    # ---- model ------------------------------------------------------------------------------
    def load(self, world: RenderWorld) -> None:
        """Make ``world`` the model to render (uploads its meshes and textures)."""
        self.ctx.make_current()
        if self.con is not None:
            self.con.free()
        self.world = world
        self.con = mujoco.MjrContext(world.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self.con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._set_texture_filter()
        self.scn = mujoco.MjvScene(world.model, self.max_geom)
        flags = self.scn.flags
        self.shadows = bool(world.model.vis.quality.shadowsize > 0 and world.model.nlight and world.model.light_castshadow[0])
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.shadows)  # SceneOptions.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        flags[mujoco.mjtRndFlag.mjRND_HAZE] = 0
        flags[mujoco.mjtRndFlag.mjRND_FOG] = 1

    def _set_texture_filter(self) -> None:
        if GL is None or self.min_filter == "linear_mipmap_linear":
            return
        for tid in self.con.texture[: self.world.model.ntex]:
            GL.glBindTexture(GL.GL_TEXTURE_2D, int(tid))
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, MIN_FILTERS[self.min_filter])
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)

    # ---- per frame --------------------------------------------------------------------------
    def set_rig_pose(self, p_world: np.ndarray, R_world_veh: np.ndarray) -> None:
        """Place the rig (vehicle frame) at world position ``p_world`` with orientation ``R_world_veh``."""
        w = self.world
        w.data.mocap_pos[w.rig_mocap] = np.asarray(p_world) - w.origin
        x, y, z, qw = Rotation.from_matrix(R_world_veh).as_quat()
        w.data.mocap_quat[w.rig_mocap] = [qw, x, y, z]
        if self.shadows:  # the sun's shadow box centred near the car, on a fixed grid of the world
            d = w.model.light_dir[0] / np.linalg.norm(w.model.light_dir[0])
            centre = np.r_[np.round(np.asarray(p_world[:2]) / SUN_STEP_M) * SUN_STEP_M, p_world[2]]
            w.model.light_pos[0] = centre - w.origin - SUN_DISTANCE_M * d

    def set_car(self, k: int, p_world: np.ndarray, yaw: float) -> None:
        w = self.world
        w.data.mocap_pos[w.car_mocaps[k]] = np.asarray(p_world) - w.origin
        w.data.mocap_quat[w.car_mocaps[k]] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]

    def update(self) -> None:
        """Kinematics of the render model after poses were set, then hide tiles outside the view."""
        w = self.world
        mujoco.mj_kinematics(w.model, w.data)
        mujoco.mj_camlight(w.model, w.data)
        self._cull()

    def camera_pose(self, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """World position and orientation (MuJoCo camera convention) of camera ``k`` as rendered."""
        w = self.world
        cid = w.cam_ids[k]
        return w.data.cam_xpos[cid] + w.origin, w.data.cam_xmat[cid].reshape(3, 3).copy()

    def visible_tiles(self) -> np.ndarray:
        """Boolean per tile: its bounding circle meets the horizontal view wedge within zfar."""
        w = self.world
        cid = w.cam_ids[0]
        p = w.data.cam_xpos[cid][:2]
        fwd = -w.data.cam_xmat[cid].reshape(3, 3)[:2, 2]
        heading = math.atan2(fwd[1], fwd[0])
        d = w.tile_center - p
        dist = np.hypot(d[:, 0], d[:, 1])
        r = w.tile_radius + self.rig.baseline
        zfar = w.model.vis.map.zfar
        ang = np.abs((np.arctan2(d[:, 1], d[:, 0]) - heading + np.pi) % (2 * np.pi) - np.pi)
        slack = np.arcsin(np.clip(r / np.maximum(dist, 1e-9), 0.0, 1.0))
        return (dist <= zfar + r) & ((dist <= r) | (ang <= self.half_hfov + slack + math.radians(3.0)))

    def _cull(self) -> None:
        w = self.world
        if len(w.geom_ids) == 0:
            return
        vis = self.visible_tiles()[w.geom_tile]
        w.model.geom_rgba[w.geom_ids, 3] = np.where(vis, w.geom_alpha, 0.0)

    def _scene(self, k: int) -> None:
        self.cam.fixedcamid = self.world.cam_ids[k]
        mujoco.mjv_updateScene(self.world.model, self.world.data, self.vopt, None, self.cam, mujoco.mjtCatBit.mjCAT_ALL, self.scn)

    def render_pair(self) -> tuple[np.ndarray, np.ndarray]:
        """The grey (H, W) uint8 left and right images at the current poses."""
        self.ctx.make_current()
        self._scene(0)
        mujoco.mjr_render(self.rect, self.scn, self.con)
        mujoco.mjr_readPixels(self.rgb[0], None, self.rect, self.con)
        self.cam.fixedcamid = self.world.cam_ids[1]
        mujoco.mjv_updateCamera(self.world.model, self.world.data, self.cam, self.scn)
        mujoco.mjr_render(self.rect, self.scn, self.con)
        mujoco.mjr_readPixels(self.rgb[1], None, self.rect, self.con)
        out = []
        for k in range(2):
            grey = cv2.flip(cv2.cvtColor(self.rgb[k], cv2.COLOR_RGB2GRAY), 0)  # OpenGL rows run bottom-up
            self._fill_sky(grey)
            out.append(grey)
        return out[0], out[1]

    def _sky_image(self) -> np.ndarray:
        """A featureless sky, a little brighter towards the horizon, for both halves of the buffer."""
        v = np.linspace(0.0, 1.0, self.H)[:, None]
        base = 255.0 * (0.299 * SKY_RGBA[0] + 0.587 * SKY_RGBA[1] + 0.114 * SKY_RGBA[2])
        col = np.clip(base * (0.93 + 0.07 * v), 1, 255).astype(np.uint8)
        return np.ascontiguousarray(np.broadcast_to(col, (self.H, self.W)))

    def _fill_sky(self, grey: np.ndarray) -> None:
        """MuJoCo clears to black and draws no sky without a skybox (a costly extra pass here):
        pixels no geometry covered stay exactly 0, while every lit surface has at least the ambient
        light on a material of at least 0.04 (checked by a test), so 0 marks the background."""
        mask = cv2.compare(grey, 0, cv2.CMP_EQ)
        cv2.copyTo(self.sky, mask, grey)

    def render_depth(self, k: int = 0) -> np.ndarray:
        """Metric depth (distance along the optical axis, metres) seen by camera ``k``; inf where empty."""
        self.ctx.make_current()
        self._scene(k)
        mujoco.mjr_render(self.rect, self.scn, self.con)
        z = np.empty((self.H, self.W), np.float32)
        mujoco.mjr_readPixels(None, z, self.rect, self.con)
        z = np.flipud(z).astype(np.float64)
        near = self.world.model.vis.map.znear * self.world.model.stat.extent
        far = self.world.model.vis.map.zfar * self.world.model.stat.extent
        # MuJoCo renders with reversed Z (depth 1 at the near plane, 0 at the far plane):
        # d = near (far - z) / (z (far - near)) solved for the metric distance z.
        depth = near * far / (near + z * (far - near))
        depth[z <= 0.0] = np.inf
        return depth

    def close(self) -> None:
        if self.con is not None:
            self.ctx.make_current()
            self.con.free()
            self.con = None
        if self.ctx is not None:
            self.ctx.free()
            self.ctx = None
