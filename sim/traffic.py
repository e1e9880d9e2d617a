"""Moving cars (optional): oncoming traffic in the other lane of the route's road, the outliers a
VO front end's RANSAC has to reject. Deterministic: their state advances with the frame clock.
"""

from __future__ import annotations

import math

import numpy as np

from sim.route import LABELS, Route

HIDDEN = np.array([0.0, 0.0, -100.0])


class OncomingTraffic:
    """``n`` cars driving towards the ego car along the route, respawning ahead once passed."""

    def __init__(self, route: Route, n: int, speed: float, spacing: float, lane_offset: float, ahead: float = 110.0):
        self.route = route
        self.n = n
        self.speed = speed
        self.offset = 2.0 * lane_offset  # the other lane's centre, left of the ego car's path
        self.ahead = ahead
        self.s = np.array([ahead * 0.4 + k * spacing for k in range(n)], dtype=float)
        self.spacing = spacing
        self._skip = {LABELS.index("roundabout"), LABELS.index("u_turn")}

    def step(self, dt: float, s_ego: float) -> None:
        """Advance by ``dt``; a car more than 25 m behind the ego car reappears ahead of it."""
        self.s -= self.speed * dt
        for k in range(self.n):
            if self.s[k] < s_ego - 25.0:
                self.s[k] = max(self.s.max(), s_ego + self.ahead) + self.spacing * 0.5

    def poses(self, z_of_s) -> list[tuple[np.ndarray, float]]:
        """World position (ground under its centre) and heading of each car."""
        out = []
        r = self.route
        for s in self.s:
            i = int(r.index_at(s))
            if s > r.s[-1] or int(r.label[i]) in self._skip:
                out.append((HIDDEN.copy(), 0.0))
                continue
            h = float(r.heading[i])
            left = np.array([-math.sin(h), math.cos(h)])
            xy = r.xy[i] + self.offset * left
            out.append((np.r_[xy, z_of_s(s)], h + math.pi))
        return out
