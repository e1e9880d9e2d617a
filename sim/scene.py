"""The render model: static scenery (merged meshes per map tile and material), lights, the stereo rig
on a mocap body, and mocap bodies for moving cars. It carries no physics; the car is simulated in its
own model (``sim.vehicle``) and only its pose is copied here each frame.

Coordinates of a render model are world (ENU) coordinates minus ``origin``, so that float32 vertex
and camera positions stay precise on long routes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sim.gl import mujoco
from sim.meshgen import MeshBuilder
from sim.rig import RigSpec
from sim.textures import TextureSpec

#: Map tiles are squares of this size (metres); a tile key is (ix, iy) = floor(xy / TILE_M).
TILE_M = 40.0


@dataclass(frozen=True)
class Material:
    texture: str | None = None
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    specular: float = 0.1
    shininess: float = 0.2


PAINT = {
    "paint_white": (0.85, 0.85, 0.85, 1.0),
    "paint_black": (0.08, 0.08, 0.09, 1.0),
    "paint_silver": (0.55, 0.57, 0.6, 1.0),
    "paint_red": (0.6, 0.08, 0.07, 1.0),
    "paint_blue": (0.1, 0.2, 0.5, 1.0),
    "paint_green": (0.15, 0.35, 0.2, 1.0),
}

MATERIALS: dict[str, Material] = {
    "asphalt": Material("asphalt", specular=0.05),
    "marking": Material(None, (0.9, 0.9, 0.88, 1.0), specular=0.05),
    "paving": Material("paving", specular=0.05),
    "curb": Material("curb", specular=0.05),
    "grass": Material("grass", specular=0.0),
    "ground": Material("grass", specular=0.0),
    "hedge": Material("hedge", specular=0.0),
    "crown": Material("crown", specular=0.0),
    "bark": Material("bark", specular=0.0),
    "fence": Material("fence", specular=0.05),
    "roof_red": Material("roof_red", specular=0.1),
    "roof_grey": Material("roof_grey", specular=0.1),
    "door": Material("door", specular=0.1),
    "garage": Material("garage", specular=0.1),
    "facade_brick_red": Material("facade_brick_red", specular=0.05),
    "facade_brick_yellow": Material("facade_brick_yellow", specular=0.05),
    "facade_plaster_white": Material("facade_plaster_white", specular=0.05),
    "facade_plaster_ochre": Material("facade_plaster_ochre", specular=0.05),
    "facade_siding_blue": Material("facade_siding_blue", specular=0.05),
    "facade_siding_green": Material("facade_siding_green", specular=0.05),
    "metal": Material(None, (0.33, 0.35, 0.38, 1.0), specular=0.3, shininess=0.5),
    "glass": Material(None, (0.07, 0.09, 0.11, 1.0), specular=0.6, shininess=0.8),
    "tyre": Material(None, (0.04, 0.04, 0.04, 1.0), specular=0.05),
    "bin": Material(None, (0.18, 0.3, 0.2, 1.0), specular=0.1),
    "roof_flat": Material(None, (0.3, 0.3, 0.32, 1.0), specular=0.05),
    **{k: Material(None, v, specular=0.5, shininess=0.6) for k, v in PAINT.items()},
}

#: fog colour; the sky itself is filled in after rendering (see ``sim.render``)
SKY_RGBA = (0.78, 0.84, 0.92, 1.0)

#: Draw order of materials: what hides the most goes first, so that the depth test rejects the
#: fragments of the road and the ground behind it before they are shaded (software renderers
#: test depth early); the large flat surfaces go last.
_LAST = ("curb", "paving", "marking", "asphalt", "grass", "ground")


def draw_rank(material: str) -> int:
    return _LAST.index(material) + 1 if material in _LAST else 0


@dataclass
class SceneOptions:
    """Visual settings of a render model."""

    zfar: float = 110.0  # metres; tiles beyond it are culled and fog reaches full strength there
    znear: float = 0.1
    fog_start: float = 70.0
    sun_dir: tuple[float, float, float] = (-0.45, 0.35, -0.82)  # direction the sunlight travels
    sun_diffuse: float = 0.62
    ambient: float = 0.38
    moving_cars: int = 0
    #: cast shadows of the sun (MuJoCo's shadow map; off by default: on llvmpipe a shadow pass per camera
    #: costs about as much as the image). The renderer moves the sun's shadow box with the car in steps
    #: (sim.render.SUN_STEP_M), so the map's texels stay fixed on the surfaces between steps.
    shadows: bool = False
    shadow_size: int = 1024  # texels of the shadow map
    shadow_clip: float = 30.0  # metres around the car the shadow map covers


@dataclass
class RenderWorld:
    """A compiled render model and what the renderer needs to drive it."""

    model: mujoco.MjModel
    data: mujoco.MjData
    origin: np.ndarray  # world ENU position of the model's (0, 0, 0)
    tile_keys: list[tuple[int, int]]
    tile_center: np.ndarray  # (T, 2) in model coordinates
    tile_radius: np.ndarray  # (T,)
    geom_ids: np.ndarray  # (G,) culled geoms
    geom_tile: np.ndarray  # (G,) index into tile_keys
    geom_alpha: np.ndarray = field(default_factory=lambda: np.zeros(0))  # their original alpha
    rig_mocap: int = 0
    cam_ids: tuple[int, int] = (0, 1)
    car_mocaps: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.geom_alpha = self.model.geom_rgba[self.geom_ids, 3].copy()

    def covers(self, xy_world: np.ndarray, radius: float) -> bool:
        """True when every tile within ``radius`` of a world point is part of this model."""
        have = set(self.tile_keys)
        return all(k in have for k in tiles_within(np.asarray(xy_world)[:2], radius))


def tile_key(xy: np.ndarray) -> tuple[int, int]:
    return (int(np.floor(xy[0] / TILE_M)), int(np.floor(xy[1] / TILE_M)))


def tiles_within(xy: np.ndarray, radius: float) -> list[tuple[int, int]]:
    """Keys of the tiles whose square comes within ``radius`` of ``xy``."""
    lo = np.floor((np.asarray(xy) - radius) / TILE_M).astype(int)
    hi = np.floor((np.asarray(xy) + radius) / TILE_M).astype(int)
    out = []
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            cx = np.clip(xy[0], ix * TILE_M, (ix + 1) * TILE_M)
            cy = np.clip(xy[1], iy * TILE_M, (iy + 1) * TILE_M)
            if (cx - xy[0]) ** 2 + (cy - xy[1]) ** 2 <= radius**2:
                out.append((ix, iy))
    return out


def _add_assets(spec: mujoco.MjSpec, textures: Mapping[str, TextureSpec]) -> None:
    for name, tex in textures.items():
        spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(tex.path))
    for name, mat in MATERIALS.items():
        m = spec.add_material(name=name, rgba=list(mat.rgba), specular=mat.specular, shininess=mat.shininess)
        m.reflectance = 0.0
        if mat.texture is not None:
            m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = mat.texture


def _visual(spec: mujoco.MjSpec, rig: RigSpec, opt: SceneOptions) -> None:
    spec.stat.extent = 1.0  # so that znear/zfar/fog below are metres
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.visual.map.znear = opt.znear
    spec.visual.map.zfar = opt.zfar
    spec.visual.map.fogstart = opt.fog_start
    spec.visual.map.fogend = opt.zfar
    spec.visual.map.haze = 0.0
    spec.visual.rgba.fog = list(SKY_RGBA)
    spec.visual.global_.offwidth = rig.width
    spec.visual.global_.offheight = rig.height
    spec.visual.quality.offsamples = 0  # no multisampling: 4x costs 3-4x the time on a software renderer
    spec.visual.quality.shadowsize = 0
    spec.visual.headlight.active = 1
    spec.visual.headlight.ambient = [opt.ambient] * 3
    spec.visual.headlight.diffuse = [0.12] * 3
    spec.visual.headlight.specular = [0.0] * 3


def _add_mesh_geom(spec: mujoco.MjSpec, name: str, material: str, mesh: MeshBuilder, origin: np.ndarray) -> None:
    v, n, uv, f = mesh.arrays()
    m = spec.add_mesh(name=name)
    m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open surfaces have no volume
    m.uservert = (v - origin).reshape(-1).astype(np.float32)
    m.usernormal = n.reshape(-1).astype(np.float32)
    m.usertexcoord = uv.reshape(-1).astype(np.float32)
    m.userface = f.reshape(-1).astype(np.int32)
    spec.worldbody.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=material, contype=0, conaffinity=0, group=1
    )


def _add_rig(spec: mujoco.MjSpec, rig: RigSpec) -> None:
    body = spec.worldbody.add_body(name="rig", mocap=True)
    quat = rig.mujoco_quat()
    for k, p in enumerate((rig.p_veh_cam0, rig.p_veh_cam1)):
        cam = body.add_camera(name=f"cam{k}", pos=list(p), quat=list(quat), fovy=rig.fovy_deg)
        if rig.principal_point is not None:  # MuJoCo's intrinsic camera: focal length and principal point in pixels
            cam.resolution = [rig.width, rig.height]
            cam.sensor_size = [rig.width * 1e-5, rig.height * 1e-5]  # any size: focal_pixel and resolution fix K
            cam.focal_pixel = [rig.fx, rig.fy]
            cam.principal_pixel = list(rig.principal_offset_px)


def build_render_world(
    tiles: Mapping[tuple[int, int], Mapping[str, MeshBuilder]],
    textures: Mapping[str, TextureSpec],
    rig: RigSpec,
    origin: np.ndarray,
    ground_z: float | None = None,
    options: SceneOptions | None = None,
    car_meshes: Mapping[str, MeshBuilder] | None = None,
) -> RenderWorld:
    """Compile the render model for ``tiles`` (world coordinates) around ``origin``.

    ``ground_z`` is the height of an infinite grass plane (None: no plane, the tiles carry terrain).
    ``car_meshes`` (material -> mesh, in the car's own frame) is instanced ``options.moving_cars`` times.
    """
    opt = options or SceneOptions()
    origin = np.asarray(origin, dtype=float)
    spec = mujoco.MjSpec()
    spec.modelname = "stereovo_render"
    _visual(spec, rig, opt)
    _add_assets(spec, textures)
    spec.worldbody.add_light(
        name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=list(opt.sun_dir), castshadow=bool(opt.shadows),
        diffuse=[opt.sun_diffuse] * 3, ambient=[0.0] * 3, specular=[0.15] * 3,
    )  # fmt: skip
    if ground_z is not None:
        spec.worldbody.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=[0, 0, ground_z - origin[2]],
            material="ground", contype=0, conaffinity=0,
        )  # fmt: skip
    _add_rig(spec, rig)
    if opt.shadows:
        spec.visual.quality.shadowsize = int(opt.shadow_size)
        spec.visual.map.shadowclip = float(opt.shadow_clip)  # stat.extent is 1: metres
    car_mocaps_names = []
    if car_meshes and opt.moving_cars > 0:
        for k in range(opt.moving_cars):
            body = spec.worldbody.add_body(name=f"traffic{k}", mocap=True, pos=[0, 0, -100])
            for mat, mesh in car_meshes.items():
                mname = f"traffic{k}_{mat}"
                v, n, uv, f = mesh.arrays()
                m = spec.add_mesh(name=mname)
                m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                m.uservert, m.usernormal = v.reshape(-1).astype(np.float32), n.reshape(-1).astype(np.float32)
                m.usertexcoord, m.userface = uv.reshape(-1).astype(np.float32), f.reshape(-1).astype(np.int32)
                paint = list(PAINT)[k % len(PAINT)] if mat == "paint" else mat
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname, material=paint, contype=0, conaffinity=0)
            car_mocaps_names.append(f"traffic{k}")
    keys = sorted(tiles)
    centers, radii, geom_names, geom_tile = [], [], [], []
    order = sorted(
        ((draw_rank(mat), ti, mat) for ti, key in enumerate(keys) for mat, mesh in tiles[key].items() if not mesh.empty())
    )
    for _, ti, mat in order:
        key = keys[ti]
        name = f"t{key[0]}_{key[1]}_{mat}"
        _add_mesh_geom(spec, name, mat, tiles[key][mat], origin)
        geom_names.append(name)
        geom_tile.append(ti)
    for key in keys:
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for mesh in tiles[key].values():
            if mesh.empty():
                continue
            v = np.concatenate(mesh.verts)
            lo, hi = np.minimum(lo, v.min(axis=0)), np.maximum(hi, v.max(axis=0))
        if np.all(np.isfinite(lo)):
            c = 0.5 * (lo + hi)
            centers.append(c[:2] - origin[:2])
            radii.append(0.5 * float(np.linalg.norm(hi[:2] - lo[:2])))
        else:
            centers.append((np.array(key) + 0.5) * TILE_M - origin[:2])
            radii.append(0.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    geom_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in geom_names], dtype=int)
    rig_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "rig")
    cams = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, f"cam{k}") for k in range(2))
    car_mocaps = [int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)]) for n in car_mocaps_names]
    return RenderWorld(
        model=model, data=data, origin=origin, tile_keys=keys,
        tile_center=np.array(centers).reshape(-1, 2), tile_radius=np.array(radii),
        geom_ids=geom_ids, geom_tile=np.array(geom_tile, dtype=int),
        rig_mocap=int(model.body_mocapid[rig_body]), cam_ids=cams, car_mocaps=car_mocaps,
    )  # fmt: skip
