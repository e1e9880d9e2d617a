"""The generated world around a route: roads, curbs and sidewalks, lane markings, houses, fences,
hedges, trees, parked cars, lamp posts and bins; deterministic for a route, a style and a seed.

Layout works on a raster of the paved area (0.5 m cells): all roads of the route are painted into it
(its own road, the cross streets of junctions, roundabout rings and arms, cul-de-sac bulbs), so the
curbs and sidewalks follow the outline of their union (found with OpenCV's contours), which
handles junctions, roundabout islands and roads the route drives twice without special cases.
Objects are placed along that outline on its unpaved side, each claiming its footprint in a second
raster so that nothing overlaps a road, a sidewalk or another object.

What is kept for the whole route is small: per map tile, a list of object descriptors. Meshes are
built per tile on demand (``tile_meshes``), so memory for geometry stays bounded by the view.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from sim import props
from sim.meshgen import MeshBuilder
from sim.route import Route, Strip
from sim.scene import TILE_M, tile_key

RES = 0.5  # raster cell (metres)
FREE, NEAR_ROAD, TAKEN, PARKED = 0, 1, 2, 3
HOUSE_CLEARANCE = 1.0  # m kept free around a house
FENCE_DEPTH = 0.9  # m behind the pavement that a front fence or hedge takes


@dataclass(frozen=True)
class WorldStyle:
    """How the neighbourhood looks (probabilities are per lot or per slot)."""

    sidewalk: float = 2.0
    curb_height: float = 0.15
    houses: float = 0.92
    parked_cars: float = 0.3
    trees: float = 0.6
    fences: float = 0.75
    lamp_spacing: float = 32.0
    front_yard: tuple[float, float] = (2.5, 6.5)
    markings: bool = True


#: named styles: ``[world] style = NAME`` in a scenario (its keys then override the style's), or
#: ``--world-style NAME`` for every route of a run (``simulate``, ``bench --sim``)
STYLES: dict[str, WorldStyle] = {
    "suburban": WorldStyle(),
    # the real KITTI streets (bench.fidelity's street rows on the three shared extracts: walls 5-10 m from the
    # camera, where the suburban style's stand 9-14 m off): houses at or near the pavement, lined with parked
    # cars, fewer street trees; the road's width and the lane's offset are the route's ([route] road_width, lane_offset)
    "kitti": WorldStyle(parked_cars=0.85, trees=0.3, fences=0.3, front_yard=(0.0, 2.0)),
}


class Raster:
    """A dense uint8 grid over a rectangle of the world (rows along +y, columns along +x)."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, res: float = RES):
        self.lo = np.asarray(lo, float)
        self.res = res
        shape = np.ceil((np.asarray(hi) - self.lo) / res).astype(int) + 1
        self.a = np.zeros((shape[1], shape[0]), np.uint8)

    def px(self, xy: np.ndarray) -> np.ndarray:
        return (np.asarray(xy, float) - self.lo) / self.res - 0.5

    def world(self, px: np.ndarray) -> np.ndarray:
        return (np.asarray(px, float) + 0.5) * self.res + self.lo

    def fill(self, polys: list[np.ndarray], value: int) -> None:
        if polys:
            pts = [np.round(self.px(p) * 4).astype(np.int32) for p in polys]
            cv2.fillPoly(self.a, pts, int(value), lineType=cv2.LINE_8, shift=2)

    def circle(self, center: np.ndarray, r: float, value: int) -> None:
        c = np.round(self.px(center[:2]) * 4).astype(int)
        cv2.circle(self.a, (int(c[0]), int(c[1])), int(round(r / self.res * 4)), int(value), -1, shift=2)

    def at(self, xy: np.ndarray) -> np.ndarray:
        p = np.round(self.px(np.atleast_2d(xy))).astype(int)
        ok = (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < self.a.shape[1]) & (p[:, 1] < self.a.shape[0])
        out = np.zeros(len(p), np.uint8)
        out[ok] = self.a[p[ok, 1], p[ok, 0]]
        return out

    def region_max(self, poly: np.ndarray) -> int:
        """Largest value under the polygon (255 where it leaves the raster)."""
        p = self.px(poly)
        lo = np.floor(p.min(axis=0)).astype(int) - 1
        hi = np.ceil(p.max(axis=0)).astype(int) + 2
        if lo[0] < 0 or lo[1] < 0 or hi[0] > self.a.shape[1] or hi[1] > self.a.shape[0]:
            return 255
        mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillPoly(mask, [np.round((p - lo) * 4).astype(np.int32)], 1, shift=2)
        sub = self.a[lo[1] : hi[1], lo[0] : hi[0]]
        vals = sub[mask.astype(bool)]
        return int(vals.max()) if vals.size else 0


