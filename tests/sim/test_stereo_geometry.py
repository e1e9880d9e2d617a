"""The rendered pair is geometrically true: triangulation with the written calibration agrees with
MuJoCo's depth buffer, and depth pixels back-projected with the written intrinsics land on the
surfaces they show (which pins the principal point and the pixel-centre convention)."""

from __future__ import annotations


import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.gl import mujoco
from sim.kitti_writer import write_calibration
from sim.meshgen import MeshBuilder
from sim.render import StereoRenderer
from sim.rig import RigSpec
from sim.scene import SceneOptions, build_render_world
from sim.scenario import load_scenario
from sim.textures import ensure_textures
from sim.windows import RenderWindows
from sim.world import World
from stereovo.datasets.kitti_raw import read_rig
from tests.sim.conftest import scenario_path

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def textures(tmp_path_factory):
    return ensure_textures(tmp_path_factory.mktemp("textures"))


@pytest.fixture(scope="module")
def renderer():
    r = StereoRenderer(RigSpec())
    yield r
    r.close()


def _pose_on_route(route, s: float) -> tuple[np.ndarray, np.ndarray]:
    i = int(route.index_at(s))
    return np.r_[route.xy[i], route.z[i] + 0.31], Rotation.from_euler("z", route.heading[i]).as_matrix()


def _scenario_frames(renderer, textures, name: str, stations: list[float]):
    sc = load_scenario(scenario_path(name))
    route, _, _, _ = sc.build()
    world = World(route, sc.world, sc.seed)
    windows = RenderWindows(world, textures, renderer.rig, SceneOptions())
    for s in stations:
        p, R = _pose_on_route(route, s)
        rw = windows.get(p[:2])
        if renderer.world is not rw:
            renderer.load(rw)
        renderer.set_rig_pose(p, R)
        renderer.update()
        left, right = renderer.render_pair()
        yield left, right, renderer.render_depth(0)


def test_triangulated_depth_agrees_with_depth_buffer(tmp_path, renderer, textures):
    write_calibration(tmp_path, renderer.rig)
    rig = read_rig(tmp_path)  # the estimator's reader on the written calibration
    errors = []
    for name, stations in (("straight_200m", [30.0, 120.0]), ("turn_90", [60.0, 80.0]), ("roundabout", [95.0])):
        for left, right, depth in _scenario_frames(renderer, textures, name, stations):
            pts = cv2.goodFeaturesToTrack(left, 1500, 0.01, 8)
            p_r, st, _ = cv2.calcOpticalFlowPyrLK(left, right, pts, None, winSize=(21, 21), maxLevel=4)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(right, left, p_r, None, winSize=(21, 21), maxLevel=4)
            pl, pr = pts[:, 0], p_r[:, 0]
            ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back[:, 0] - pl, axis=1) < 0.2)
            ok &= np.abs(pr[:, 1] - pl[:, 1]) < 0.5  # rectified: same row
            ok &= pl[:, 0] - pr[:, 0] > 0.5
            X = rig.triangulate(pl[ok], pr[ok, 0])
            u, v = np.round(pl[ok]).astype(int).T
            z_buf = depth[v, u]
            near = np.isfinite(z_buf) & (z_buf < 30.0)
            errors.append(np.abs(X[near, 2] - z_buf[near]) / z_buf[near])
    err = np.concatenate(errors)
    assert len(err) > 1000, f"only {len(err)} stereo matches within 30 m"
    print(f"stereo matches within 30 m: {len(err)}, median relative depth error {np.median(err):.5f}")
    assert np.median(err) < 0.01, f"median relative depth error {np.median(err):.4f}"


