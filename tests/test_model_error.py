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


def test_an_excess_within_the_cap_scales_r_pnp_and_the_rest_is_the_floor():
    """The split of the excess (model_error.py): spread^2 - sigma_nhc^2 = k^2 P + sigma_v^2, k <= scale_cap."""
    rng = np.random.default_rng(3)
    P, R_nhc = 0.008**2, 0.005**2  # R_pnp's lateral-velocity variance of the innovation, sigma_nhc^2
    for k_true, extra in ((1.5, 0.0), (1.5, 0.05)):
        y = rng.normal(0.0, np.sqrt(k_true**2 * P + extra**2 + R_nhc), 20000)
        for cap in (1.7, 1.0):
            est = ModelErrorEstimate(window=20000, min_epochs=10, scale_cap=cap)
            for v in y:
                est.add(v, P + R_nhc, R_nhc)
            spread2 = k_true**2 * P + extra**2
            k2 = min(spread2 / P, cap**2)
            assert est.R_pnp_scale == pytest.approx(k2, rel=0.1)
            assert est.lateral_velocity_sigma == pytest.approx(np.sqrt(spread2 - k2 * P), rel=0.1, abs=1e-3)
            R_pnp = np.diag([1e-8] * 3 + [1e-6] * 3) + 1e-9
            np.testing.assert_allclose(est.covariance(R_pnp, 0.1), est.R_pnp_scale * R_pnp + est.floor(0.1))
    with pytest.raises(ValueError, match="scale_cap"):
        ModelErrorEstimate(window=10, min_epochs=1, scale_cap=0.5)


def test_an_r_pnp_too_small_as_a_whole_keeps_its_correlation_for_nhc():
    """VO errs along R_pnp's structure, R_pnp 1.6 times too small in every sigma (as exact truth
    measures on the rendered drives with KITTI-like images), with a lateral bias along that structure
    (the lateral-translation / yaw ambiguity). Scaling R_pnp as a whole keeps the correlation through
    which NHC corrects the heading; the mutant (scale_cap = 1, the former estimate: all of the
    excess a lateral floor) dilutes it. Measured over 6 seeds: 0.22 against 0.48 of VO (geometric means)."""
    k = 1.6
    default, mutant = [], []
    for seed in range(4):
        drive = make_drive([straight(400, 8)], VONoise(sigma_px=0.5 * k, seed=seed, lateral_bias_sigmas=1.0))
        small = [m if m.R_pnp is None else dataclasses.replace(m, R_pnp=m.R_pnp / k**2) for m in drive.motions]
        default.append(_nhc_over_vo(drive, small, adaptive=True))
        mutant.append(_nhc_over_vo(drive, small, adaptive=True, scale_cap=1.0))
    assert Config().filter.model_error_scale_cap >= k
    assert all(d < m for d, m in zip(default, mutant)), (default, mutant)
    assert np.exp(np.mean(np.log(default))) < 0.6 * np.exp(np.mean(np.log(mutant))), (default, mutant)


def test_estimate_is_zero_where_the_innovations_are_as_predicted():
    rng = np.random.default_rng(1)
    S0 = 0.012**2
    est = ModelErrorEstimate(window=100, min_epochs=10)
    for y in rng.normal(0.0, np.sqrt(S0), 100):
        est.add(y, S0)
    assert est.lateral_velocity_sigma == 0.0  # within the estimate's own noise of what R_pnp predicts
    assert not est.acts and np.array_equal(est.covariance(np.eye(6), 0.1), np.eye(6))


def test_estimate_waits_for_min_epochs_and_ignores_non_finite_samples():
    est = ModelErrorEstimate(window=100, min_epochs=10)
    for k in range(9):
        est.add((-1.0) ** k, 1e-4)
    est.add(float("nan"), 1e-4)
    assert est.lateral_velocity_sigma == 0.0 and not est.floor(0.1).any() and not est.acts
    est.add(-1.0, 1e-4)
    assert est.lateral_velocity_sigma > 0.9 and est.acts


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


def _nhc_over_vo(drive, motions, adaptive: bool, scale_cap: float | None = None) -> float:
    """VO+NHC / VO horizontal RMS; ``scale_cap`` None: the default's."""
    cfg = Config()
    cfg.filter.adaptive_model_error = adaptive
    if scale_cap is not None:
        cfg.filter.model_error_scale_cap = scale_cap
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


def _sees_an_excess(est: ModelErrorEstimate) -> bool:
    return est.R_pnp_scale > 1.0 or est.lateral_velocity_sigma > 0.0


def _drives_with_a_false_excess() -> int:
    """Of 12 clean synthetic straights (R_pnp exact: any excess is the estimate's own noise), how many
    see a model error (a scale of R_pnp or a floor) at some epoch."""
    from stereovo.filter import VONHCFilter

    fired = 0
    for seed in range(4):
        for rho in (-0.77, 0.0, 0.8):
            d = make_drive([straight(400, 5.0)], VONoise(sigma_px=1.5, rho=rho, seed=seed))
            f = VONHCFilter(d.T_ecef_cam0[0], Config())
            fired += any(f.step(m) is not None and _sees_an_excess(f.model_error) for m in d.motions)
    return fired


def test_the_estimate_is_not_fooled_by_its_own_noise_on_clean_drives(monkeypatch):
    """The estimate is tested at every epoch over a sliding window: a threshold fixed at 1.5 x S_0 (2
    standard errors at n = 100, the former default) sees an excess on most clean drives at some
    epoch (the mutant); the threshold that follows the number of samples on at most one of 12."""
    import stereovo.model_error as me

    assert _drives_with_a_false_excess() <= 1
    monkeypatch.setattr(me, "significant_excess", lambda n: 1.5)
    assert _drives_with_a_false_excess() >= 6
