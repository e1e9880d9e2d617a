"""Route geometry: segments end where and how they should; the path is continuous."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.profile import SpeedLimits, scripted_timing, speed_limit
from sim.route import DS, RouteBuilder


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _continuous(route) -> None:
    step = np.hypot(*np.diff(route.xy, axis=0).T)
    assert step.max() <= DS * 1.001 and step.min() > 0.2 * DS
    dpsi = np.abs(np.diff(np.unwrap(route.heading)))
    assert dpsi.max() < 0.05  # no kinks: consecutive samples turn by less than 3 degrees


@pytest.mark.parametrize("angle", [90.0, -90.0, 45.0])
def test_turn_ends_on_the_circle(angle):
    rb = RouteBuilder(lane_offset=1.6)
    rb.straight(20)
    rb.turn(angle, radius=12.0, junction="none")
    r = rb.finish(run_out=0.0)
    assert math.isclose(r.heading[-1], math.radians(angle), abs_tol=1e-9)
    a = math.radians(angle)
    expect = np.array([20 + 12 * math.sin(abs(a)), math.copysign(12 * (1 - math.cos(a)), a)])
    assert np.allclose(r.xy[-1], expect, atol=1e-9)
    assert np.allclose(np.abs(r.curvature[r.label == 1]), 1 / 12.0)
    _continuous(r)


@pytest.mark.parametrize("exit_deg", [-90.0, 0.0, 90.0, 180.0])
def test_roundabout_exits_on_the_right_lane_of_the_exit_arm(exit_deg):
    lo = 1.6
    rb = RouteBuilder(lane_offset=lo)
    rb.straight(30)
    rb.roundabout(ring_radius=13.0, entry_radius=10.0, exit_deg=exit_deg)
    r = rb.finish(run_out=0.0)
    center = r.disks[0].center[:2]
    ex = math.radians(exit_deg)
    d = np.array([math.cos(ex), math.sin(ex)])
    n_right = np.array([math.sin(ex), -math.cos(ex)])
    assert math.isclose(_wrap(r.heading[-1] - ex), 0.0, abs_tol=1e-6)
    assert math.isclose(float(np.dot(r.xy[-1] - center, n_right)), lo, abs_tol=1e-6)  # right of the arm's axis
    assert float(np.dot(r.xy[-1] - center, d)) > 13.0  # outside the ring
    ring = np.hypot(*(r.xy[r.label == 3] - center).T)
    assert ring.max() <= 13.0 + 2 * 10.0 and ring.min() > 13.0 - 1e-6  # never into the island
    _continuous(r)


def test_u_turn_returns_on_the_other_lane():
    lo = 1.6
    rb = RouteBuilder(lane_offset=lo)
    rb.straight(40)
    rb.u_turn(7.0)
    r = rb.finish(run_out=0.0)
    assert math.isclose(_wrap(r.heading[-1] - math.pi), 0.0, abs_tol=1e-6)
    assert math.isclose(r.xy[-1][1], 2 * lo, abs_tol=1e-6)
    _continuous(r)


def test_s_curve_offsets_sideways_and_keeps_heading():
    rb = RouteBuilder()
    rb.s_curve(12.0, 50.0)
    r = rb.finish(run_out=0.0)
    assert np.allclose(r.xy[-1], [50.0, 12.0], atol=1e-6)
    assert math.isclose(r.heading[-1], 0.0, abs_tol=1e-9)


def test_grade_climbs_and_speed_profile_respects_limits():
    rb = RouteBuilder()
    rb.straight(30)
    rb.set_grade(6.0)
    rb.straight(100)
    rb.set_grade(0.0)
    rb.turn(90, 12, junction="none")
    rb.stop(3.0)
    rb.straight(30)
    r = rb.finish(run_out=10.0)
    climb = r.z[-1] - r.z[0]
    assert 5.0 < climb < 7.0
    lim = SpeedLimits(cruise=9.0, lateral_accel=2.0, accel=1.0, decel=2.0)
    v = speed_limit(r, lim)
    assert np.all(v * v * np.abs(r.curvature) <= lim.lateral_accel + 1e-6)
    assert v[int(r.index_at(r.stops[0][0]))] == 0.0
    a = np.diff(v**2) / (2 * np.diff(r.s))
    assert a.max() <= lim.accel + 1e-6 and a.min() >= -lim.decel - 1e-6
    timing = scripted_timing(r, lim)
    assert np.all(np.diff(timing.t) > 0) and np.all(np.diff(timing.s) >= 0)
    # standing for the stop: the time at the stop position jumps by its duration
    s_stop = r.stops[0][0]
    assert timing.time_at(s_stop + 0.5) - timing.time_at(s_stop - 0.5) > 3.0