def rect(center: np.ndarray, yaw: float, half: tuple[float, float], margin: float = 0.0) -> np.ndarray:
    """Corners (4, 2) of a rectangle of half sizes ``half`` (+ margin) rotated by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = half[0] + margin, half[1] + margin
    loc = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return loc @ np.array([[c, s], [-s, c]]) + np.asarray(center)[:2]


def _resample_closed(xy: np.ndarray, step: float) -> np.ndarray:
    closed = np.vstack([xy, xy[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    n = max(4, int(s[-1] / step))
    q = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.c_[np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])]


@dataclass
class Outline:
    """A closed curb line, oriented so that the road is on its left and the outward normal on its right."""

    xy: np.ndarray  # (n, 2), ~0.5 m apart
    normal: np.ndarray  # (n, 2) unit, pointing away from the road
    sigma: np.ndarray  # (n,) arc length
    hole: bool
    heading: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) direction of travel

    def __post_init__(self) -> None:
        t = np.roll(self.xy, -1, axis=0) - np.roll(self.xy, 1, axis=0)
        self.heading = np.arctan2(t[:, 1], t[:, 0])


Item = tuple[Callable[..., None], tuple[Any, ...]]


class World:
    """The world of a route; ``tile_meshes(key)`` builds the meshes of one map tile."""

    def __init__(self, route: Route, style: WorldStyle | None = None, seed: int = 0, cache_tiles: int = 120):
        self.route = route
        self.style = style or WorldStyle()
        self.seed = seed
        self.flat = bool(np.ptp(route.z) < 1e-6)
        self._ztree = cKDTree(route.xy)
        self._path_tree = cKDTree(route.xy)
        self.items: dict[tuple[int, int], list[Item]] = {}
        self._cache: OrderedDict[tuple[int, int], dict[str, MeshBuilder]] = OrderedDict()
        self._cache_tiles = cache_tiles
        self.counts: dict[str, int] = {}
        pts = [route.xy] + [st.axis[:, :2] for st in route.strips] + [dk.center[None, :2] for dk in route.disks]
        allp = np.vstack(pts)
        self.lo, self.hi = allp.min(axis=0) - 90.0, allp.max(axis=0) + 90.0
        self.road = Raster(self.lo, self.hi)
        self._paint_roads()
        self.block = Raster(self.lo, self.hi)
        r_near = int(round((self.style.sidewalk + 0.2) / RES))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_near + 1, 2 * r_near + 1))
        self.block.a[:] = np.where(cv2.dilate(self.road.a, kernel) > 0, NEAR_ROAD, FREE)
        self._roads()
        self.outlines = self._outlines()
        rng = np.random.default_rng([seed, 7])
        for ol in self.outlines:
            self._curbs(ol)
        for ol in self.outlines:
            self._street_furniture(ol, rng)
        for ol in self.outlines:
            self._lots(ol, rng)
        for ol in self.outlines:
            self._parking(ol, rng)
        self._ground()

    # ---- helpers ----------------------------------------------------------------------------
    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height at world points (the road's height at the nearest path sample)."""
        xy = np.atleast_2d(xy)
        if self.flat:
            return np.full(len(xy), float(self.route.z[0]))
        _, idx = self._ztree.query(xy)
        return self.route.z[idx]

    def _add(self, where: np.ndarray, func: Callable[..., None], *args: Any, kind: str = "") -> None:
        self.items.setdefault(tile_key(np.asarray(where)[:2]), []).append((func, args))
        if kind:
            self.counts[kind] = self.counts.get(kind, 0) + 1

    def tile_meshes(self, key: tuple[int, int]) -> dict[str, MeshBuilder]:
        """Material -> merged mesh of everything in tile ``key`` (cached, least recently used first out)."""
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        out: dict[str, MeshBuilder] = {}
        for func, args in self.items.get(key, []):
            func(out, *args)
        out = {mat: mb.compact() for mat, mb in out.items() if not mb.empty()}
        self._cache[key] = out
        while len(self._cache) > self._cache_tiles:
            self._cache.popitem(last=False)
        return out

    # ---- roads ------------------------------------------------------------------------------
    def _paint_roads(self) -> None:
        for dk in self.route.disks:
            self.road.circle(dk.center, dk.r_out, 1)
            if dk.r_in > 0:
                self.road.circle(dk.center, dk.r_in, 0)
        for st in self.route.strips:
            self.road.fill(_strip_quads(st.axis[:, :2], st.half_width), 1)
        # close small gaps and fill slivers between overlapping roads, keep real islands
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        self.road.a[:] = cv2.morphologyEx(self.road.a, cv2.MORPH_CLOSE, k)
        contours, hier = cv2.findContours(self.road.a, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is not None:
            for c, h in zip(contours, hier[0]):
                if h[3] >= 0 and cv2.contourArea(c) * RES * RES < 80.0:
                    cv2.drawContours(self.road.a, [c], -1, 1, -1)

    def _roads(self) -> None:
        for st in self.route.strips:
            n = len(st.axis)
            step = max(2, int(8.0 / max(_mean_step(st.axis), 1e-3)))
            for i in range(0, n - 1, step):
                piece = st.axis[i : min(n, i + step + 1)]
                self._add(piece[len(piece) // 2], _asphalt_strip, piece, st.half_width + 0.35, kind="road")
            if self.style.markings and st.markings:
                self._markings(st)
        for dk in self.route.disks:
            self._add(dk.center, _asphalt_disk, dk.center, dk.r_out + 0.35, max(0.0, dk.r_in - 0.35), kind="road")
            if dk.r_in > self.style.sidewalk + 1.0:
                self._add(dk.center, _island, dk.center, dk.r_in - self.style.sidewalk + 0.05, self.style.curb_height)
        for xy, psi in self.route.stop_lines:
            self._add(xy, _stop_line, np.r_[xy, self.height(xy)[0]], psi, kind="stop_line")

    def _markings(self, st: Strip) -> None:
        axis = st.axis
        seg = np.hypot(*np.diff(axis[:, :2], axis=0).T)
        s = np.r_[0.0, np.cumsum(seg)]
        for s0 in np.arange(2.0, s[-1] - 3.0, 9.0):
            q = np.linspace(s0, s0 + 3.0, 4)
            pts = np.c_[np.interp(q, s, axis[:, 0]), np.interp(q, s, axis[:, 1]), np.interp(q, s, axis[:, 2])]
            d = pts[-1, :2] - pts[0, :2]
            nrm = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
            side = np.r_[pts[:, :2] + (st.half_width + 1.5) * nrm, pts[:, :2] - (st.half_width + 1.5) * nrm]
            if self.road.at(side).any():  # a junction or another road alongside: no centre line
                continue
            self._add(pts[1], _dash, pts, kind="dash")

    # ---- curbs and sidewalks ----------------------------------------------------------------
    def _outlines(self) -> list[Outline]:
        contours, hier = cv2.findContours(self.road.a, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        out = []
        if hier is None:
            return out
        for c, h in zip(contours, hier[0]):
            if len(c) < 24:
                continue
            xy = self.road.world(c[:, 0, :].astype(float))
            xy = gaussian_filter1d(xy, sigma=3.0, axis=0, mode="wrap")
            xy = _resample_closed(xy, 0.5)
            t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
            t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
            right = np.c_[t[:, 1], -t[:, 0]]
            if self.road.at(xy + 1.2 * right).mean() > 0.5:  # road on the right: walk the other way
                xy = xy[::-1].copy()
                right = -right[::-1]
            seg = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
            out.append(Outline(xy, right, np.r_[0.0, np.cumsum(seg)[:-1]], hole=bool(h[3] >= 0)))
        return out

    def _curbs(self, ol: Outline) -> None:
        n = len(ol.xy)
        step = 16
        for i in range(0, n, step):
            idx = np.arange(i, i + step + 1) % n
            pts = ol.xy[idx]
            nrm = ol.normal[idx]
            z = self.height(pts)
            self._add(pts[len(pts) // 2], _curb_piece, np.c_[pts, z], nrm, self.style.sidewalk, self.style.curb_height, kind="curb")

    # ---- objects ----------------------------------------------------------------------------
    def _point(self, ol: Outline, sig: float, offset: float) -> tuple[np.ndarray, np.ndarray, float]:
        """World point at arc length ``sig`` pushed ``offset`` along the outward normal; normal; heading."""
        i = int(np.searchsorted(ol.sigma, sig % (ol.sigma[-1] + 0.5))) % len(ol.xy)
        h = ol.heading[i]
        return ol.xy[i] + offset * ol.normal[i], ol.normal[i], float(h)

    def _claim_if_free(self, poly: np.ndarray, allow: int = FREE, value: int = TAKEN) -> bool:
        if self.block.region_max(poly) > allow or self.road.region_max(poly) > 0:
            return False
        self.block.fill([poly], value)
        return True

    def _street_furniture(self, ol: Outline, rng: np.random.Generator) -> None:
        st = self.style
        length = ol.sigma[-1]
        sig = rng.uniform(0, st.lamp_spacing)
        while sig < length:
            p, nrm, _ = self._point(ol, sig, 0.6)
            yaw = math.atan2(nrm[0], -nrm[1])  # the lamp's arm (+y) reaches over the road
            if self._claim_if_free(rect(p, yaw, (0.25, 0.25)), allow=NEAR_ROAD):
                self._add(p, props.lamp_post, np.r_[p, self.height(p)[0]], yaw, kind="lamp_post")
            sig += st.lamp_spacing * rng.uniform(0.85, 1.15)
        sig = rng.uniform(0, 12.0)
        while sig < length:
            if rng.random() < st.trees:
                p, _, _ = self._point(ol, sig, st.sidewalk + 0.9)
                if self._claim_if_free(rect(p, 0.0, (1.0, 1.0)), allow=NEAR_ROAD):
                    self._add(p, props.tree, np.r_[p, self.height(p)[0]], int(rng.integers(1 << 30)), kind="tree")
            sig += rng.uniform(11.0, 20.0)

    def _lots(self, ol: Outline, rng: np.random.Generator) -> None:
        st = self.style
        length = ol.sigma[-1]
        heading = np.unwrap(ol.heading)
        sig = rng.uniform(0, 8.0)
        while sig < length - 10.0:
            lot = rng.uniform(14.0, 22.0)
            i0, i1 = np.searchsorted(ol.sigma, [sig, min(sig + lot, length - 0.5)])
            turn = np.ptp(heading[i0:i1]) if i1 - i0 >= 4 else np.inf
            if turn > math.radians(40):  # a curved frontage (cul-de-sac, roundabout): narrower lots
                lot = 11.0
                i1 = np.searchsorted(ol.sigma, min(sig + lot, length - 0.5))
                turn = np.ptp(heading[i0:i1]) if i1 - i0 >= 4 else np.inf
                if turn > math.radians(80):
                    sig += 4.0  # a corner: try a little further on
                    continue
            self._lot(ol, rng, sig, lot)
            sig += lot

    def _lot(self, ol: Outline, rng: np.random.Generator, sig: float, lot: float) -> None:
        st = self.style
        mid = sig + lot / 2
        p_mid, nrm, head = self._point(ol, mid, 0.0)
        ex = np.array([math.cos(head), math.sin(head)])
        # houses at the pavement (yards nearer than the clearance kept around a house): the yard is drawn
        # first, and a yard too shallow for a fence and that clearance has none; other styles draw in the
        # order they always did (their worlds stay as they were)
        at_pavement = st.front_yard[0] < HOUSE_CLEARANCE + 0.2
        yard = float(rng.uniform(*st.front_yard)) if at_pavement else None
        # front boundary: fence or hedge behind the sidewalk, with a gate gap in the middle
        if (yard is None or yard >= FENCE_DEPTH + HOUSE_CLEARANCE) and rng.random() < st.fences:
            kind = "hedge" if rng.random() < 0.45 else "fence"
            for a, b in ((sig + 0.4, mid - 0.9), (mid + 0.9, sig + lot - 0.4)):
                q = np.arange(a, b, 2.0 if kind == "fence" else 2.5)
                if len(q) < 2:
                    continue
                pts = np.array([self._point(ol, s, st.sidewalk + 0.45)[0] for s in q])
                free = self.block.at(pts) == FREE
                free &= self.road.at(pts) == 0
                for run in _runs(free):
                    if len(run) < 2:
                        continue
                    line = pts[run]
                    z = self.height(line)
                    seg = np.c_[line, z]
                    self.block.fill([rect(0.5 * (line[k] + line[k + 1]), math.atan2(*(line[k + 1] - line[k])[::-1]),
                                          (0.5 * np.linalg.norm(line[k + 1] - line[k]) + 0.1, 0.45)) for k in range(len(line) - 1)], TAKEN)  # fmt: skip
                    if kind == "fence":
                        self._add(line[len(line) // 2], props.fence, seg, float(rng.uniform(0.9, 1.25)), kind="fence")
                    else:
                        self._add(line[len(line) // 2], props.hedge, seg, float(rng.uniform(1.1, 1.7)), kind="hedge")
        # the house
        if rng.random() < st.houses:
            w = min(rng.uniform(8.0, 12.5), lot - 2.5)
            d = rng.uniform(8.0, 11.0)
            if yard is None:
                yard = rng.uniform(*st.front_yard)
            # a house at the pavement may keep its clearance in the pavement's strip
            allow = NEAR_ROAD if at_pavement else FREE
            for shrink in (0.0, 2.0):
                ww, dd = w - shrink, d - shrink
                center = p_mid + (st.sidewalk + yard + dd / 2) * nrm
                yaw = head
                if ww > 5.5 and self._claim_if_free(rect(center, yaw, (ww / 2, dd / 2), margin=HOUSE_CLEARANCE), allow=allow):
                    z = float(self.height(rect(center, yaw, (ww / 2, dd / 2))).min())
                    self._add(center, props.house, np.r_[center, z], yaw, ww, dd, int(rng.integers(1 << 30)), kind="house")
                    side = ex * (ww / 2 + 2.4) * (1 if rng.random() < 0.5 else -1)
                    if rng.random() < 0.35:
                        gc = center + side + (dd / 2 - 3.0) * (-nrm)
                        if self._claim_if_free(rect(gc, yaw, (1.7, 3.1))):
                            self._add(gc, props.garage, np.r_[gc, self.height(gc)[0]], yaw, int(rng.integers(1 << 30)), kind="garage")
                    if rng.random() < 0.6:  # a tree behind the house
                        tc = center + (dd / 2 + rng.uniform(2.5, 6.0)) * nrm + rng.uniform(-0.4, 0.4) * ww * ex
                        if self._claim_if_free(rect(tc, 0.0, (1.0, 1.0))):
                            self._add(tc, props.tree, np.r_[tc, self.height(tc)[0]], int(rng.integers(1 << 30)), 1.2, kind="tree")
                    break
        # bins by the gate
        if rng.random() < 0.4:
            for k in range(int(rng.integers(1, 3))):
                bp, _, _ = self._point(ol, mid + 1.6 + 0.8 * k, st.sidewalk - 0.45)
                if self._claim_if_free(rect(bp, head, (0.35, 0.4)), allow=NEAR_ROAD):
                    self._add(bp, props.bin_, np.r_[bp, self.height(bp)[0] + st.curb_height], head, kind="bin")

    def _parking(self, ol: Outline, rng: np.random.Generator) -> None:
        st = self.style
        if st.parked_cars <= 0:
            return
        heading = np.unwrap(ol.heading)
        length = ol.sigma[-1]
        sig = rng.uniform(0, 6.0)
        while sig < length - 6.0:
            if rng.random() < st.parked_cars:
                i0, i1 = np.searchsorted(ol.sigma, [sig - 3.5, sig + 3.5])
                if i1 - i0 >= 8 and np.ptp(heading[i0:i1]) < math.radians(6):
                    p, nrm, head = self._point(ol, sig, -1.05)
                    foot = rect(p, head, (2.3, 0.95))
                    along = p[None, :] + np.linspace(-2.2, 2.2, 5)[:, None] * np.array([math.cos(head), math.sin(head)])
                    clear = self._path_tree.query(along)[0].min()
                    inner = rect(p, head, (2.2, 0.85))
                    on_road = self.road.at(inner).all() and self.road.at(p).all()
                    if clear > 2.3 and on_road and self.block.region_max(foot) < PARKED:
                        self.block.fill([rect(p, head, (2.8, 1.0))], PARKED)
                        self._add(p, props.parked_car, np.r_[p, self.height(p)[0]], head, int(rng.integers(1 << 30)), kind="parked_car")
            sig += 6.5

    def _ground(self) -> None:
        """Grass ground under every tile within two tiles of the path (flat: one quad per tile)."""
        keys = {tile_key(p) for p in self.route.xy[:: max(1, int(TILE_M / 2 / 0.25))]}
        grown = {(k[0] + dx, k[1] + dy) for k in keys for dx in (-2, -1, 0, 1, 2) for dy in (-2, -1, 0, 1, 2)}
        for key in sorted(grown):
            self._add((np.array(key) + 0.5) * TILE_M, _ground_tile, key, self, kind="ground")


# ---- mesh builders for road parts (called per tile) ------------------------------------------
def _mean_step(axis: np.ndarray) -> float:
    return float(np.hypot(*np.diff(axis[:, :2], axis=0).T).mean()) if len(axis) > 1 else 1.0


def _strip_quads(axis_xy: np.ndarray, hw: float) -> list[np.ndarray]:
    d = np.gradient(axis_xy, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    n = np.c_[-d[:, 1], d[:, 0]]
    left, right = axis_xy + hw * n, axis_xy - hw * n
    return [np.array([left[i], left[i + 1], right[i + 1], right[i]]) for i in range(len(axis_xy) - 1)]


def _offsets(axis: np.ndarray, hw: float) -> tuple[np.ndarray, np.ndarray]:
    d = np.gradient(axis[:, :2], axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    n = np.c_[-d[:, 1], d[:, 0], np.zeros(len(d))]
    return axis + hw * n, axis - hw * n


def _world_uv(p: np.ndarray, tile: float) -> np.ndarray:
    return p[:, :2] / tile


def _asphalt_strip(out: dict, axis: np.ndarray, hw: float) -> None:
    left, right = _offsets(axis, hw)
    out.setdefault("asphalt", MeshBuilder()).ribbon(left, right, _world_uv(left, 4.0), _world_uv(right, 4.0))


def _asphalt_disk(out: dict, center: np.ndarray, r_out: float, r_in: float) -> None:
    ang = np.linspace(0, 2 * np.pi, 73)
    outer = np.c_[center[0] + r_out * np.cos(ang), center[1] + r_out * np.sin(ang), np.full(73, center[2])]
    if r_in > 0:
        inner = np.c_[center[0] + r_in * np.cos(ang), center[1] + r_in * np.sin(ang), np.full(73, center[2])]
    else:
        inner = np.repeat(np.asarray(center, float)[None, :], 73, axis=0)
    # walking counter-clockwise, the outer ring is on the right
    out.setdefault("asphalt", MeshBuilder()).ribbon(inner, outer, _world_uv(inner, 4.0), _world_uv(outer, 4.0))


def _island(out: dict, center: np.ndarray, r: float, h: float) -> None:
    ang = np.linspace(0, 2 * np.pi, 49)
    ring = np.c_[center[0] + r * np.cos(ang), center[1] + r * np.sin(ang), np.full(49, center[2] + h)]
    mid = np.repeat(np.asarray(center, float)[None, :] + [0, 0, h], 49, axis=0)
    out.setdefault("grass", MeshBuilder()).ribbon(mid, ring, _world_uv(mid, 3.0), _world_uv(ring, 3.0))


def _dash(out: dict, pts: np.ndarray) -> None:
    p = pts + np.array([0, 0, 0.012])
    left, right = _offsets(p, 0.07)
    out.setdefault("marking", MeshBuilder()).ribbon(left, right, left[:, :2], right[:, :2])


def _stop_line(out: dict, p: np.ndarray, psi: float) -> None:
    """A 0.3 m stop line across the lane, 4 m ahead of the rear axle's stopping point."""
    ex = np.array([math.cos(psi), math.sin(psi), 0.0])
    ey = np.array([-math.sin(psi), math.cos(psi), 0.0])
    c = p + 4.0 * ex + np.array([0, 0, 0.012])
    a, b = c + 1.6 * ey, c - 1.6 * ey  # from the road axis to the curb (lane offset 1.6 m)
    axis = np.array([a - 0.15 * ex, a + 0.15 * ex])
    q = np.array([b - 0.15 * ex, b + 0.15 * ex])
    out.setdefault("marking", MeshBuilder()).ribbon(axis, q, axis[:, :2], q[:, :2])


def _vertical(mb: MeshBuilder, xy: np.ndarray, z0: np.ndarray, z1: np.ndarray, face_right: bool, tile: tuple[float, float]) -> None:
    """A vertical band along a polyline from heights z0 to z1, facing right (or left) of its direction."""
    seg = np.hypot(*np.diff(xy, axis=0).T)
    u = np.r_[0.0, np.cumsum(seg)] / tile[0]
    top = np.c_[xy, z1]
    bot = np.c_[xy, z0]
    uv_top = np.c_[u, (z1 - z0) / tile[1]]
    uv_bot = np.c_[u, np.zeros(len(u))]
    if face_right:
        mb.ribbon(top, bot, uv_top, uv_bot)
    else:
        mb.ribbon(bot[::-1], top[::-1], uv_bot[::-1], uv_top[::-1])


def _curb_piece(out: dict, pts: np.ndarray, nrm: np.ndarray, width: float, h: float) -> None:
    """Curb face towards the road, sidewalk on top, and the step down to the verge at its back."""
    xy, z = pts[:, :2], pts[:, 2]
    _vertical(out.setdefault("curb", MeshBuilder()), xy, z - 0.05, z + h, face_right=False, tile=(1.0, 0.3))
    back = xy + width * nrm
    top_l = np.c_[xy, z + h]
    top_r = np.c_[back, z + h]
    out.setdefault("paving", MeshBuilder()).ribbon(top_l, top_r, _world_uv(top_l, 2.0), _world_uv(top_r, 2.0))
    _vertical(out.setdefault("curb", MeshBuilder()), back, z - 0.05, z + h, face_right=True, tile=(1.0, 0.3))


def _ground_tile(out: dict, key: tuple[int, int], world: World) -> None:
    n = 2 if world.flat else 11
    x = key[0] * TILE_M + np.linspace(0, TILE_M, n)
    y = key[1] * TILE_M + np.linspace(0, TILE_M, n)
    X, Y = np.meshgrid(x, y)
    Z = world.height(np.c_[X.ravel(), Y.ravel()]).reshape(X.shape) - 0.04
    mb = out.setdefault("ground", MeshBuilder())
    for j in range(len(y) - 1):
        left = np.c_[X[j + 1], Y[j + 1], Z[j + 1]]
        right = np.c_[X[j], Y[j], Z[j]]
        mb.ribbon(left, right, _world_uv(left, 3.0), _world_uv(right, 3.0))


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the consecutive True runs of ``mask``."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    return np.split(idx, breaks + 1)


__all__ = ["World", "WorldStyle"]
