"""The metrics on hand-made trajectories whose answers are known in closed form.

Trajectories are camera-0 poses in a local ENU frame; a camera looking along its heading has
x right, y down, z forward, so at heading psi (counter-clockwise from north) its forward axis is
(-sin psi, cos psi, 0) in ENU.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereovo.evaluation import (
    DriveMetrics,
    drive_metrics,
    epoch_errors,
    error_part,
    horizontal_distance,
    kitti_odometry_error,
    kitti_segment_errors,
)

# camera axes in ENU at heading north: x -> east, y -> down, z -> north
R_ENU_CAM_NORTH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

METRICS_JSON_KEYS = {
    "east_rms_m", "north_rms_m", "horizontal_rms_m", "east_max_m", "north_max_m", "horizontal_max_m",
    "distance_m", "relative_horizontal_error_pct", "final_horizontal_error_m", "final_horizontal_error_pct",
    "kitti_t_err_pct", "kitti_r_err_deg_per_100m",
    "frames", "frames_per_second",
}  # fmt: skip


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def drive(n: int, step: float = 1.0, yaw_rate: float = 0.0, climb: float = 0.0) -> np.ndarray:
    """A car driving ``step`` m per frame horizontally, turning ``yaw_rate`` rad per frame, rising ``climb`` m per frame."""
    T = np.empty((n, 4, 4))
    p = np.zeros(3)
    for k in range(n):
        psi = yaw_rate * k
        T[k] = pose(Rz(psi) @ R_ENU_CAM_NORTH, p)
        p = p + np.array([-math.sin(psi) * step, math.cos(psi) * step, climb])
    return T


def shifted(T: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:, :3, 3] += offsets
    return out


# --- the paper's metrics ---------------------------------------------------------------------------


def test_constant_offset_gives_the_offset_as_rms_and_max():
    ref = drive(300, step=1.0, yaw_rate=0.01)  # a curved drive: nothing may depend on straightness
    est = shifted(ref, np.array([3.0, -4.0, 2.0]))
    m = drive_metrics(est, ref)
    assert m.east_rms_m == pytest.approx(3.0) and m.east_max_m == pytest.approx(3.0)
    assert m.north_rms_m == pytest.approx(4.0) and m.north_max_m == pytest.approx(4.0)
    assert m.horizontal_rms_m == pytest.approx(5.0) and m.horizontal_max_m == pytest.approx(5.0)
    assert m.distance_m == pytest.approx(299.0)
    assert m.relative_horizontal_error_pct == pytest.approx(100 * 5.0 / 299.0)
    assert m.frames == 300
    # a constant offset changes no relative pose: the KITTI metric sees nothing
    assert m.kitti_t_err_pct == pytest.approx(0.0, abs=1e-9)
    assert m.kitti_r_err_deg_per_100m == pytest.approx(0.0, abs=1e-6)


def test_errors_are_estimate_minus_reference():
    ref = drive(20)
    est = shifted(ref, np.array([1.5, -0.5, 0.0]))
    err = epoch_errors(est, ref)
    assert np.allclose(err.east, 1.5) and np.allclose(err.north, -0.5)


def test_linear_drift_has_closed_form_rms_and_max():
    n, a, b = 131, 0.02, -0.01  # east and north error grow by a and b metres per epoch
    ref = drive(n, step=1.0)
    k = np.arange(n)
    est = shifted(ref, np.column_stack([a * k, b * k, np.zeros(n)]))
    m = drive_metrics(est, ref)
    mean_k2 = (n - 1) * (2 * n - 1) / 6  # mean of k^2 over k = 0..n-1
    assert m.east_rms_m == pytest.approx(abs(a) * math.sqrt(mean_k2))
    assert m.north_rms_m == pytest.approx(abs(b) * math.sqrt(mean_k2))
    assert m.horizontal_rms_m == pytest.approx(math.hypot(a, b) * math.sqrt(mean_k2))
    assert m.east_max_m == pytest.approx(abs(a) * (n - 1))
    assert m.north_max_m == pytest.approx(abs(b) * (n - 1))
    assert m.horizontal_max_m == pytest.approx(math.hypot(a, b) * (n - 1))
    assert m.final_horizontal_error_m == pytest.approx(math.hypot(a, b) * (n - 1))
    assert m.final_horizontal_error_pct == pytest.approx(100 * math.hypot(a, b) * (n - 1) / (n - 1))
    # north drift along a northbound drive is a scale error, east drift a lateral one: over each
    # 101-frame segment (the first frame farther than 100 m) the error is 101*(a, b) in (x, z)
    assert m.kitti_t_err_pct == pytest.approx(100 * math.hypot(a, b) * 101 / 100)


def test_rotation_about_the_start():
    theta = math.radians(2.0)
    ref = drive(250, step=1.0)  # northbound: position k is (0, k, 0)
    est = np.einsum("ij,njk->nik", pose(Rz(theta), np.zeros(3)), ref)
    m = drive_metrics(est, ref)
    d = np.arange(250.0)
    rms_d = math.sqrt(np.mean(d**2))
    assert m.east_rms_m == pytest.approx(math.sin(theta) * rms_d)
    assert m.north_rms_m == pytest.approx((1 - math.cos(theta)) * rms_d)
    assert m.horizontal_rms_m == pytest.approx(2 * math.sin(theta / 2) * rms_d)
    assert m.horizontal_max_m == pytest.approx(2 * math.sin(theta / 2) * 249)
    # the whole trajectory turned about its start is the same trajectory in another world frame
    assert m.kitti_t_err_pct == pytest.approx(0.0, abs=1e-9)
    assert m.kitti_r_err_deg_per_100m == pytest.approx(0.0, abs=1e-6)


def crabbing(T: np.ndarray, sideways: float) -> np.ndarray:
    """``T`` with each step's translation pushed ``sideways`` m along the camera's x axis (a lateral-
    velocity error): the same rotations, every later pose moved by the sum of the pushes."""
    out = [T[0]]
    for k in range(1, len(T)):
        step = np.linalg.inv(T[k - 1]) @ T[k]
        step[:3, 3] += [sideways, 0.0, 0.0]
        out.append(out[-1] @ step)
    return np.stack(out)


def test_error_parts_separate_heading_drift_from_sideways_drift():
    ref = drive(120, step=1.0, yaw_rate=0.004)
    turned = drive(120, step=1.0, yaw_rate=0.005)  # the same body-frame steps, a yaw-rate error
    crabbed = crabbing(ref, 0.02)  # the same rotations, a lateral-velocity error
    assert np.allclose(error_part(turned, ref, "rotation"), turned)
    assert np.allclose(error_part(turned, ref, "translation"), ref)
    assert np.allclose(error_part(crabbed, ref, "rotation"), ref)
    assert np.allclose(error_part(crabbed, ref, "translation"), crabbed)
    with pytest.raises(ValueError, match="unknown error part"):
        error_part(ref, ref, "scale")


def test_error_parts_add_up_to_the_whole_error_to_first_order():
    ref = drive(150, step=1.0, yaw_rate=0.003)
    both = crabbing(drive(150, step=1.0, yaw_rate=0.0032), 0.003)
    whole = both[:, :3, 3] - ref[:, :3, 3]
    parts = sum(error_part(both, ref, p)[:, :3, 3] - ref[:, :3, 3] for p in ("rotation", "translation"))
    size = np.abs(whole).max()
    assert size > 1.0  # metres: a real error
    assert np.abs(parts - whole).max() < 0.02 * size  # the cross term is second order


def test_distance_is_horizontal_only():
    ref = drive(101, step=1.0, climb=0.5)  # a 1-in-2 climb: the 3-D path is longer by sqrt(1.25)
    assert horizontal_distance(ref) == pytest.approx(100.0)


def test_drive_metrics_keys_are_exactly_metrics_json():
    ref = drive(50)
    d = drive_metrics(shifted(ref, np.array([0.1, 0.0, 0.0])), ref, frames_per_second=12.5).to_dict()
    assert set(d) == METRICS_JSON_KEYS
    assert d["frames_per_second"] == 12.5
    assert d["kitti_t_err_pct"] is None and d["kitti_r_err_deg_per_100m"] is None  # 49 m: too short
    assert all(isinstance(v, (int, float)) for k, v in d.items() if not k.startswith("kitti"))
    assert DriveMetrics.from_dict(d) == DriveMetrics(**d)
    # metrics.json files written before the final error existed still read
    old = {k: v for k, v in d.items() if not k.startswith("final_")}
    assert DriveMetrics.from_dict(old).final_horizontal_error_m is None


def test_standing_still_has_no_relative_error():
    ref = np.repeat(drive(1), 30, axis=0)
    m = drive_metrics(shifted(ref, np.array([0.2, 0.0, 0.0])), ref)
    assert m.distance_m == 0.0 and m.relative_horizontal_error_pct is None
    assert m.final_horizontal_error_m == pytest.approx(0.2) and m.final_horizontal_error_pct is None


def test_mismatched_or_broken_trajectories_are_refused():
    ref = drive(20)
    with pytest.raises(ValueError, match="19 poses, reference 20"):
        drive_metrics(ref[:19], ref)
    bad = ref.copy()
    bad[7, 0, 3] = np.nan
    with pytest.raises(ValueError, match="epoch 7 is not finite"):
        drive_metrics(bad, ref)
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        drive_metrics(ref[:, :3, :], ref)


# --- the KITTI devkit metric: small worked examples --------------------------------------------------


def test_kitti_scale_error_worked_example():
    # Ground truth: 131 frames 1 m apart on a straight line, so frame i is at distance i. A segment
    # of 100 m from frame f ends at the first frame strictly farther than f + 100, i.e. f + 101; such
    # a frame exists for f = 0, 10, 20 (121 <= 130) but not for f = 30. No 200 m segment fits.
    # The estimate is 10 % too long: over each segment it travels 111.1 m for 101 m, so the
    # translation error is 10.1 m over the nominal 100 m: t_err = 10.1 %, r_err = 0.
    ref = drive(131, step=1.0)
    est = ref.copy()
    est[:, :3, 3] *= 1.1
    seg = kitti_segment_errors(ref, est)
    assert seg[:, 0].tolist() == [0, 10, 20] and seg[:, 1].tolist() == [100, 100, 100]
    res = kitti_odometry_error(ref, est)
    assert res.t_err_pct == pytest.approx(10.1)
    assert res.r_err_deg_per_100m == pytest.approx(0.0, abs=1e-6)


def test_kitti_averages_over_all_lengths_worked_example():
    # 312 frames 1 m apart (311 m): 100 m segments start at 0..210 (22 of them), 200 m at 0..110 (12),
    # 300 m at 0 and 10 (2); each ends L + 1 frames later. A 2 % scale error gives
    # t_err = 0.02 (L + 1) / L on a segment of length L; the devkit averages all 36 segments.
    ref = drive(312, step=1.0)
    est = ref.copy()
    est[:, :3, 3] *= 1.02
    expected = (22 * 0.02 * 101 / 100 + 12 * 0.02 * 201 / 200 + 2 * 0.02 * 301 / 300) / 36
    res = kitti_odometry_error(ref, est)
    assert len(res.segments) == 36
    assert res.t_err == pytest.approx(expected)


def test_kitti_constant_turn_worked_example():
    # The estimate turns phi about camera y (yaw) every frame while the truth drives straight, both
    # 1 m per frame. Over a 101-frame segment the estimate's heading is off by 101 phi, and its
    # chord is sum_j Ry(j phi) e_z = (sum sin(j phi), 0, sum cos(j phi)), j = 0..100, in closed form.
    phi, n = 0.001, 131
    ref = drive(n, step=1.0)
    est = np.empty_like(ref)
    est[0] = ref[0]
    step = pose(Ry(phi), [0.0, 0.0, 1.0])
    for k in range(1, n):
        est[k] = est[k - 1] @ step
    m = 101
    s = math.sin(m * phi / 2) / math.sin(phi / 2)
    chord = np.array([s * math.sin((m - 1) * phi / 2), 0.0, s * math.cos((m - 1) * phi / 2)])
    t_err = np.linalg.norm(np.array([0.0, 0.0, 101.0]) - chord) / 100
    res = kitti_odometry_error(ref, est)
    assert len(res.segments) == 3
    assert res.t_err == pytest.approx(t_err, rel=1e-6)
    assert res.r_err == pytest.approx(101 * phi / 100, rel=1e-6)
    assert res.r_err_deg_per_100m == pytest.approx(math.degrees(101 * phi), rel=1e-6)


def test_kitti_needs_a_frame_strictly_beyond_100_m():
    ref = drive(101, step=1.0)  # exactly 100 m: the devkit's strict '>' finds no last frame
    assert kitti_odometry_error(ref, ref) is None
    ref = drive(102, step=1.0)  # 101 m: one segment, 0 -> 101
    assert kitti_segment_errors(ref, ref)[:, :2].tolist() == [[0, 100]]


# --- property: the KITTI metric does not see the world frame of the estimate --------------------------


def assert_world_frame_invariant(metric, ref: np.ndarray, est: np.ndarray, G: np.ndarray) -> None:
    """``metric(ref, est)`` must not change when the whole estimate is expressed in another frame G."""
    a, b = metric(ref, est), metric(ref, np.einsum("ij,njk->nik", G, est))
    assert a == pytest.approx(b, rel=1e-6, abs=1e-9)


def _kitti_pair(ref, est):
    r = kitti_odometry_error(ref, est)
    return (r.t_err, r.r_err)


def _frame(yaw, pitch, tx, ty):
    return pose(Rz(yaw) @ Ry(pitch), [tx, ty, 0.0])


REF_TURNING = drive(140, step=1.0, yaw_rate=0.004)
EST_TURNING = drive(140, step=1.03, yaw_rate=0.005)


@settings(max_examples=25, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    pitch=st.floats(-0.5, 0.5),
    tx=st.floats(-1e3, 1e3),
    ty=st.floats(-1e3, 1e3),
)
def test_kitti_metric_is_independent_of_the_estimates_world_frame(yaw, pitch, tx, ty):
    assert_world_frame_invariant(_kitti_pair, REF_TURNING, EST_TURNING, _frame(yaw, pitch, tx, ty))


def test_mutation_absolute_pose_errors_break_the_invariance():
    """A broken metric that compares absolute poses instead of segments must fail the property."""

    def absolute(ref, est):
        E = np.linalg.inv(est[-1]) @ ref[-1]
        return (float(np.linalg.norm(E[:3, 3])), 0.0)

    with pytest.raises(AssertionError):
        assert_world_frame_invariant(absolute, REF_TURNING, EST_TURNING, _frame(0.3, 0.0, 5.0, -2.0))


def test_motion_errors_are_zero_for_exact_motions_and_chi_square_for_noisy_ones():
    from stereovo.diagnostics import motion_errors
    from stereovo.geometry import R_to_euler, inv_T
    from stereovo.types import Motion, MotionStatus

    T_ref = drive(2001, step=0.8, yaw_rate=0.01, climb=0.002)
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6)) * np.array([1e-4] * 3 + [1e-2] * 3)
    R_pnp = A @ A.T + 1e-10 * np.eye(6)  # correlated, as VO's are
    exact, noisy = [Motion(0, 0.0, 0.0, status=MotionStatus.FIRST)], [Motion(0, 0.0, 0.0, status=MotionStatus.FIRST)]
    for k in range(1, len(T_ref)):
        rel = inv_T(T_ref[k]) @ T_ref[k - 1]
        p = np.concatenate([R_to_euler(rel[:3, :3]), rel[:3, 3]])
        e = rng.multivariate_normal(np.zeros(6), R_pnp)
        exact.append(Motion(k, 0.1 * k, 0.1, p[:3].copy(), p[3:].copy(), R_pnp))
        noisy.append(Motion(k, 0.1 * k, 0.1, p[:3] + e[:3], p[3:] + e[3:], R_pnp))
    noisy[7].status = MotionStatus.RANSAC_FAILED  # a failed epoch is left out
    z = motion_errors(exact, T_ref)
    assert np.abs(z["errors"]).max() < 1e-9 and len(z["index"]) == 2000
    n = motion_errors(noisy, T_ref)
    assert 7 not in n["index"] and len(n["nees"]) == 1999
    # mean of 1999 chi-square(6) draws: 6 +- 0.08 (1 sigma)
    assert abs(n["nees"].mean() - 6.0) < 0.3
    np.testing.assert_allclose(n["sigmas"][0], np.sqrt(np.diag(R_pnp)))


def test_motion_error_statistics_recover_a_known_bias_and_correlation():
    """Synthetic VO motions along a turning drive: a known bias in the lateral translation and the yaw
    angle per epoch, Gaussian noise drawn from R_pnp with a lateral/yaw correlation of -0.8. The
    statistics must recover the biases (as rates), the noise, the correlation both ways and a NEES
    band fraction near 0.95."""
    from stereovo.diagnostics import MOTION_QUANTITIES, NEES_BAND_6DOF, motion_error_statistics, motion_rates, pose_increment_rates
    from stereovo.geometry import R_to_euler, inv_T
    from stereovo.types import Motion, MotionStatus

    n, dt = 4001, 0.1
    T_ref = drive(n, step=0.8, yaw_rate=0.005, climb=0.001)
    t = dt * np.arange(n)
    sig = np.array([2e-4, 3e-4, 1e-4, 4e-3, 2e-3, 6e-3])  # (alpha, beta, gamma, tx, ty, tz)
    corr = np.eye(6)
    corr[1, 3] = corr[3, 1] = -0.8  # beta (yaw) with tx (lateral), as VO's are
    R_pnp = corr * np.outer(sig, sig)
    bias = np.array([0.0, 1e-4, 0.0, 2e-3, 0.0, 0.0])  # +0.1 mrad of yaw and +2 mm of tx per epoch
    rng = np.random.default_rng(11)
    motions = [Motion(0, 0.0, 0.0, status=MotionStatus.FIRST)]
    unbiased = [Motion(0, 0.0, 0.0, status=MotionStatus.FIRST)]
    for k in range(1, n):
        rel = inv_T(T_ref[k]) @ T_ref[k - 1]
        p = np.concatenate([R_to_euler(rel[:3, :3]), rel[:3, 3]]) + rng.multivariate_normal(np.zeros(6), R_pnp)
        unbiased.append(Motion(k, t[k], dt, p[:3], p[3:], R_pnp))
        motions.append(Motion(k, t[k], dt, p[:3] + bias[:3], p[3:] + bias[3:], R_pnp))
    motions[9].status = MotionStatus.RANSAC_FAILED
    rates, cov = motion_rates(motions)
    s = motion_error_statistics(rates, pose_increment_rates(T_ref, t), cov)
    assert s["n"] == n - 2 and 9 not in s["index"] and 0 not in s["index"]
    # v_c = -T/dt, omega_y = -beta/dt for small angles (eq. 6 and 9): the expected biases and sigmas
    want_mean = {"lateral_velocity": -2e-3 / dt, "yaw_rate": -1e-4 / dt}
    want_std = {"lateral_velocity": 4e-3 / dt, "vertical_velocity": 2e-3 / dt, "forward_speed": 6e-3 / dt,
                "pitch_rate": 2e-4 / dt, "yaw_rate": 3e-4 / dt, "roll_rate": 1e-4 / dt}  # fmt: skip
    for name in MOTION_QUANTITIES:
        q = s[name]
        assert q["sem"] == pytest.approx(q["std"] / math.sqrt(s["n"]))
        assert q["std"] == pytest.approx(want_std[name], rel=0.05), name
        assert q["claimed_sigma"] == pytest.approx(want_std[name], rel=0.01), name
        assert abs(q["mean"] - want_mean.get(name, 0.0)) < 4 * q["sem"], name
    assert abs(s["yaw_rate"]["mean"] - want_mean["yaw_rate"]) < 0.25 * abs(want_mean["yaw_rate"])  # recovered, not just bounded
    # omega_y = -beta/dt and v_x = -tx/dt: both signs flip, so the correlation of the rates is the angles' -0.8
    assert s["corr_lateral_yaw"] == pytest.approx(-0.8, abs=0.03)
    assert s["claimed_corr_lateral_yaw"] == pytest.approx(-0.8, abs=0.01)
    # a bias b adds b^T R_pnp^-1 b to the mean NEES (1.74 here: the same-sign biases go against the
    # negative correlation) and pushes epochs out of the band
    assert s["nees_mean"] == pytest.approx(6.0 + bias @ np.linalg.solve(R_pnp, bias), abs=0.35)
    assert s["nees_in_band"] < 0.93
    # the same noise without the bias: NEES mean 6, 95 % of the epochs in the chi-square band
    rates_u, cov_u = motion_rates(unbiased)
    u = motion_error_statistics(rates_u, pose_increment_rates(T_ref, t), cov_u)
    assert u["nees_mean"] == pytest.approx(6.0, abs=0.3) and u["nees_in_band"] == pytest.approx(0.95, abs=0.015)
    assert abs(u["lateral_velocity"]["mean"]) < 4 * u["lateral_velocity"]["sem"]
    assert NEES_BAND_6DOF == pytest.approx((1.2373, 14.4494), abs=1e-4)  # chi2.ppf(0.025 / 0.975, 6)
