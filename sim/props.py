"""Mesh builders for the objects of a residential street: houses, garages, fences, hedges, trees,
parked cars, lamp posts and bins. Each takes its placement and a seed and appends triangles to the
per-material builders of its map tile (``out[material]``).
"""

from __future__ import annotations

import math
from collections.abc import MutableMapping

import numpy as np

from sim.meshgen import UP, MeshBuilder
from sim.textures import FACADE_TILE_M

Builders = MutableMapping[str, MeshBuilder]

FACADES = (
    "facade_brick_red",
    "facade_brick_yellow",
    "facade_plaster_white",
    "facade_plaster_ochre",
    "facade_siding_blue",
    "facade_siding_green",
)
ROOFS = ("roof_red", "roof_grey")
TILE = {  # texture tile sizes (metres) of the materials used below
    "facade": FACADE_TILE_M,
    "roof": (3.0, 3.0),
    "door": (1.2, 2.2),
    "garage": (2.6, 2.1),
    "fence": (2.0, 1.0),
    "hedge": (1.5, 1.5),
    "crown": (2.5, 2.5),
    "bark": (1.0, 2.0),
    "plain": (1.0, 1.0),
}


def _frame(center: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors along the object's x and y in the world, and its centre."""
    ex = np.array([math.cos(yaw), math.sin(yaw)])
    ey = np.array([-math.sin(yaw), math.cos(yaw)])
    return ex, ey, np.asarray(center, float)


def house(out: Builders, center: np.ndarray, yaw: float, width: float, depth: float, seed: int) -> None:
    """A gable-roofed house; its front (with the door) faces +y of its frame (the street)."""
    rng = np.random.default_rng(seed)
    ex, ey, c = _frame(center, yaw)
    z0 = float(c[2])
    storeys = int(rng.choice([1, 2, 2, 2]))
    wall_h = storeys * FACADE_TILE_M[1] + 0.3
    facade = FACADES[int(rng.integers(len(FACADES)))]
    roof = ROOFS[int(rng.integers(len(ROOFS)))]
    hw, hd = width / 2, depth / 2
    xy = [c[:2] + sx * hw * ex + sy * hd * ey for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    fb = out.setdefault(facade, MeshBuilder())
    bay = FACADE_TILE_M[0]
    for k in range(4):  # counter-clockwise: the outside is on the right of a->b
        a, b = xy[k], xy[(k + 1) % 4]
        length = float(np.linalg.norm(b - a))
        u0 = -0.5 * (length % bay)  # centre the window bays on the wall
        fb.wall(a, b, z0 - 0.3, z0 + wall_h, TILE["facade"], u0=u0, v0=-0.3)
    # gables on the two short ends (ridge along the width, parallel to the street)
    pitch = math.radians(rng.uniform(28.0, 42.0))
    ridge_h = hd * math.tan(pitch)
    zt = z0 + wall_h
    for a, b in ((xy[1], xy[2]), (xy[3], xy[0])):
        mid = 0.5 * (a + b)
        tri = np.array([[*a, zt], [*b, zt], [*mid, zt + ridge_h]])
        outward = np.cross(np.r_[b - a, 0.0], UP)
        # a plain stretch of the facade texture (left of the window), so gables show no cut window
        fb.add(tri, outward / np.linalg.norm(outward), np.array([[0.02, 0.05], [0.27, 0.05], [0.15, 0.25]]), [[0, 1, 2]])
    # roof planes with an overhang
    ov = 0.45
    rb = out.setdefault(roof, MeshBuilder())
    ridge = [c[:2] + sx * (hw + ov) * ex for sx in (-1, 1)]
    slope = math.hypot(hd + ov, ridge_h + ov * math.tan(pitch))
    for sy in (-1, 1):
        eave = [c[:2] + sx * (hw + ov) * ex + sy * (hd + ov) * ey for sx in (-1, 1)]
        ze = zt - ov * math.tan(pitch)
        p = np.array([[*eave[0], ze], [*eave[1], ze], [*ridge[1], zt + ridge_h], [*ridge[0], zt + ridge_h]])
        uv = np.array([[0, 0], [2 * (hw + ov), 0], [2 * (hw + ov), slope], [0, slope]]) / np.array(TILE["roof"])
        if sy > 0:  # keep the top counter-clockwise seen from above
            p, uv = p[[1, 0, 3, 2]], uv[[1, 0, 3, 2]]
        rb.quad(p, uv)
        under = p[[1, 0, 3, 2]] - np.array([0, 0, 0.08])
        rb.quad(under, uv[[1, 0, 3, 2]])
    # front door, slightly proud of the wall, centred in one of the ground-floor bays
    nb = max(1, int(width // bay))
    k = int(rng.integers(nb))
    xc = -hw + 0.5 * (width - nb * bay) + (k + 0.5) * bay
    front = c[:2] + (hd + 0.03) * ey
    a, b = front + (xc + 0.6) * ex, front + (xc - 0.6) * ex
    out.setdefault("door", MeshBuilder()).wall(a, b, z0, z0 + 2.2, TILE["door"])
    # a chimney on some roofs
    if rng.random() < 0.5:
        p = c[:2] + rng.uniform(-0.6, 0.6) * hw * ex + 0.3 * hd * ey
        out.setdefault("facade_brick_red", MeshBuilder()).box(
            np.r_[p, zt + ridge_h * 0.7], np.array([0.35, 0.35, ridge_h * 0.45 + 0.5]), yaw, TILE["facade"]
        )


def garage(out: Builders, center: np.ndarray, yaw: float, seed: int) -> None:
    """A flat-roofed garage, its door facing +y (the street)."""
    rng = np.random.default_rng(seed)
    ex, ey, c = _frame(center, yaw)
    z0 = float(c[2])
    w, d, h = 3.2, 6.0, 2.6
    wall = FACADES[int(rng.integers(2, 4))]
    out.setdefault(wall, MeshBuilder()).box(np.r_[c[:2], z0 + h / 2], np.array([w / 2, d / 2, h / 2]), yaw, (1.3, 1.45), top=False)
    out.setdefault("roof_flat", MeshBuilder()).box(np.r_[c[:2], z0 + h + 0.1], np.array([w / 2 + 0.1, d / 2 + 0.1, 0.1]), yaw, TILE["plain"])
    front = c[:2] + (d / 2 + 0.03) * ey
    a, b = front + 1.3 * ex, front - 1.3 * ex
    out.setdefault("garage", MeshBuilder()).wall(a, b, z0, z0 + 2.1, TILE["garage"])


def fence(out: Builders, pts: np.ndarray, height: float) -> None:
    """A wooden fence along the polyline ``pts`` (n, 3), boards on both faces, posts every segment."""
    fb = out.setdefault("fence", MeshBuilder())
    u = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        seg = float(np.linalg.norm(b[:2] - a[:2]))
        if seg < 1e-3:
            continue
        fb.wall(a, b, a[2], a[2] + height, TILE["fence"], u0=u)
        fb.wall(b, a, b[2], b[2] + height, TILE["fence"], u0=u)
        u += seg
    post = out.setdefault("metal", MeshBuilder())
    for p in pts:
        post.box(np.array([p[0], p[1], p[2] + 0.5 * (height + 0.1)]), np.array([0.05, 0.05, 0.5 * (height + 0.1)]), 0.0, TILE["plain"])


def hedge(out: Builders, pts: np.ndarray, height: float, width: float = 0.8) -> None:
    """A trimmed hedge along ``pts`` (n, 3): one box per segment."""
    hb = out.setdefault("hedge", MeshBuilder())
    for a, b in zip(pts[:-1], pts[1:]):
        d = b[:2] - a[:2]
        seg = float(np.linalg.norm(d))
        if seg < 0.2:
            continue
        mid = 0.5 * (a + b)
        hb.box(np.array([mid[0], mid[1], mid[2] + height / 2]), np.array([seg / 2 + 0.2, width / 2, height / 2]), math.atan2(d[1], d[0]), TILE["hedge"])


def tree(out: Builders, base: np.ndarray, seed: int, scale: float = 1.0) -> None:
    """A deciduous tree: tapered trunk and a crown of one to three lumpy blobs."""
    rng = np.random.default_rng(seed)
    base = np.asarray(base, float)
    trunk_h = scale * rng.uniform(2.0, 3.2)
    r = scale * rng.uniform(0.12, 0.22)
    out.setdefault("bark", MeshBuilder()).prism(base, r, trunk_h + 0.8, 6, TILE["bark"], top=False, taper=0.6)
    crown = out.setdefault("crown", MeshBuilder())
    R = scale * rng.uniform(1.6, 2.8)
    for _ in range(int(rng.integers(1, 4))):
        off = np.r_[rng.uniform(-0.5, 0.5, 2) * R, rng.uniform(0.0, 0.6) * R]
        radii = R * rng.uniform(0.75, 1.05, 3) * np.array([1.0, 1.0, 0.85])
        crown.blob(base + np.array([0, 0, trunk_h + 0.8 * R]) + off, radii, TILE["crown"], rng)


def lamp_post(out: Builders, base: np.ndarray, yaw: float) -> None:
    """A street lamp: pole, arm over the road (towards +y of its frame) and a lamp head."""
    ex, ey, c = _frame(base, yaw)
    m = out.setdefault("metal", MeshBuilder())
    m.prism(c, 0.09, 5.5, 8, TILE["plain"], taper=0.7)
    arm_c = c[:2] + 0.6 * ey
    m.box(np.r_[arm_c, c[2] + 5.45], np.array([0.04, 0.6, 0.04]), yaw, TILE["plain"])
    head = c[:2] + 1.15 * ey
    m.box(np.r_[head, c[2] + 5.35], np.array([0.18, 0.3, 0.09]), yaw, TILE["plain"], bottom=True)


def bin_(out: Builders, base: np.ndarray, yaw: float) -> None:
    """A wheelie bin."""
    c = np.asarray(base, float)
    out.setdefault("bin", MeshBuilder()).box(c + np.array([0, 0, 0.5]), np.array([0.3, 0.35, 0.5]), yaw, TILE["plain"], bottom=False)


def car_local(paint: str = "paint") -> dict[str, MeshBuilder]:
    """A saloon car in its own frame (x forward, y left, z up, origin on the ground at its centre)."""
    out: dict[str, MeshBuilder] = {}
    body = out.setdefault(paint, MeshBuilder())
    body.box(np.array([0.0, 0.0, 0.62]), np.array([2.25, 0.88, 0.32]), 0.0, TILE["plain"])
    glass = out.setdefault("glass", MeshBuilder())
    z0, z1 = 0.94, 1.42
    lo = np.array([[1.0, -0.82], [1.0, 0.82], [-1.5, 0.82], [-1.5, -0.82]])  # front right, front left, ...
    hi = np.array([[0.3, -0.68], [0.3, 0.68], [-1.2, 0.68], [-1.2, -0.68]])
    order = [(0, 1), (1, 2), (2, 3), (3, 0)]  # counter-clockwise seen from above
    for a, b in order:
        p = np.array([[*lo[a], z0], [*lo[b], z0], [*hi[b], z1], [*hi[a], z1]])
        glass.quad(p, np.array([[0, 0], [1, 0], [1, 1], [0, 1]]))
    body.quad(np.c_[hi, np.full(4, z1)], hi, UP)
    tyre = out.setdefault("tyre", MeshBuilder())
    for x in (1.35, -1.35):
        for y in (0.78, -0.78):
            wheel = MeshBuilder()
            wheel.prism(np.array([0.0, 0.0, -0.11]), 0.32, 0.22, 10, TILE["plain"])
            # lay the cylinder on its side: local z -> y
            tyre.extend(wheel, np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float), np.array([x, y, 0.32]))
    tyre.box(np.array([2.27, 0.0, 0.45]), np.array([0.05, 0.86, 0.12]), 0.0, TILE["plain"])
    tyre.box(np.array([-2.27, 0.0, 0.45]), np.array([0.05, 0.86, 0.12]), 0.0, TILE["plain"])
    return out


def parked_car(out: Builders, center: np.ndarray, yaw: float, seed: int) -> None:
    """A parked car, placed from the local model with a random paint."""
    from sim.scene import PAINT

    rng = np.random.default_rng(seed)
    paint = list(PAINT)[int(rng.integers(len(PAINT)))]
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    for mat, mb in car_local(paint).items():
        out.setdefault(mat, MeshBuilder()).extend(mb, R, np.asarray(center, float))
