"""The world is feature-rich enough for VO, measured as the issue states it: in the median frame at
1384x1032, at least 300 Shi-Tomasi corners (OpenCV, quality 0.01) over at least 60 % of the cells of
an 8x6 grid. A plain grey ground with a few boxes must fail the same measure."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.meshgen import MeshBuilder
from sim.render import StereoRenderer
from sim.rig import RigSpec
from sim.scenario import load_scenario
from sim.scene import SceneOptions, build_render_world
from sim.textures import ensure_textures
from sim.windows import RenderWindows, texture_cache
from sim.world import World
from tests.sim.conftest import scenario_path

pytestmark = pytest.mark.render


def corner_stats(img: np.ndarray) -> tuple[int, float]:
    """Shi-Tomasi corners (OpenCV defaults: block size 3, no Harris; quality 0.01, 10 px apart) and
    the fraction of the 8x6 grid cells holding at least one."""
    pts = cv2.goodFeaturesToTrack(img, maxCorners=0, qualityLevel=0.01, minDistance=10)
    if pts is None:
        return 0, 0.0
    h, w = img.shape
    cells = {(int(x * 8 // w), int(y * 6 // h)) for x, y in pts[:, 0]}
    return len(pts), len(cells) / 48.0


def rich_enough(images: list[np.ndarray]) -> tuple[bool, float, float]:
    stats = np.array([corner_stats(im) for im in images])
    med_n, med_cover = float(np.median(stats[:, 0])), float(np.median(stats[:, 1]))
    return med_n >= 300 and med_cover >= 0.6, med_n, med_cover


@pytest.fixture(scope="module")
def renderer():
    r = StereoRenderer(RigSpec())
    yield r
    r.close()


def test_residential_frames_are_feature_rich(renderer, tmp_path):
    textures = ensure_textures(texture_cache(tmp_path))
    images = []
    for name, fractions in (("turn_90", (0.2, 0.45, 0.7)), ("roundabout", (0.4, 0.5)), ("u_turn", (0.45, 0.5)), ("s_curve", (0.3,)), ("stop_and_go", (0.5,))):
        sc = load_scenario(scenario_path(name))
        route, _, _, _ = sc.build()
        windows = RenderWindows(World(route, sc.world, sc.seed), textures, renderer.rig, SceneOptions())
        for f in fractions:
            i = int(route.index_at(f * route.length))
            p = np.r_[route.xy[i], route.z[i] + 0.31]
            rw = windows.get(p[:2])
            if renderer.world is not rw:
                renderer.load(rw)
            renderer.set_rig_pose(p, Rotation.from_euler("z", route.heading[i]).as_matrix())
            renderer.update()
            images.append(renderer.render_pair()[0])
    ok, n, cover = rich_enough(images)
    print(f"median frame: {n:.0f} corners over {cover:.0%} of the grid cells")
    assert ok, f"median frame has {n:.0f} corners over {cover:.0%} of the cells"


def test_plain_ground_with_boxes_fails_the_measure(renderer, tmp_path):
    """Mutation: what the issue calls not good enough must not pass this test's measure."""
    textures = ensure_textures(texture_cache(tmp_path))
    mb = {"roof_flat": MeshBuilder(), "metal": MeshBuilder()}
    left = np.array([[x, 60.0, 0.0] for x in np.linspace(-20, 150, 10)])
    mb["roof_flat"].ribbon(left, left * [1, 0, 1] + [0, -60, 0], left[:, :2], left[:, :2])
    for x, y in ((20, 6), (35, -7), (60, 8)):
        mb["metal"].box(np.array([x, y, 1.0]), np.array([1.0, 1.0, 1.0]), 0.3, (1, 1))
    renderer.load(build_render_world({(0, 0): mb}, textures, renderer.rig, origin=np.zeros(3), options=SceneOptions()))
    images = []
    for x in (0.0, 10.0, 20.0):
        renderer.set_rig_pose(np.array([x, 0.0, 0.31]), np.eye(3))
        renderer.update()
        images.append(renderer.render_pair()[0])
    assert not rich_enough(images)[0]
