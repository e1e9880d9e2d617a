"""The car is physics, not a teleported camera: lateral velocity near zero on straights, visible and
bounded tyre slip in turns, some roll and pitch, stops held, the path followed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.drive import physics_run
from sim.vehicle import ackermann
from tests.sim.conftest import scenario_path


def _drive(name: str) -> dict[str, np.ndarray]:
    run = physics_run(scenario_path(name))
    n = run.default_frames()
    cols: dict[str, list] = {k: [] for k in ("t", "vf", "vl", "roll", "pitch", "kappa", "straight", "xtrack", "holding", "z")}
    r = run.route
    for t in run.times(n):
        tr = run.advance(float(t))
        i = run.driver.state.i_path
        yaw, pitch, roll = Rotation.from_matrix(tr.R).as_euler("ZYX")
        # on a straight: no curvature within 25 m behind and ahead of the car
        lo, hi = r.index_at(r.s[i] - 25.0), r.index_at(r.s[i] + 25.0)
        h = r.heading[i]
        cols["t"].append(t)
        cols["vf"].append(tr.v_body[0])
        cols["vl"].append(tr.v_body[1])
        cols["roll"].append(roll)
        cols["pitch"].append(pitch)
        cols["kappa"].append(abs(r.curvature[i]))
        cols["straight"].append(np.abs(r.curvature[lo : hi + 1]).max() == 0.0)
        cols["xtrack"].append(-(tr.p[0] - r.xy[i, 0]) * math.sin(h) + (tr.p[1] - r.xy[i, 1]) * math.cos(h))
        cols["holding"].append(run.driver.state.holding)
        cols["z"].append(tr.p[2] - r.z[i])
    return {k: np.array(v) for k, v in cols.items()}


@pytest.mark.parametrize("name", ["turn_90", "roundabout", "u_turn", "s_curve"])
def test_lateral_velocity_zero_on_straights_and_bounded_slip_in_turns(name):
    d = _drive(name)
    moving = d["vf"] > 1.0
    straight = d["straight"] & moving
    turning = (d["kappa"] > 1.0 / 60.0) & moving
    assert straight.sum() > 50 and turning.sum() > 20
    assert np.sqrt(np.mean(d["vl"][straight] ** 2)) < 0.005
    assert np.abs(d["vl"][straight]).max() < 0.01
    slip = np.degrees(np.abs(np.arctan2(d["vl"], np.maximum(d["vf"], 0.1))))
    if name != "s_curve":  # tight turns (radius 6-13 m at 1.8 m/s^2): real tyres slip a little
        assert np.sqrt(np.mean(d["vl"][turning] ** 2)) > 0.02, "no visible slip in the turns"
    assert np.abs(d["vl"][turning]).max() < 0.3
    assert slip[turning].max() < 3.0
    # the body rolls in the turns and pitches when braking, a little
    assert 0.2 < np.degrees(np.abs(d["roll"][turning])).max() < 4.0
    assert np.degrees(np.abs(d["pitch"])).max() < 3.0
    assert np.abs(d["xtrack"]).max() < 0.5  # pure pursuit keeps to the lane


def test_stops_are_held_still():
    d = _drive("stop_and_go")
    held = d["holding"]
    assert held.sum() > 60  # 4 s + 3 s standing (and the start is from rest)
    settled = held & np.r_[np.zeros(5, bool), np.lib.stride_tricks.sliding_window_view(held, 6).all(axis=1)]
    assert settled.sum() > 40
    assert np.abs(d["vf"][settled]).max() < 0.01  # standing still once the brake has held for half a second
    assert d["vf"].max() > 7.0


def test_hill_climb_follows_the_grade():
    d = _drive("hill")
    assert np.abs(d["z"] - 0.31).max() < 0.03  # wheels on the height field: rear axle at wheel-centre height over the road
    climbing = (d["t"] > 9.0) & (d["t"] < 17.0)
    assert np.allclose(np.degrees(d["pitch"][climbing]), -np.degrees(np.arctan(0.07)), atol=0.5)  # nose up: pitch < 0


def test_ackermann_wheels_share_one_turning_centre():
    L, t = 2.71, 1.55
    left, right = ackermann(0.2, L, t)
    R = L / math.tan(0.2)
    assert left > 0.2 > right > 0
    assert math.isclose(L / math.tan(left), R - t / 2, rel_tol=1e-12)
    assert math.isclose(L / math.tan(right), R + t / 2, rel_tol=1e-12)
    assert ackermann(-0.2, L, t) == pytest.approx((-right, -left))
