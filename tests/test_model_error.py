"""The model-error estimate (stereovo/model_error.py): VO's error beyond R_pnp from NHC's innovations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stereovo.config import Config
from stereovo.filter import run_filter
from stereovo.model_error import ModelErrorEstimate
from stereovo.synthetic import VONoise, horizontal_errors, make_drive, rms, straight


def test_estimate_recovers_the_excess_innovation_spread():
    rng = np.random.default_rng(0)
    S0 = 0.012**2  # R_pnp's lateral-velocity variance plus sigma_nhc^2
    est = ModelErrorEstimate(window=400, min_epochs=10)
    for y in rng.normal(0.0, np.sqrt(S0 + 0.04**2), 400):
        est.add(y, S0)
    assert est.lateral_velocity_sigma == pytest.approx(0.04, rel=0.1)
    F = est.floor(0.1)
    np.testing.assert_allclose(np.diag(F)[3:], (0.1 * est.lateral_velocity_sigma) ** 2)
    assert not np.diag(F)[:3].any() and not (F - np.diag(np.diag(F))).any()


def test_estimate_is_zero_where_the_innovations_are_as_predicted():
    rng = np.random.default_rng(1)
    S0 = 0.012**2
    est = ModelErrorEstimate(window=100, min_epochs=10)
    for y in rng.normal(0.0, np.sqrt(S0), 100):
        est.add(y, S0)
    assert est.lateral_velocity_sigma == 0.0  # within the estimate's own noise of what R_pnp predicts


def test_estimate_waits_for_min_epochs_and_ignores_non_finite_samples():
    est = ModelErrorEstimate(window=100, min_epochs=10)
    for k in range(9):
        est.add((-1.0) ** k, 1e-4)
    est.add(float("nan"), 1e-4)
    assert est.lateral_velocity_sigma == 0.0 and not est.floor(0.1).any()
    est.add(-1.0, 1e-4)
    assert est.lateral_velocity_sigma > 0.9


def test_a_steady_bias_is_not_counted_as_spread():
    """A constant lateral innovation is a bias, which the paper's NHC removes through R_pnp's
    correlation where it lies along VO's own error structure: it must not dilute that correlation."""
    rng = np.random.default_rng(2)
    S0 = 0.012**2
    est = ModelErrorEstimate(window=100, min_epochs=10)
    for y in 0.2 + rng.normal(0.0, np.sqrt(S0), 100):
        est.add(y, S0)
    assert est.lateral_velocity_sigma < 0.5 * np.sqrt(S0)


def _kitti_like(motions, rng, sigma_rotation=0.2e-3, sigma_translation=4.7e-3, lateral_bias=0.03):
    """VO errors as measured on KITTI raw 0039 (results/kitti/vo_bias.md): beside the pixel-noise
    error R_pnp describes, a per-epoch error common to all features (0.19 mrad, 4.7 mm) and a lateral
    velocity bias of a few cm/s, none of which R_pnp knows of."""
    out = []
    for m in motions:
        if m.R_pnp is None:
            out.append(m)
            continue
        T = m.T + rng.normal(0.0, sigma_translation, 3)
        T[0] -= lateral_bias * m.dt  # v_x = -tx/dt
        out.append(dataclasses.replace(m, angles=m.angles + rng.normal(0.0, sigma_rotation, 3), T=T))
    return out


def _nhc_over_vo(drive, motions, adaptive: bool) -> float:
    cfg = Config()
    cfg.filter.adaptive_model_error = adaptive
    r = run_filter(drive.T_ecef_cam0[0], motions, cfg)
    return rms(horizontal_errors(r.T_ecef_cam0_vo_nhc, drive.reference)) / rms(horizontal_errors(r.T_ecef_cam0_vo, drive.reference))


@pytest.mark.parametrize("seed", range(3))
def test_nhc_helps_with_kitti_like_vo_errors_where_the_papers_filter_hurts(seed):
    """The real drive's failure reproduced: with errors R_pnp does not describe, the paper's filter
    (the mutant, adaptive_model_error = false) turns NHC's lateral innovations into yaw-rate
    corrections through R_pnp's claimed correlation and ends worse than VO alone; with the estimate,
    NHC removes the lateral error and helps (measured over 8 seeds: 1.89x and 0.35x of VO)."""
    drive = make_drive([straight(300, 8)], VONoise(seed=seed, sigma_px=0.2))
    motions = _kitti_like(drive.motions, np.random.default_rng(100 + seed))
    assert _nhc_over_vo(drive, motions, adaptive=False) > 1.2
    assert _nhc_over_vo(drive, motions, adaptive=True) < 0.8


@pytest.mark.parametrize("seed", range(2))
def test_a_drive_whose_vo_errs_as_r_pnp_says_keeps_the_papers_filter(seed):
    drive = make_drive([straight(300, 8)], VONoise(seed=seed, sigma_px=0.2))
    paper, adaptive = (_nhc_over_vo(drive, drive.motions, a) for a in (False, True))
    assert adaptive == pytest.approx(paper, rel=0.02)


def _drives_with_a_false_excess() -> int:
    """Of 12 clean synthetic straights (R_pnp exact: any excess is the estimate's own noise), how many
    see a model-error floor at some epoch."""
    from stereovo.filter import VONHCFilter

    fired = 0
    for seed in range(4):
        for rho in (-0.77, 0.0, 0.8):
            d = make_drive([straight(400, 5.0)], VONoise(sigma_px=1.5, rho=rho, seed=seed))
            f = VONHCFilter(d.T_ecef_cam0[0], Config())
            fired += any(f.step(m) is not None and f.model_error.lateral_velocity_sigma > 0 for m in d.motions)
    return fired


def test_the_estimate_is_not_fooled_by_its_own_noise_on_clean_drives(monkeypatch):
    """The estimate is tested at every epoch over a sliding window: a threshold fixed at 1.5 x S_0 (2
    standard errors at n = 100, the former default) sees an excess on most clean drives at some
    epoch (the mutant); the threshold that follows the number of samples on at most one of 12."""
    import stereovo.model_error as me

    assert _drives_with_a_false_excess() <= 1
    monkeypatch.setattr(me, "significant_excess", lambda n: 1.5)
    assert _drives_with_a_false_excess() >= 6
