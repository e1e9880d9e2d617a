"""Triangle meshes with normals and texture coordinates, built from simple shapes.

Static scenery is merged into one mesh per material and map tile (few draw calls, culled by tile),
so the shapes here append to a ``MeshBuilder`` rather than becoming MuJoCo geoms one by one.
Texture coordinates are in tiles: a coordinate of 1 is one repeat of the material's texture, whose
world size (metres) the caller passes as ``tile``. Faces are counter-clockwise seen from outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

UP = np.array([0.0, 0.0, 1.0])
_QUAD = np.array([[0, 1, 2], [0, 2, 3]])


@dataclass
class MeshBuilder:
    """Accumulates triangles; ``arrays()`` returns (vert (n,3), normal (n,3), uv (n,2), face (m,3))."""

    verts: list[np.ndarray] = field(default_factory=list)
    normals: list[np.ndarray] = field(default_factory=list)
    uvs: list[np.ndarray] = field(default_factory=list)
    faces: list[np.ndarray] = field(default_factory=list)
    count: int = 0

    def add(self, v: np.ndarray, n: np.ndarray, uv: np.ndarray, f: np.ndarray) -> None:
        v = np.asarray(v, dtype=float).reshape(-1, 3)
        nn = np.empty_like(v)
        nn[:] = n  # one normal for all, or one per vertex
        self.verts.append(v)
        self.normals.append(nn)
        self.uvs.append(np.asarray(uv, dtype=float).reshape(-1, 2))
        self.faces.append(np.asarray(f, dtype=np.int64).reshape(-1, 3) + self.count)
        self.count += len(v)

    def extend(self, other: MeshBuilder, R: np.ndarray | None = None, t: np.ndarray | None = None) -> None:
        """Append ``other``'s triangles, optionally rotated by ``R`` and moved by ``t``."""
        R = np.eye(3) if R is None else np.asarray(R, float)
        t = np.zeros(3) if t is None else np.asarray(t, float)
        offset = 0
        for v, n, uv, f in zip(other.verts, other.normals, other.uvs, other.faces):
            self.add(v @ R.T + t, np.asarray(n) @ R.T, uv, f - offset)
            offset += len(v)

    def compact(self) -> MeshBuilder:
        """The same triangles in single float32/int32 arrays (a quarter of the memory, for caching)."""
        if self.empty():
            return MeshBuilder()
        v, n, uv, f = self.arrays()
        out = MeshBuilder()
        out.verts, out.normals, out.uvs = [v.astype(np.float32)], [n.astype(np.float32)], [uv.astype(np.float32)]
        out.faces, out.count = [f.astype(np.int32)], len(v)
        return out

    def empty(self) -> bool:
        return self.count == 0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.concatenate(self.verts),
            np.concatenate(self.normals),
            np.concatenate(self.uvs),
            np.concatenate(self.faces),
        )

    # ---- primitives ---------------------------------------------------------------------------
    def quad(self, p: np.ndarray, uv: np.ndarray, normal: np.ndarray | None = None) -> None:
        """Four corners ``p`` (4,3) counter-clockwise seen from the front, with their uv (4,2)."""
        p = np.asarray(p, dtype=float)
        if normal is None:  # cross product written out: numpy's is slow for one small vector
            ax, ay, az = p[1] - p[0]
            bx, by, bz = p[2] - p[0]
            nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            norm = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
            normal = (nx / norm, ny / norm, nz / norm)
        self.add(p, normal, uv, _QUAD)

    def wall(self, a: np.ndarray, b: np.ndarray, z0: float, z1: float, tile: tuple[float, float], u0: float = 0.0, v0: float = 0.0) -> None:
        """Vertical rectangle from ground point ``a`` to ``b`` (its front is on the right of a->b)."""
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        length = math.hypot(bx - ax, by - ay)
        # (a, b, b-top, a-top) is counter-clockwise seen from the right of a->b; u runs from a to b
        p = np.array([[ax, ay, z0], [bx, by, z0], [bx, by, z1], [ax, ay, z1]])
        ua, ub = u0 / tile[0], (u0 + length) / tile[0]
        va, vb = v0 / tile[1], (v0 + (z1 - z0)) / tile[1]
        normal = ((by - ay) / max(length, 1e-12), -(bx - ax) / max(length, 1e-12), 0.0)
        self.quad(p, np.array([[ua, va], [ub, va], [ub, vb], [ua, vb]]), normal)

    def box(self, center: np.ndarray, half: np.ndarray, yaw: float, tile: tuple[float, float], top: bool = True, bottom: bool = False) -> None:
        """An upright box rotated by ``yaw`` about z; sides get uv by their own width and height."""
        c, s = np.cos(yaw), np.sin(yaw)
        hx, hy, hz = half
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        xy = corners @ np.array([[c, s], [-s, c]]) + np.asarray(center[:2])
        z0, z1 = center[2] - hz, center[2] + hz
        u = 0.0
        for k in range(4):  # walking the footprint counter-clockwise, the outside is on the right
            a, b = xy[k], xy[(k + 1) % 4]
            self.wall(a, b, z0, z1, tile, u0=u)
            u += float(np.linalg.norm(b - a))
        if top:
            p = np.c_[xy, np.full(4, z1)]
            self.quad(p, xy / np.asarray(tile), UP)
        if bottom:
            p = np.c_[xy[::-1], np.full(4, z0)]
            self.quad(p, xy[::-1] / np.asarray(tile), -UP)

    def prism(self, center: np.ndarray, radius: float, height: float, sides: int, tile: tuple[float, float], top: bool = True, taper: float = 1.0) -> None:
        """Upright n-sided prism (poles, trunks) from ``center`` (its base) up by ``height``."""
        ang = np.linspace(0.0, 2 * np.pi, sides + 1)
        base = np.asarray(center, float)
        ring0 = np.c_[base[0] + radius * np.cos(ang), base[1] + radius * np.sin(ang)]
        ring1 = np.c_[base[0] + taper * radius * np.cos(ang), base[1] + taper * radius * np.sin(ang)]
        circ = 2 * np.pi * radius
        for k in range(sides):
            p = np.array(
                [[*ring0[k], base[2]], [*ring0[k + 1], base[2]], [*ring1[k + 1], base[2] + height], [*ring1[k], base[2] + height]]
            )
            u0, u1 = k / sides * circ / tile[0], (k + 1) / sides * circ / tile[0]
            n = np.array([np.cos(0.5 * (ang[k] + ang[k + 1])), np.sin(0.5 * (ang[k] + ang[k + 1])), 0.0])
            self.quad(p, np.array([[u0, 0], [u1, 0], [u1, height / tile[1]], [u0, height / tile[1]]]), n)
        if top:
            zt = base[2] + height
            v = np.r_[[[base[0], base[1], zt]], np.c_[ring1[:-1], np.full(sides, zt)]]
            f = np.array([[0, 1 + k, 1 + (k + 1) % sides] for k in range(sides)])
            self.add(v, UP, v[:, :2] / np.asarray(tile), f)

    def blob(self, center: np.ndarray, radii: np.ndarray, tile: tuple[float, float], rng: np.random.Generator, rough: float = 0.12) -> None:
        """A lumpy ellipsoid (tree crowns, bushes): an icosphere with randomly displaced vertices."""
        v, f = icosphere(1)
        scale = 1.0 + rough * rng.uniform(-1.0, 1.0, len(v))
        p = v * scale[:, None] * np.asarray(radii) + np.asarray(center)
        # flat shading: one vertex per face corner
        tri = p[f]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        uv = np.c_[np.arctan2(tri[..., 1] - center[1], tri[..., 0] - center[0]).reshape(-1) * np.mean(radii[:2]),
                   tri[..., 2].reshape(-1)] / np.asarray(tile)  # fmt: skip
        # keep uv continuous across the atan2 seam within a face
        uv = uv.reshape(-1, 3, 2)
        period = 2 * np.pi * np.mean(radii[:2]) / tile[0]
        du = uv[:, :, 0] - uv[:, :1, 0]
        uv[:, :, 0] -= np.round(du / period) * period
        self.add(tri.reshape(-1, 3), np.repeat(n, 3, axis=0), uv.reshape(-1, 2), np.arange(3 * len(f)).reshape(-1, 3))

    def ribbon(self, left: np.ndarray, right: np.ndarray, uv_left: np.ndarray, uv_right: np.ndarray) -> None:
        """Quads between two polylines (n,3) of equal length; the front side is up when left is on the left."""
        left, right = np.asarray(left, float), np.asarray(right, float)
        n = len(left)
        if n < 2:
            return
        v = np.concatenate([right, left])
        uv = np.concatenate([uv_right, uv_left])
        i = np.arange(n - 1)
        f = np.concatenate([np.c_[i, i + 1, n + i + 1], np.c_[i, n + i + 1, n + i]])
        e1 = v[f[:, 1]] - v[f[:, 0]]
        e2 = v[f[:, 2]] - v[f[:, 0]]
        fn = np.cross(e1, e2)
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, f[:, k], fn)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
        self.add(v, vn, uv, f)


def icosphere(subdiv: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere vertices and faces (outward, counter-clockwise)."""
    t = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=float)  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]])  # fmt: skip
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdiv):
        verts = list(v)
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        v, f = np.array(verts), np.array(nf)
    return v, f