def _wall_scene(textures, rig):
    """Flat ground at z = 0 and a long wall standing at y = -6 m, facing +y."""
    mb = {"asphalt": MeshBuilder(), "facade_plaster_white": MeshBuilder()}
    left = np.array([[x, 40.0, 0.0] for x in np.linspace(-20, 120, 15)])
    right = left * [1, 0, 1] + [0, -40.0, 0]
    mb["asphalt"].ribbon(left, right, left[:, :2] / 4, right[:, :2] / 4)
    mb["facade_plaster_white"].wall(np.array([120.0, -6.0, 0]), np.array([-20.0, -6.0, 0]), 0.0, 6.0, (2.6, 2.9))
    return build_render_world({(0, 0): mb}, textures, rig, origin=np.zeros(3), options=SceneOptions(zfar=200, fog_start=190))


def _backprojection_residuals(depth, rig, T_world_cam, u0, v0):
    v, u = np.mgrid[0 : rig.height, 0 : rig.width]
    z = depth
    ok = np.isfinite(z) & (z > 5.0) & (z < 25.0)
    X = np.stack([(u[ok] - u0) * z[ok] / rig.fx, (v[ok] - v0) * z[ok] / rig.fy, z[ok]], axis=1)
    W = X @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    on_wall = np.abs(W[:, 1] + 6.0) < 0.3
    ground = (np.abs(W[:, 2]) < 0.3) & ~on_wall
    wall = on_wall & (W[:, 2] > 0.3)
    return W[ground, 2], W[wall, 1] + 6.0, (v[ok][ground] > rig.v0).mean(), (u[ok][wall] > rig.u0).mean()


@pytest.mark.parametrize("rig", [RigSpec(), RigSpec(1242, 375, principal_point=(609.5593, 172.854))], ids=["centred", "kitti_rectified"])
def test_principal_point_and_pixel_centres(textures, rig):
    r = StereoRenderer(rig)
    try:
        r.load(_wall_scene(textures, rig))
        p, R = np.array([0.0, 0.0, 0.31]), Rotation.from_euler("z", 0.0).as_matrix()
        r.set_rig_pose(p, R)
        r.update()
        depth = r.render_depth(0)
    finally:
        r.close()
    T_world_veh = np.eye(4)
    T_world_veh[:3, :3], T_world_veh[:3, 3] = R, p
    T_world_cam = T_world_veh @ rig.T_veh_cam0
    dz, dy, ground_below, wall_right = _backprojection_residuals(depth, rig, T_world_cam, rig.u0, rig.v0)
    assert len(dz) > 10000 and len(dy) > 10000
    assert ground_below > 0.99 and wall_right > 0.99  # not flipped: ground below the centre, wall (y < 0) to the right
    assert np.sqrt(np.mean(dz**2)) < 2e-3, f"ground off by {np.sqrt(np.mean(dz**2)) * 1e3:.2f} mm (rms)"
    assert np.sqrt(np.mean(dy**2)) < 2e-3, f"wall off by {np.sqrt(np.mean(dy**2)) * 1e3:.2f} mm (rms)"
    # mutation: half a pixel off (pixel corners instead of centres) is visible at this tolerance
    dz_m, dy_m, _, _ = _backprojection_residuals(depth, rig, T_world_cam, rig.u0 + 0.5, rig.v0 + 0.5)
    assert np.sqrt(np.mean(dz_m**2)) > 3e-3 and np.sqrt(np.mean(dy_m**2)) > 3e-3


def test_lit_surfaces_are_never_black(renderer, textures):
    """The sky is filled where nothing was drawn (value 0): no lit surface may render as 0."""
    for _, _, _ in _scenario_frames(renderer, textures, "turn_90", [75.0]):
        mujoco.mjr_render(renderer.rect, renderer.scn, renderer.con)  # camera 0 again, without the sky fill
        mujoco.mjr_readPixels(renderer.rgb[0], None, renderer.rect, renderer.con)
        grey = cv2.flip(cv2.cvtColor(renderer.rgb[0], cv2.COLOR_RGB2GRAY), 0)
        depth = renderer.render_depth(0)
        drawn = np.isfinite(depth)
        assert drawn.mean() > 0.3
        assert grey[drawn].min() > 0
        assert (grey[~drawn] == 0).all()
