"""Routes: the path the car drives (the centre of its lane) and the roads of the world around it.

A scripted route is a sequence of segments (straight, 90-degree junction turns, S-curves,
roundabouts, cul-de-sac U-turns, stops, grades) turned into straight lines and circular arcs, sampled
every ``DS`` metres. The car drives on the right; the road axis runs ``lane_offset`` to the left of
its path. Besides the path, the builder records the road elements that the world is made of: strips
along road axes (the route's own road, the cross streets of junctions, the arms of roundabouts),
disks (cul-de-sac bulbs) and rings (roundabouts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: path sampling step (metres)
DS = 0.25

LABELS = ("straight", "turn", "s_curve", "roundabout", "u_turn")


@dataclass
class Strip:
    """A road along ``axis`` (n, 3) of total width ``2 * half_width``; ``markings``: dashed centre line."""

    axis: np.ndarray
    half_width: float
    markings: bool = True


@dataclass
class Disk:
    """A round paved area (cul-de-sac bulb, roundabout ring when ``r_in > 0``)."""

    center: np.ndarray  # (3,)
    r_out: float
    r_in: float = 0.0


@dataclass
class Route:
    """The sampled path of the car and the roads around it."""

    s: np.ndarray  # (N,) arc length
    xy: np.ndarray  # (N, 2) world east/north of the path (rear axle target)
    heading: np.ndarray  # (N,) radians, 0 = east, counter-clockwise
    curvature: np.ndarray  # (N,) 1/m, > 0 turning left
    z: np.ndarray  # (N,) road height (m)
    label: np.ndarray  # (N,) index into LABELS
    length: float  # driven length; samples beyond it extend the path straight ahead
    strips: list[Strip] = field(default_factory=list)
    disks: list[Disk] = field(default_factory=list)
    stops: list[tuple[float, float]] = field(default_factory=list)  # (s, seconds standing)
    stop_lines: list[tuple[np.ndarray, float]] = field(default_factory=list)  # (xy, heading)

    def index_at(self, s: float | np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.s, s), 0, len(self.s) - 1)


class RouteBuilder:
    """Appends segments to a path starting at ``start`` (x, y) heading ``heading`` (radians)."""

    def __init__(
        self,
        start: tuple[float, float] = (0.0, 0.0),
        heading: float = 0.0,
        lane_offset: float = 1.6,
        road_half_width: float = 5.0,
        rng: np.random.Generator | None = None,
    ):
        self.x, self.y, self.psi = float(start[0]), float(start[1]), float(heading)
        self.lane_offset = lane_offset
        self.hw = road_half_width
        self.rng = rng or np.random.default_rng(0)
        self.pts: list[tuple[float, float, float, float, int]] = [(self.x, self.y, self.psi, 0.0, 0)]
        self.grades: list[tuple[int, float]] = []  # (first sample index, grade) from that sample on
        self.grade = 0.0
        self.run: list[tuple[float, float]] = []  # road axis of the current run of ordinary segments
        self.strips: list[Strip] = []
        self.disks: list[Disk] = []
        self.stops: list[tuple[int, float]] = []
        self._axis_point()

    # ---- low level ----------------------------------------------------------------------------
    def _left(self, psi: float) -> np.ndarray:
        return np.array([-math.sin(psi), math.cos(psi)])

    def _axis_point(self) -> None:
        p = np.array([self.x, self.y]) + self.lane_offset * self._left(self.psi)
        self.run.append((float(p[0]), float(p[1])))

    def _end_run(self) -> None:
        if len(self.run) >= 2:
            self.strips.append(Strip(np.c_[np.array(self.run), np.zeros(len(self.run))], self.hw))
        self.run = []

    def _line(self, length: float, label: int, axis: bool = True) -> None:
        if length <= 1e-9:
            return
        n = max(1, math.ceil(length / DS - 1e-9))  # steps of at most DS
        step = length / n
        c, s = math.cos(self.psi), math.sin(self.psi)
        for _ in range(n):
            self.x += step * c
            self.y += step * s
            self.pts.append((self.x, self.y, self.psi, 0.0, label))
            if axis:
                self._axis_point()

    def _arc(self, radius: float, sweep: float, label: int, axis: bool = True) -> None:
        """Circular arc of ``radius`` turning by ``sweep`` radians (> 0 left)."""
        if abs(sweep) < 1e-12:
            return
        length = abs(sweep) * radius
        n = max(1, math.ceil(length / DS - 1e-9))  # steps of at most DS
        k = math.copysign(1.0 / radius, sweep)
        cx = self.x - math.sin(self.psi) / k
        cy = self.y + math.cos(self.psi) / k
        psi0 = self.psi
        for i in range(1, n + 1):
            psi = psi0 + sweep * i / n
            self.x = cx + math.sin(psi) / k
            self.y = cy - math.cos(psi) / k
            self.psi = psi
            self.pts.append((self.x, self.y, self.psi, k, label))
            if axis:
                self._axis_point()

    # ---- segments -----------------------------------------------------------------------------
    def straight(self, length: float) -> None:
        self._line(length, LABELS.index("straight"))

    def turn(self, angle_deg: float, radius: float = 12.0, junction: str = "random", stub: float = 35.0) -> None:
        """A turn (angle > 0 left) at a junction: an arc, plus the cross streets of a T or X junction."""
        psi_in = self.psi
        a_in = np.array(self.run[-1]) if self.run else np.array([self.x, self.y])
        self._arc(radius, math.radians(angle_deg), LABELS.index("turn"))
        if junction == "none":
            return
        psi_out = self.psi
        a_out = np.array(self.run[-1])
        d_in = np.array([math.cos(psi_in), math.sin(psi_in)])
        d_out = np.array([math.cos(psi_out), math.sin(psi_out)])
        # corner: where the incoming and the outgoing road axes meet
        A = np.c_[d_in, -d_out]
        if abs(np.linalg.det(A)) < 1e-6:
            return
        t = np.linalg.solve(A, a_out - a_in)
        corner = a_in + t[0] * d_in
        kind = junction if junction != "random" else str(self.rng.choice(["x", "t_ahead", "t_side"]))
        if kind in ("x", "t_ahead"):  # the incoming street goes on across the junction
            self._stub(corner, d_in, stub)
        if kind in ("x", "t_side"):  # the outgoing street also runs the other way
            self._stub(corner, -d_out, stub)

    def _stub(self, corner: np.ndarray, direction: np.ndarray, length: float) -> None:
        n = max(2, int(length / 2.0))
        pts = corner[None, :] + np.linspace(0.0, length, n)[:, None] * direction[None, :]
        self.strips.append(Strip(np.c_[pts, np.zeros(n)], self.hw))

    def s_curve(self, offset: float, length: float) -> None:
        """Two opposite arcs moving the path ``offset`` metres sideways (> 0 left) over ``length`` metres."""
        theta = 2.0 * math.atan(abs(offset) / length)
        radius = length / (2.0 * math.sin(theta))
        sign = math.copysign(1.0, offset)
        self._arc(radius, sign * theta, LABELS.index("s_curve"))
        self._arc(radius, -sign * theta, LABELS.index("s_curve"))

    def _loop(self, ring_radius: float, entry_radius: float, exit_deg: float, label: int) -> tuple[np.ndarray, float]:
        """Right-hand traffic around a centre ahead: right arc in, counter-clockwise arc, right arc out.

        The centre lies on the road axis (``lane_offset`` left of the path), far enough ahead that the
        entry arc (radius ``entry_radius``) touches the circle of radius ``ring_radius`` the car
        drives around; the exit mirrors the entry about the exit road's axis, ``exit_deg`` from the
        approach direction (0 straight on, 90 left, -90 right, 180 back).
        Returns the centre and the approach heading.
        """
        lo, re, rr = self.lane_offset, entry_radius, ring_radius
        if rr <= lo:
            raise ValueError(f"ring radius {rr} must exceed the lane offset {lo}")
        psi0 = self.psi
        R0 = np.array([[math.cos(psi0), -math.sin(psi0)], [math.sin(psi0), math.cos(psi0)]])
        p0 = np.array([self.x, self.y])
        cx = math.sqrt((rr + re) ** 2 - (lo + re) ** 2)
        center = p0 + R0 @ np.array([cx, lo])
        c_entry = p0 + R0 @ np.array([0.0, -re])
        t_entry = c_entry + re * (center - c_entry) / np.linalg.norm(center - c_entry)
        ex = math.radians(exit_deg)
        Rx = np.array([[math.cos(psi0 + ex), -math.sin(psi0 + ex)], [math.sin(psi0 + ex), math.cos(psi0 + ex)]])
        c_exit = center + Rx @ np.array([cx, -(lo + re)])
        t_exit = c_exit + re * (center - c_exit) / np.linalg.norm(center - c_exit)

        def ang(v: np.ndarray) -> float:
            return math.atan2(v[1], v[0])

        sweep_in = -((ang(p0 - c_entry) - ang(t_entry - c_entry)) % (2 * math.pi))
        sweep_ring = (ang(t_exit - center) - ang(t_entry - center)) % (2 * math.pi)
        p_end = center + Rx @ np.array([cx, -lo])
        sweep_out = -((ang(t_exit - c_exit) - ang(p_end - c_exit)) % (2 * math.pi))
        self._arc(re, sweep_in, label, axis=False)
        self._arc(rr, sweep_ring, label, axis=False)
        self._arc(re, sweep_out, label, axis=False)
        return center, psi0

    def roundabout(self, ring_radius: float = 13.0, entry_radius: float = 10.0, exit_deg: float = 0.0, arm: float = 40.0) -> None:
        """A four-arm roundabout (arms every 90 degrees), entered straight ahead, left by ``exit_deg``."""
        if round(exit_deg) % 90 != 0:
            raise ValueError(f"roundabout exit {exit_deg} must be a multiple of 90 degrees")
        self._end_run()
        center, psi0 = self._loop(ring_radius, entry_radius, exit_deg, LABELS.index("roundabout"))
        r_in, r_out = ring_radius - 3.0, ring_radius + 3.5
        self.disks.append(Disk(np.array([center[0], center[1], 0.0]), r_out, r_in))
        for k in range(4):
            d = np.array([math.cos(psi0 + math.pi + k * math.pi / 2), math.sin(psi0 + math.pi + k * math.pi / 2)])
            self._stub(center + d * (r_out - 1.0), d, arm)
        self._axis_point()

    def u_turn(self, radius: float = 7.0, entry_radius: float = 6.0) -> None:
        """Turn back in a cul-de-sac: the road ends in a round bulb in which the car loops around."""
        self._end_run()
        center, _ = self._loop(radius, entry_radius, 180.0, LABELS.index("u_turn"))
        self.disks.append(Disk(np.array([center[0], center[1], 0.0]), radius + 3.6))
        # the road itself runs on to the bulb's centre
        back = np.array([math.cos(self.psi), math.sin(self.psi)])
        self._stub(center, back, 12.0)
        self._axis_point()

    def stop(self, duration: float) -> None:
        """Stand still for ``duration`` seconds with the rear axle here."""
        self.stops.append((len(self.pts) - 1, float(duration)))

    def set_grade(self, grade_pct: float) -> None:
        """From here on the road climbs ``grade_pct`` percent (negative: descends)."""
        self.grades.append((len(self.pts) - 1, grade_pct / 100.0))

    # ---- result -------------------------------------------------------------------------------
    def finish(self, lead_in: float = 60.0, run_out: float = 80.0, grade_blend: float = 30.0) -> Route:
        """The route; its road goes on ``lead_in`` metres behind the start and ``run_out`` beyond the end."""
        length = (len(self.pts) - 1) * DS if self.pts else 0.0
        n_driven = len(self.pts)
        self._line(run_out, LABELS.index("straight"))
        self._end_run()
        arr = np.array([p[:4] for p in self.pts])
        label = np.array([p[4] for p in self.pts], dtype=np.int8)
        # the true arc length of the samples (arcs are sampled with chords of DS or a little less)
        seg = np.hypot(np.diff(arr[:, 0]), np.diff(arr[:, 1]))
        s = np.r_[0.0, np.cumsum(seg)]
        z = _elevation(s, self.grades, grade_blend)
        route = Route(s, arr[:, :2], arr[:, 2], arr[:, 3], z, label, float(s[n_driven - 1]) if length else 0.0)
        # lead-in road behind the start
        psi0 = arr[0, 2]
        back = -np.array([math.cos(psi0), math.sin(psi0)])
        a0 = arr[0, :2] + self.lane_offset * self._left(psi0)
        lead = a0[None, :] + np.linspace(lead_in, 0.0, max(2, int(lead_in / 2)))[:, None] * back[None, :]
        strips = [Strip(np.c_[lead, np.zeros(len(lead))], self.hw)] + self.strips
        # heights of the road elements from the path's elevation profile
        for st in strips:
            st.axis[:, 2] = np.interp(_nearest_s(route, st.axis[:, :2]), s, z)
        for dk in self.disks:
            dk.center[2] = float(np.interp(_nearest_s(route, dk.center[None, :2])[0], s, z))
        route.strips = strips
        route.disks = self.disks
        route.stops = [(float(s[i]), d) for i, d in self.stops]
        for i, _ in self.stops:
            route.stop_lines.append((arr[i, :2].copy(), float(arr[i, 2])))
        return route


def _elevation(s: np.ndarray, grades: list[tuple[int, float]], blend: float) -> np.ndarray:
    """Road height along the path: piecewise constant grades, blended over ``blend`` metres."""
    g = np.zeros(len(s))
    for i, grade in grades:
        g[i:] = grade
    if blend > 0 and len(s) > 2:
        w = max(1, int(blend / DS))
        kernel = np.ones(w) / w
        g = np.convolve(np.pad(g, (w // 2, w - 1 - w // 2), mode="edge"), kernel, mode="valid")
    return np.r_[0.0, np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(s))]


def _nearest_s(route: Route, xy: np.ndarray) -> np.ndarray:
    """Arc length of the path sample nearest to each point (used to give roads their height)."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(route.xy).query(np.atleast_2d(xy))
    return route.s[idx]
