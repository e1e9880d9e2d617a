"""Speed profiles and the timing reference the car's controller follows.

A scripted route gets a speed limit per path sample (cruise speed, slower where the lateral
acceleration v^2 * |curvature| would exceed a limit, zero at stops), made feasible by
a forward pass (acceleration limit) and a backward pass (deceleration limit). Integrating it in time,
with the standing time of each stop inserted, gives s_ref(t) and v_ref(t). A replay takes s_ref(t)
from the recorded drive instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.route import Route


@dataclass(frozen=True)
class SpeedLimits:
    cruise: float = 8.0  # m/s
    lateral_accel: float = 1.8  # m/s^2 in turns
    accel: float = 1.2  # m/s^2
    decel: float = 1.8  # m/s^2
    initial_speed: float = 0.0  # m/s at t = 0


@dataclass
class TimingProfile:
    """Where the car should be (arc length) and how fast, as functions of time."""

    t: np.ndarray  # (K,) seconds, increasing
    s: np.ndarray  # (K,) metres, non-decreasing
    v: np.ndarray  # (K,) m/s

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def time_at(self, s: float) -> float:
        """First time the reference reaches arc length ``s``."""
        i = int(np.searchsorted(self.s, s))
        if i >= len(self.s):
            return float(self.t[-1])
        if i == 0:
            return float(self.t[0])
        s0, s1 = self.s[i - 1], self.s[i]
        f = 0.0 if s1 <= s0 else (s - s0) / (s1 - s0)
        return float(self.t[i - 1] + f * (self.t[i] - self.t[i - 1]))

    def at(self, t: float) -> tuple[float, float, float]:
        """(s_ref, v_ref, a_ref) at time ``t`` (held at the end)."""
        s = float(np.interp(t, self.t, self.s))
        v = float(np.interp(t, self.t, self.v))
        dt = 0.1
        a = (float(np.interp(t + dt, self.t, self.v)) - float(np.interp(t - dt, self.t, self.v))) / (2 * dt)
        return s, v, a


def speed_limit(route: Route, lim: SpeedLimits, preview: float = 6.0) -> np.ndarray:
    """Feasible speed per path sample: curvature and stops, then acceleration-limited passes."""
    s = route.s
    kappa = np.abs(route.curvature)
    # look a little ahead and behind: the car reaches a curve with its front, and the curve's
    # start is not a step in a real car's path
    w = max(1, int(preview / max(np.diff(s).mean(), 1e-6)))
    k_max = np.array([kappa[max(0, i - w) : i + w + 1].max() for i in range(len(kappa))])
    v = np.minimum(lim.cruise, np.sqrt(lim.lateral_accel / np.maximum(k_max, 1e-9)))
    for s_stop, _ in route.stops:
        v[int(np.searchsorted(s, s_stop))] = 0.0
    v[0] = min(v[0], lim.initial_speed)
    v[-1] = 0.0  # the car comes to rest at the far end of the run-out (past the route's end)
    ds = np.diff(s)
    for i in range(1, len(v)):  # forward: v^2 <= v_prev^2 + 2 a ds
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * lim.accel * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):  # backward: braking in time
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * lim.decel * ds[i]))
    return v


def scripted_timing(route: Route, lim: SpeedLimits) -> TimingProfile:
    """Integrate the speed limit in time, standing still for each stop's duration.

    The reference runs on over the straight run-out beyond the route's end (the car does not brake
    at the end of a route; a drive simply ends when the car gets there)."""
    v = speed_limit(route, lim)
    s = route.s
    end = len(s) - 1
    stop_at = {int(np.searchsorted(s, s_stop)): d for s_stop, d in route.stops}
    t_list, s_list, v_list = [0.0], [s[0]], [v[0]]
    t = 0.0
    for i in range(end):
        v_mean = 0.5 * (v[i] + v[i + 1])
        t += (s[i + 1] - s[i]) / max(v_mean, 1e-3)
        t_list.append(t)
        s_list.append(s[i + 1])
        v_list.append(v[i + 1])
        if i + 1 in stop_at:
            t += stop_at[i + 1]
            t_list.append(t)
            s_list.append(s[i + 1])
            v_list.append(0.0)
    return TimingProfile(np.array(t_list), np.array(s_list), np.array(v_list))
