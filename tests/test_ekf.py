"""The error-state EKF and its epoch: VO-alone equivalence, VO update, consistency (NEES), failed
epochs, bad input, the epoch order of docs/PAPER-NOTES.md note 6 and the correlation ablation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from stereovo.config import Config
from stereovo.ekf import ErrorStateEKF, H_VO, process_noise, vo_measurement
from stereovo.errors import StereoVOError
from stereovo.filter import VONHCFilter, run_filter
from stereovo.odometry import accumulate as accumulate_vo
from stereovo.mechanisation import euler_rotation, so3_exp, so3_log
from stereovo.synthetic import (
    VONoise,
    heading_errors,
    horizontal_errors,
    make_drive,
    rms,
    straight,
    turn,
)
from stereovo.types import Motion, MotionStatus


def config(**nhc) -> Config:
    cfg = Config()
    for k, v in nhc.items():
        setattr(cfg.nhc, k, v)
    return cfg


def mixed_drive(seed: int = 0, **kw):
    segs = [straight(60, 10), turn(np.pi / 2, 0.25, 7), straight(40, 12), turn(-1.0, 0.15, 8), straight(30, 6)]
    return make_drive(segs, VONoise(seed=seed, **kw), wobble=0.01)


# ------------------------------------------------------------------ VO alone is the Z = 0 filter
def test_nhc_disabled_filter_equals_accumulated_vo():
    d = mixed_drive(1)
    run = run_filter(d.T_ecef_cam0[0], d.motions, config(enabled=False))
    acc = accumulate_vo(d.T_ecef_cam0[0], d.motions)[1:]
    assert np.max(np.abs(run.T_ecef_cam0_vo_nhc[:, :3, 3] - acc[:, :3, 3])) < 1e-6
    assert np.max(np.abs(run.T_ecef_cam0_vo_nhc[:, :3, :3] - acc[:, :3, :3])) < 1e-12
    assert not run.nhc_applied.any()
    # and VO alone differs from the truth (the drive is noisy): the equality is not trivial
    assert rms(horizontal_errors(acc, d.reference)) > 1e-3


def test_vo_alone_output_is_unchanged_by_nhc():
    d = mixed_drive(2)
    on = run_filter(d.T_ecef_cam0[0], d.motions, config(enabled=True))
    acc = accumulate_vo(d.T_ecef_cam0[0], d.motions)[1:]
    assert np.max(np.abs(on.T_ecef_cam0_vo - acc)) < 1e-6
    assert on.nhc_applied.any()
    assert np.max(np.abs(on.T_ecef_cam0_vo_nhc[:, :3, 3] - acc[:, :3, 3])) > 1e-3


def test_vo_update_shapes_P_and_leaves_the_state_at_zero():
    d = mixed_drive(3)
    m = d.motions[5]
    ekf = ErrorStateEKF(Config().filter)
    ekf.add_process_noise(m.dt)
    P_prior = ekf.P.copy()
    meas = vo_measurement(m.angles, m.dt, m.R_pnp)
    ekf.update(meas)
    assert ekf.kf.x.shape == (12, 1)  # z passed as a column: x did not broadcast into a matrix
    assert np.all(ekf.x == 0.0)
    # the posterior of (dv, domega) in information form, computed independently of filterpy
    S = H_VO @ P_prior @ H_VO.T
    expected = np.linalg.inv(np.linalg.inv(S) + np.linalg.inv(meas.R))
    assert H_VO @ ekf.P @ H_VO.T == pytest.approx(expected, rel=1e-6, abs=1e-14)
    # with the "large" Q of the paper, the VO covariance dominates
    assert np.diag(H_VO @ ekf.P @ H_VO.T) == pytest.approx(np.diag(meas.R), rel=0.01)


def test_process_noise_is_q_times_dt_on_the_rate_errors():
    cfg = Config().filter
    Q = process_noise(cfg, 0.1)
    assert np.diag(Q)[3:6] == pytest.approx([cfg.q_velocity * 0.1] * 3)
    assert np.diag(Q)[9:12] == pytest.approx([cfg.q_angular_rate * 0.1] * 3)
    assert np.all(np.diag(Q)[[0, 1, 2, 6, 7, 8]] == 0.0)


# ------------------------------------------------------------------ consistency (NEES)
def _random_drive(seed: int, slip: float, wobble: float):
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(6):
        if rng.random() < 0.5:
            segs.append(straight(rng.uniform(20, 80), rng.uniform(3, 15)))
        else:
            segs.append(turn(rng.uniform(-1.5, 1.5), rng.uniform(0.1, 0.4), rng.uniform(3, 10)))
    segs.append(straight(100, 5))  # at least 200 epochs
    rho = None if rng.random() < 0.5 else float(rng.uniform(-0.9, 0.9))
    noise = VONoise(sigma_px=float(rng.uniform(0.5, 2.0)), rho=rho, seed=seed)
    return make_drive(segs, noise, slip_sigma=slip, wobble=wobble)


def _nees(seed: int, cfg: Config, slip: float, wobble: float, rpnp_scale: float = 1.0, n: int = 150) -> np.ndarray:
    """NEES of the 12 error states at each epoch of one random drive.

    Errors as the filter defines them (docs/filter.md): dr = r_t - r, eps = Log(R_t R^T),
    dv = v_t - v, and the true epoch rotation = estimated rotation @ Exp(domega dt).
    """
    d = _random_drive(seed, slip, wobble)
    f = VONHCFilter(d.T_ecef_cam0[0], cfg)
    out = []
    for k in range(1, n + 1):
        m, mt = d.motions[k], d.true_motions[k]
        ep = f.step(replace(m, R_pnp=m.R_pnp * rpnp_scale) if k else m)
        Tt, Te = d.T_ecef_cam0[k], ep.T_ecef_cam0
        dR_est = euler_rotation(m.angles).T @ so3_exp((ep.omega_ec_c - ep.omega_vo) * m.dt)
        e = np.concatenate([
            Tt[:3, 3] - Te[:3, 3],
            -mt.T / mt.dt - ep.v_c,
            so3_log(Tt[:3, :3] @ Te[:3, :3].T),
            so3_log(dR_est.T @ euler_rotation(mt.angles).T) / m.dt,
        ])  # fmt: skip
        out.append(e @ np.linalg.solve(ep.P, e))
    return np.array(out)


def _fraction_in_band(cfg: Config, slip: float, wobble: float, runs: int = 16, rpnp_scale: float = 1.0) -> float:
    nees = np.mean([_nees(s, cfg, slip, wobble, rpnp_scale) for s in range(runs)], axis=0)
    lo, hi = chi2.ppf([0.005, 0.995], 12 * runs) / runs  # two-sided 99% band of the ensemble mean
    return float(np.mean((nees > lo) & (nees < hi)))


def test_nees_within_chi2_band_vo_only():
    # 3-D motion: the body pitches and rolls about the rear axle
    assert _fraction_in_band(config(enabled=False), slip=0.0, wobble=0.01) >= 0.95


def test_nees_within_chi2_band_with_nhc():
    # the truth's lateral velocity is white with the sigma the filter assumes for NHC; no body roll,
    # which would move the camera sideways (a violation of the camera-frame NHC, see docs/filter.md)
    cfg = config(enabled=True, lateral_sigma=0.01, yaw_rate_threshold=0.05)
    assert _fraction_in_band(cfg, slip=0.01, wobble=0.0) >= 0.95


def test_nees_check_detects_an_overconfident_filter():
    # the same check fails when the filter is told R_pnp / 10: the band is not vacuous
    assert _fraction_in_band(config(enabled=False), slip=0.0, wobble=0.01, runs=8, rpnp_scale=0.1) < 0.5


# ------------------------------------------------------------------ failed epochs and bad input
def _stream_with_failure(status: MotionStatus):
    d = make_drive([straight(20, 10)], VONoise(seed=9))
    motions = list(d.motions)
    k = 10
    motions[k] = Motion(index=k, t=motions[k].t, dt=0.1, status=status)
    return d, motions, k


def test_failed_epoch_coasts_with_last_velocity_and_inflates_P():
    d, motions, k = _stream_with_failure(MotionStatus.RANSAC_FAILED)
    f = VONHCFilter(d.T_ecef_cam0[0], Config())
    eps = [f.step(m) for m in motions[: k + 1]]
    before, failed = eps[k - 1], eps[k]
    step = np.linalg.norm(failed.T_ecef_cam0[:3, 3] - before.T_ecef_cam0[:3, 3])
    assert step == pytest.approx(np.linalg.norm(before.v_c) * 0.1, rel=1e-6)  # coasted ~1 m
    assert failed.v_c == pytest.approx(before.v_c)
    assert not failed.nhc_applied
    # no VO update: the velocity variance carries the whole Q of the epoch
    assert np.diag(failed.P)[3] > np.diag(before.P)[3] + 0.9 * Config().filter.q_velocity * 0.1
    # VO alone holds its pose (the failed motion is the identity)
    acc = accumulate_vo(d.T_ecef_cam0[0], motions[: k + 1])
    assert acc[k + 1] == pytest.approx(acc[k])


def test_failed_epoch_holds_without_coasting():
    d, motions, k = _stream_with_failure(MotionStatus.FEW_FEATURES)
    cfg = Config()
    cfg.filter.coast_on_failure = False
    f = VONHCFilter(d.T_ecef_cam0[0], cfg)
    eps = [f.step(m) for m in motions[: k + 1]]
    assert eps[k].T_ecef_cam0 == pytest.approx(eps[k - 1].T_ecef_cam0, abs=1e-9)


def _bridge(motions: list[Motion], k: int) -> list[Motion]:
    """The stream as the front end gives it when frame k is flagged (blank, corrupt): frame k is
    never tracked, so motion k+1 is the composed motion from frame k-1 over dt = t[k+1] - t[k-1]."""
    from stereovo.geometry import R_to_euler

    a, b = motions[k], motions[k + 1]
    T_c_p = b.T_c_p @ a.T_c_p
    bridged = replace(b, dt=b.t - motions[k - 1].t, angles=R_to_euler(T_c_p[:3, :3]), T=T_c_p[:3, 3].copy())
    out = list(motions)
    out[k] = Motion(index=k, t=a.t, dt=a.t - motions[k - 1].t, status=MotionStatus.BAD_FRAME, message="blank")
    out[k + 1] = bridged
    return out


@pytest.mark.parametrize("coast", [True, False])
def test_a_flagged_frame_s_time_is_not_counted_twice(coast):
    """The motion after a flagged frame spans the gap; it is applied from the state before the coasted
    epoch. The old filter applied it in full from the coasted state: each flagged frame added one
    frame's travel (the end position 5 m off after 5 flagged frames at 10 m/s here; on KITTI 00 with
    5 blank frames the VO+NHC path was 87.1 m against 82.6 m clean)."""
    d = make_drive([straight(40, 10)], VONoise(seed=3))
    motions = d.true_motions
    gapped = motions
    for k in (5, 9, 13, 17, 21):
        gapped = _bridge(gapped, k)
    cfg = Config()
    cfg.filter.coast_on_failure = coast
    clean = run_filter(d.T_ecef_cam0[0], motions, cfg)
    run = run_filter(d.T_ecef_cam0[0], gapped, cfg)
    gap = np.linalg.norm(run.T_ecef_cam0_vo_nhc[-1, :3, 3] - clean.T_ecef_cam0_vo_nhc[-1, :3, 3])
    assert gap < 1e-3, gap  # old: 5.0 m with coasting
    step = np.linalg.norm(run.T_ecef_cam0_vo_nhc[6, :3, 3] - run.T_ecef_cam0_vo_nhc[4, :3, 3])
    assert step == pytest.approx(2.0, abs=1e-3)  # frames 4 -> 6 at 10 m/s, whatever epoch 5 predicted
    # the coasted epoch itself is still the constant-velocity prediction
    if coast:
        assert np.linalg.norm(run.T_ecef_cam0_vo_nhc[5, :3, 3] - clean.T_ecef_cam0_vo_nhc[5, :3, 3]) < 1e-3


def test_first_motion_changes_nothing():
    d = make_drive([straight(5, 10)], VONoise(seed=1))
    f = VONHCFilter(d.T_ecef_cam0[0], Config())
    ep = f.step(d.motions[0])
    assert d.motions[0].status is MotionStatus.FIRST
    assert np.array_equal(ep.T_ecef_cam0, d.T_ecef_cam0[0])


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(R_pnp=None), "must carry R_pnp"),
        (dict(R_pnp=np.eye(3)), "6x6"),
        (dict(R_pnp=np.full((6, 6), np.nan)), "finite 6x6"),
        (dict(R_pnp=-np.eye(6)), "positive diagonal"),
        (dict(dt=0.0), "dt=0.0"),
        (dict(angles=np.array([np.nan, 0.0, 0.0])), "3 finite numbers"),
    ],
)
def test_bad_motion_gets_an_error_naming_the_frame(change, words):
    d = make_drive([straight(5, 10)], VONoise(seed=1))
    f = VONHCFilter(d.T_ecef_cam0[0], Config())
    with pytest.raises(StereoVOError, match=rf"frame 3 .*{words}"):
        f.step(replace(d.motions[3], **change))


def test_bad_order_in_config_is_named():
    cfg = Config()
    cfg.filter.order = "sideways"
    with pytest.raises(StereoVOError, match="order"):
        VONHCFilter(np.eye(4), cfg)


def test_config_reads_filter_and_nhc_sections_from_toml(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[filter]\nq_velocity = 5\ncoast_on_failure = false\n[nhc]\nlever_arm = [0, 1.4, -1.1]\nvertical = true\n")
    cfg = Config.from_toml(p)
    assert cfg.filter.q_velocity == 5.0 and cfg.filter.coast_on_failure is False
    assert cfg.nhc.lever_arm == (0.0, 1.4, -1.1) and cfg.nhc.vertical
    p.write_text("[nhc]\nlever_arm = [0, 1.4]\n")
    with pytest.raises(StereoVOError, match=r"c.toml: \[nhc\] lever_arm must be a list of 3 numbers"):
        Config.from_toml(p)


@pytest.mark.parametrize(
    "toml, words",
    [
        ("[tracking]\nmax_features = -1", r"\[tracking\] max_features must be at least 1, got -1"),
        ("[motion]\nransac_iterations = -5", r"\[motion\] ransac_iterations must be at least 1, got -5"),
        ("[motion]\nransac_iterations = 0", r"\[motion\] ransac_iterations must be at least 1, got 0"),
        ("[motion]\nransac_iterations = 50.7", r"\[motion\] ransac_iterations must be a whole number, got 50.7"),
        ('[motion]\nweighting = "identiy"', r"\[motion\] weighting must be 'triangulation' or 'identity' or 'tracking', got 'identiy'"),
        ("[motion]\nweighting = 1", r"\[motion\] weighting must be a string"),
        ('[filter]\norder = "sideways"', r"\[filter\] order must be 'update_first' or 'mechanise_first'"),
        ("[filter]\nq_velocity = nan", r"\[filter\] q_velocity must be a finite number, got nan"),
        ("[nhc]\nlateral_sigma = 0", r"\[nhc\] lateral_sigma must be greater than 0.0, got 0.0"),
        ("[nhc]\nlever_arm = [0, inf, 1]", r"\[nhc\] lever_arm must hold finite numbers"),
        ("[tracking]\nquality_level = -0.01", r"\[tracking\] quality_level must be greater than 0.0"),
    ],
)
def test_config_values_the_modules_cannot_use_are_refused_when_read(tmp_path, toml, words):
    """Old code accepted these: max_features = -1 tracked nothing (99 of 99 epochs flagged, yet a
    normal report), ransac_iterations = -5 / 0 / 50.7 and weighting = "identiy" ended at the first
    motion in a traceback (ValueError "negative dimensions are not allowed", "cannot reshape array
    of size 0", TypeError "'float' object cannot be interpreted as an integer", ValueError "unknown
    motion.weighting")."""
    p = tmp_path / "c.toml"
    p.write_text(toml + "\n")
    with pytest.raises(StereoVOError, match=rf"c.toml: {words}"):
        Config.from_toml(p)


def test_every_default_passes_the_config_checks():
    from stereovo.config import LIMITS, MOVED

    cfg = Config.from_dict(Config().to_dict())  # each key read back through the checks
    assert cfg == Config()
    for section, key in list(LIMITS) + list(MOVED.values()):
        assert hasattr(getattr(cfg, section), key), (section, key)  # no stale names in the tables
    for section, key in MOVED:
        assert not hasattr(getattr(cfg, section), key), (section, key)
    assert Config.from_dict({"motion": {"ransac_iterations": 50.0}}).motion.ransac_iterations == 50


# ------------------------------------------------------------------ note 6: the order decides
def _ensemble_ratio(cfg: Config, rho: float, seeds: range, length=600.0, speed=10.0, metric=horizontal_errors):
    vo, nhc = [], []
    for s in seeds:
        d = make_drive([straight(length, speed)], VONoise(rho=rho, seed=s))
        run = run_filter(d.T_ecef_cam0[0], d.motions, cfg)
        vo.append(rms(metric(run.T_ecef_cam0_vo, d.reference)) ** 2)
        nhc.append(rms(metric(run.T_ecef_cam0_vo_nhc, d.reference)) ** 2)
    return float(np.sqrt(np.mean(nhc) / np.mean(vo)))


def test_epoch_order_decides_whether_nhc_reaches_the_pose():
    """docs/PAPER-NOTES.md note 6 on the real filter (20 seeds, 450 m straight at 15 m/s, rho = +0.9)."""
    seeds = range(100, 120)
    update_first = _ensemble_ratio(Config(), 0.9, seeds, 450.0, 15.0)
    literal = Config()
    literal.filter.order = "mechanise_first"
    mechanise_first = _ensemble_ratio(literal, 0.9, seeds, 450.0, 15.0)
    no_correlation = _ensemble_ratio(Config(), 0.0, seeds, 450.0, 15.0)
    print(f"\nhorizontal RMS VO+NHC / VO: update-first {update_first:.2f}, mechanise-first {mechanise_first:.2f}, rho=0 {no_correlation:.2f}")
    assert update_first < 2 / 3
    assert mechanise_first > 0.9
    assert no_correlation > 0.9


def test_ablation_block_diagonal_R_pnp_shrinks_the_heading_gain():
    """With R_pnp's translation-rotation block dropped, NHC can no longer correct the yaw rate."""
    seeds = range(200, 212)
    full = _ensemble_ratio(Config(), None, seeds, 400.0, 12.0, heading_errors)  # the scene's own correlation
    blockdiag_cfg = Config()
    blockdiag_cfg.filter.use_pnp_correlation = False
    blockdiag = _ensemble_ratio(blockdiag_cfg, None, seeds, 400.0, 12.0, heading_errors)
    print(f"\nheading RMS VO+NHC / VO: full R_pnp {full:.2f}, block-diagonal {blockdiag:.2f}")
    assert full < 0.8
    assert blockdiag > 0.95
    assert blockdiag - full > 0.15


# ------------------------------------------------------------------ beyond the paper (off by default)
def test_zupt_pins_the_pose_while_standing_still():
    stop = straight(0.01, 0.001)  # 10 s at 1 mm/s: standing
    d = make_drive([straight(50, 10), stop, straight(50, 10)], VONoise(seed=4))
    cfg = Config()
    cfg.zupt.enabled = True
    run = run_filter(d.T_ecef_cam0[0], d.motions, cfg)
    standing = [k for k, e in enumerate(run.epochs) if e.zupt_applied]
    assert len(standing) > 80  # ~100 epochs of standstill detected, none while driving
    assert all(50 <= k <= 160 for k in standing)
    # on the standstill epochs the filter's pose barely moves, VO alone's moves by its noise
    step = lambda T, k: np.linalg.norm(T[k, :3, 3] - T[k - 1, :3, 3])  # noqa: E731
    filt = np.mean([step(run.T_ecef_cam0_vo_nhc, k) for k in standing])
    vo = np.mean([step(run.T_ecef_cam0_vo, k) for k in standing])
    assert filt < 0.2 * vo


def test_rear_axle_nhc_holds_through_turns():
    """With the lever arm and mid-interval form, NHC can stay on in turns and still help."""
    segs = [straight(100, 10), turn(np.pi / 2, 0.3, 6), straight(100, 10), turn(-np.pi / 2, 0.3, 6), straight(100, 10)]
    vo, cam, rear = [], [], []
    for s in range(8):
        d = make_drive(segs, VONoise(seed=300 + s), camera_forward=1.1)
        on_camera = config(yaw_rate_threshold=np.inf)  # the paper's NHC forced on in turns
        on_axle = config(yaw_rate_threshold=np.inf, lever_arm=(0.0, 1.65, -1.1), mid_interval=True)
        r_cam = run_filter(d.T_ecef_cam0[0], d.motions, on_camera)
        r_axle = run_filter(d.T_ecef_cam0[0], d.motions, on_axle)
        vo.append(rms(horizontal_errors(r_cam.T_ecef_cam0_vo, d.reference)) ** 2)
        cam.append(rms(horizontal_errors(r_cam.T_ecef_cam0_vo_nhc, d.reference)) ** 2)
        rear.append(rms(horizontal_errors(r_axle.T_ecef_cam0_vo_nhc, d.reference)) ** 2)
    vo, cam, rear = (float(np.sqrt(np.mean(x))) for x in (vo, cam, rear))
    print(f"\nturns with NHC on: VO {vo:.3f} m, camera NHC {cam:.3f} m, rear-axle NHC {rear:.3f} m")
    assert cam > 2 * vo  # at the camera the constraint is false in turns (note 7)
    assert rear < vo  # at the rear axle it holds


def test_nees_within_chi2_band_with_rear_axle_nhc_through_turns():
    # beyond the paper: NHC at the rear-axle ground point (camera 1.65 m above it), on in turns too,
    # with body roll: the constraint model then matches the truth and the filter stays consistent
    cfg = config(enabled=True, lateral_sigma=0.01, yaw_rate_threshold=np.inf, lever_arm=(0.0, 1.65, 0.0), mid_interval=True)
    assert _fraction_in_band(cfg, slip=0.01, wobble=0.01) >= 0.95


def test_update_refuses_a_flat_z_that_would_broadcast_x():
    ekf = ErrorStateEKF(Config().filter)
    m = vo_measurement(np.zeros(3), 0.1, np.eye(6) * 1e-6)
    with pytest.raises(ValueError, match="column"):
        ekf.update(type(m)(m.z.ravel(), m.H, m.R))
