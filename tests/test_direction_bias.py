"""VO's direction-of-travel bias turned out before NHC (beyond the paper; stereovo/direction_bias.py).

The synthetic drives give VO a lateral-only velocity bias (``VONoise(bias_mode="lateral")``: on tx
alone, no yaw-rate error with it), what a rotation of camera 0's frame does to every translation and
what the real extracts show (results/kitti/error_sources.md). The paper's NHC reads it through R_pnp's
correlation as heading and makes the drive several times worse; with ``[direction_bias] estimate``
the bias is learned on the straights and turned out, and NHC cuts VO's error instead. The mutant
turns the wrong way.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import stereovo.filter as filter_module
from stereovo import synthetic as sy
from stereovo.config import Config, DirectionBiasConfig, NHCConfig
from stereovo.direction_bias import DirectionBiasEstimate, turn_velocity
from stereovo.errors import StereoVOError
from stereovo.filter import run_filter

BIAS = 0.05  # m/s of lateral-only VO bias at 10 m/s: a direction 5 mrad to the right


def with_option(**keys) -> Config:
    cfg = Config()
    cfg.direction_bias.estimate = True
    for k, v in keys.items():
        setattr(cfg.direction_bias, k, v)
    return cfg


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.floats(0.5, 30.0), st.floats(-0.05, 0.05))
def test_turn_velocity_lowers_the_direction_by_b_and_keeps_the_rest(vx, vy, vz, b):
    v = np.array([vx, vy, vz])
    out = turn_velocity(v, b)
    assert np.arctan2(out[0], out[2]) == pytest.approx(np.arctan2(vx, vz) - b, abs=1e-12)
    assert np.linalg.norm(out) == pytest.approx(np.linalg.norm(v))
    assert out[1] == vy


def test_the_estimate_is_the_posterior_mean_of_the_straight_fast_epochs():
    rng = np.random.default_rng(3)
    est = DirectionBiasEstimate(DirectionBiasConfig(estimate=True, prior_sigma=0.004), NHCConfig())
    counted = []
    for k in range(60):
        a = 0.003 + 0.002 * rng.standard_normal()
        speed = 8.0 if k % 5 else 1.0  # every fifth epoch too slow
        yaw_rate = 0.001 if k % 7 else 0.01  # every seventh turning
        v = speed * np.array([np.sin(a), 0.0, np.cos(a)])
        took = est.add(v, np.array([0.0, yaw_rate, 0.0]), 0.1)
        assert took == (speed > 2.0 and yaw_rate < 0.005)
        if took:
            counted.append(a)
    a = np.array(counted)
    s2 = a.var(ddof=1)
    assert est.epochs == len(a)
    assert est.value == pytest.approx(a.sum() / (len(a) + s2 / 0.004**2))
    assert est.variance == pytest.approx(1.0 / (1.0 / 0.004**2 + len(a) / s2))


def test_an_empty_estimate_is_zero_with_its_prior_variance():
    est = DirectionBiasEstimate(DirectionBiasConfig(estimate=True, prior_sigma=0.005), NHCConfig())
    assert est.value == 0.0 and est.variance == pytest.approx(0.005**2)


def drive(seed: int) -> sy.SyntheticDrive:
    return sy.make_drive([sy.straight(300, 10)], sy.VONoise(lateral_bias=BIAS, bias_mode="lateral", seed=seed))


def rms_of(run, d) -> tuple[float, float]:
    return (sy.rms(sy.horizontal_errors(run.T_ecef_cam0_vo, d.reference)),
            sy.rms(sy.horizontal_errors(run.T_ecef_cam0_vo_nhc, d.reference)))  # fmt: skip


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_direction_bias_is_learned_turned_out_and_nhc_then_cuts_the_error(seed):
    d = drive(seed)
    vo, paper = rms_of(run_filter(d.T_ecef_cam0[0], d.motions), d)
    run = run_filter(d.T_ecef_cam0[0], d.motions, with_option())
    _, option = rms_of(run, d)
    assert paper > 2.0 * vo  # the harm it is for: NHC steers the heading by the bias
    assert option < 0.5 * vo, f"VO {vo:.3f} m, VO+NHC with the option {option:.3f} m"
    assert run.epochs[-1].direction_bias == pytest.approx(BIAS / 10.0, abs=0.5e-3)


def test_mutation_turning_the_wrong_way_makes_it_worse_than_vo(monkeypatch):
    d = drive(1)
    monkeypatch.setattr(filter_module, "turn_velocity", lambda v, b: turn_velocity(v, -b))
    vo, option = rms_of(run_filter(d.T_ecef_cam0[0], d.motions, with_option()), d)
    assert option > vo


def test_without_the_option_the_filter_is_unchanged():
    d = drive(2)
    off = run_filter(d.T_ecef_cam0[0], d.motions)
    cfg = Config()
    cfg.direction_bias.prior_sigma = 0.02  # keys of a switched-off option change nothing
    again = run_filter(d.T_ecef_cam0[0], d.motions, cfg)
    assert np.array_equal(off.T_ecef_cam0_vo_nhc, again.T_ecef_cam0_vo_nhc)
    assert all(e.direction_bias == 0.0 for e in off.epochs)


def test_it_refuses_to_be_combined_with_the_mount_yaw_estimate():
    cfg = with_option()
    cfg.mount_yaw.estimate = True
    d = drive(1)
    with pytest.raises(StereoVOError, match=r"\[direction_bias\] estimate and \[mount_yaw\] estimate"):
        run_filter(d.T_ecef_cam0[0], d.motions, cfg)


@pytest.mark.parametrize("key, value", [("prior_sigma", 0.0), ("max_yaw_rate", -0.01), ("min_speed", -1.0)])
def test_a_bad_value_names_its_key(key, value):
    with pytest.raises(StereoVOError, match=rf"\[direction_bias\] {key}"):
        Config.from_dict({"direction_bias": {"estimate": True, key: value}})
