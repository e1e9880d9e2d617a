"""Mechanisation (eq. 5-9), the Jacobian A (eq. 15) and Phi (eq. 14) against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereovo.config import NHCConfig
from stereovo.ekf import transition_matrix
from stereovo.geodesy import lla_to_ecef
from stereovo.geometry import inv_T, make_T
from stereovo.mechanisation import (
    attitude_increment,
    euler_rotation,
    jacobian_A,
    mechanise,
    omega_from_euler,
    omega_jacobian_B,
    so3_exp,
    so3_log,
    velocity_from_translation,
    vo_rate_covariance,
)
from stereovo.nhc import constrained_velocity
from stereovo.odometry import accumulate
from stereovo.synthetic import VONoise, make_drive, straight, turn
from stereovo.types import Motion

RNG = np.random.default_rng(20210330)


def scipy_R(angles) -> np.ndarray:
    """The oracle of eq. 1's rotation: scipy's intrinsic XYZ, Rx(alpha) Ry(beta) Rz(gamma)."""
    return Rotation.from_euler("XYZ", angles).as_matrix()


def random_angles(scale: float = 0.05) -> np.ndarray:
    return RNG.uniform(-scale, scale, 3)


def numerical_jacobian(f, x0: np.ndarray, h: float) -> np.ndarray:
    """Central differences of f at x0 (columns = inputs)."""
    cols = []
    for i in range(len(x0)):
        e = np.zeros_like(x0)
        e[i] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.column_stack(cols)


def test_euler_angles_read_back_as_scipy_reads_them():
    """geometry.R_to_euler against scipy's intrinsic "XYZ" (eq. 1), one rotation and a batch,
    over the whole range of each angle (beta within (-pi/2, pi/2))."""
    from stereovo.geometry import R_to_euler

    rng = np.random.default_rng(3)
    a = rng.uniform([-np.pi, -1.55, -np.pi], [np.pi, 1.55, np.pi], (500, 3))
    R = euler_rotation(a)
    assert np.allclose(R_to_euler(R), Rotation.from_matrix(R).as_euler("XYZ"), atol=1e-12)
    assert np.allclose(R_to_euler(R[7]), a[7], atol=1e-12) and R_to_euler(R[7]).shape == (3,)
    tiny = np.array([2e-4, -3e-3, 1e-5])  # an epoch's motion
    assert np.allclose(R_to_euler(euler_rotation(tiny)), tiny, rtol=1e-12, atol=1e-17)


def test_forward_motion_gives_positive_forward_velocity():
    # Camera 1 m ahead of camera 0 along its Z axis: eq. 1 gives T_z = -1, so v_c = -T/dt (docs/PAPER-NOTES.md note 1).
    T_w_c0 = np.eye(4)
    T_w_c1 = make_T(np.eye(3), np.array([0.0, 0.0, 1.0]))
    T_c_p = inv_T(T_w_c1) @ T_w_c0
    assert T_c_p[2, 3] == pytest.approx(-1.0)
    assert velocity_from_translation(T_c_p[:3, 3], 0.1) == pytest.approx([0.0, 0.0, 10.0])


@pytest.mark.parametrize("trial", range(5))
def test_eq9_agrees_with_so3_log_to_first_order(trial):
    angles = random_angles(0.03)
    dt = 0.1
    exact = so3_log(scipy_R(angles).T) / dt  # R_c^p = (R_p^c)^T
    approx = omega_from_euler(angles, dt)
    # eq. 9 is the first-order form: the difference is second order in the angles
    assert np.max(np.abs(exact - approx)) * dt < 2 * np.max(np.abs(angles)) ** 2


def test_pure_yaw_eq9_matches_log_map():
    angles = np.array([0.0, 0.05, 0.0])
    assert omega_from_euler(angles, 0.1) == pytest.approx(so3_log(scipy_R(angles).T) / 0.1, abs=1e-12)


@pytest.mark.parametrize("trial", range(10))
def test_B_against_finite_differences_of_eq9(trial):
    angles, dt = random_angles(0.3), RNG.uniform(0.05, 0.2)
    num = numerical_jacobian(lambda a: omega_from_euler(a, dt), angles, 1e-6)
    assert omega_jacobian_B(angles, dt) == pytest.approx(num, abs=1e-7 / dt)


@pytest.mark.parametrize("trial", range(10))
def test_A_against_finite_differences_of_v_and_omega(trial):
    angles, T, dt = random_angles(0.3), RNG.normal(0, 1, 3), RNG.uniform(0.05, 0.2)

    def v_omega(p):  # p = (tx, ty, tz, alpha, beta, gamma), the order A acts on
        return np.concatenate([velocity_from_translation(p[:3], dt), omega_from_euler(p[3:], dt)])

    num = numerical_jacobian(v_omega, np.concatenate([T, angles]), 1e-6)
    A = jacobian_A(angles, dt)
    assert A == pytest.approx(num, abs=1e-6 / dt)
    assert A[0, 0] < 0  # the velocity block is -I/dt, not the printed +I/dt


def test_rate_covariance_matches_monte_carlo_of_the_nonlinear_functions():
    """A R_pnp A^T (with the reorder of note 2) against samples pushed through eq. 6 and eq. 9."""
    d = make_drive([straight(5.0)], VONoise(sigma_px=1.0, seed=3))
    m = d.motions[1]
    R_pnp = m.R_pnp * 400.0  # larger noise so that the sample covariance is well resolved
    dt = m.dt
    samples = RNG.multivariate_normal(np.zeros(6), R_pnp, size=40000)  # PNP_PARAM_ORDER
    vw = np.array(
        [np.concatenate([velocity_from_translation(m.T + s[3:], dt), omega_from_euler(m.angles + s[:3], dt)]) for s in samples]
    )
    C_mc = np.cov(vw.T)
    C = vo_rate_covariance(m.angles, dt, R_pnp)
    sd = np.sqrt(np.diag(C))
    assert np.sqrt(np.diag(C_mc)) == pytest.approx(sd, rel=0.03)
    corr_mc, corr = C_mc / np.outer(sd, sd), C / np.outer(sd, sd)
    assert np.max(np.abs(corr_mc - corr)) < 0.03
    # the v_x-omega_y correlation that NHC exploits is strong in a street scene
    assert abs(corr[0, 4]) > 0.5


def test_block_diagonal_rate_covariance_has_no_v_omega_coupling():
    d = make_drive([straight(5.0)], VONoise(seed=4))
    m = d.motions[1]
    C = vo_rate_covariance(m.angles, m.dt, m.R_pnp, correlated=False)
    assert np.all(C[:3, 3:] == 0.0)
    assert np.diag(C) == pytest.approx(np.diag(vo_rate_covariance(m.angles, m.dt, m.R_pnp)))


@pytest.mark.parametrize("trial", range(5))
def test_hand_written_rotations_agree_with_scipy(trial):
    angles = random_angles(1.0)
    assert euler_rotation(angles) == pytest.approx(scipy_R(angles), abs=1e-14)
    batch = np.stack([angles, random_angles(1.0)])
    assert euler_rotation(batch) == pytest.approx(np.stack([scipy_R(a) for a in batch]), abs=1e-14)
    phi = RNG.normal(0, 0.5, 3) * (10.0 ** -RNG.integers(0, 8))
    assert so3_exp(phi) == pytest.approx(Rotation.from_rotvec(phi).as_matrix(), abs=1e-14)


def test_accumulate_reproduces_the_poses_the_motions_came_from():
    d = make_drive([straight(30), turn(np.pi / 2, 0.3, 8.0), straight(20)], VONoise(seed=5), wobble=0.02)
    T = accumulate(d.T_ecef_cam0[0], d.true_motions[1:])
    # ECEF magnitude 6.4e6 m: agreement to a few micrometres is the float64 limit over ~100 steps
    assert np.max(np.abs(T[:, :3, 3] - d.T_ecef_cam0[:, :3, 3])) < 1e-5
    assert np.max(np.abs(T[:, :3, :3] - d.T_ecef_cam0[:, :3, :3])) < 1e-9


def test_mechanise_without_correction_is_accumulation():
    T0 = make_T(Rotation.random(random_state=1).as_matrix(), lla_to_ecef(49.0, 8.4, 110.0))
    r, R = T0[:3, 3], T0[:3, :3]
    motions = [Motion(index=k, t=0.1 * k, dt=0.1, angles=random_angles(0.05), T=RNG.normal(0, 1, 3)) for k in range(1, 50)]
    for m in motions:
        r, R = mechanise(r, R, velocity_from_translation(m.T, m.dt), attitude_increment(m.R_p_c), m.dt)
    T_acc = accumulate(T0, motions)[-1]
    assert r == pytest.approx(T_acc[:3, 3], abs=1e-6)
    assert R == pytest.approx(T_acc[:3, :3], abs=1e-12)


def _step_errors(r, R, v, dR, dt, e):
    """Errors after one mechanisation step of a 'true' state offset from the nominal by e.

    Error definitions (true minus estimated, docs/filter.md): r_t = r + dr, v_t = v + dv,
    R_t = Exp(eps) R, and the true epoch rotation is dR @ Exp(domega dt).
    """
    r1, R1 = mechanise(r, R, v, dR, dt)
    rt, Rt = mechanise(r + e[0:3], so3_exp(e[6:9]) @ R, v + e[3:6], dR @ so3_exp(e[9:12] * dt), dt)
    return np.concatenate([rt - r1, e[3:6], so3_log(Rt @ R1.T), e[9:12]])


@pytest.mark.parametrize("trial", range(8))
def test_phi_against_numerical_linearisation_of_one_step(trial):
    r = lla_to_ecef(RNG.uniform(-80, 80), RNG.uniform(-180, 180), RNG.uniform(0, 500))
    R = Rotation.random(random_state=trial).as_matrix()
    v = RNG.normal(0, 8, 3)
    dt = RNG.uniform(0.05, 0.2)
    dR = so3_exp(RNG.normal(0, 0.05, 3))
    num = numerical_jacobian(lambda e: _step_errors(r, R, v, dR, dt, e), np.zeros(12), 1e-4)
    R1 = R @ dR
    Phi = transition_matrix(R1, v, dt)
    assert Phi == pytest.approx(num, abs=2e-5)
    # The literal eq. 14 (no dt^2 term in the position/rate block) is measurably different here.
    Phi14 = Phi.copy()
    Phi14[0:3, 9:12] = 0.0
    assert np.max(np.abs(Phi14 - num)) > 100 * 2e-5


@pytest.mark.parametrize("mid, lever", [(False, (0.0, 1.4, -1.1)), (True, (0.0, 0.0, 0.0)), (True, (0.2, 1.4, -1.1))])
def test_nhc_jacobians_against_finite_differences(mid, lever):
    cfg = NHCConfig(mid_interval=mid, lever_arm=lever)
    v, w, dt = RNG.normal(0, 5, 3), RNG.normal(0, 0.3, 3), 0.1
    _, J_v, J_w = constrained_velocity(v, w, dt, cfg)
    num_v = numerical_jacobian(lambda x: constrained_velocity(x, w, dt, cfg)[0], v, 1e-6)
    num_w = numerical_jacobian(lambda x: constrained_velocity(v, x, dt, cfg)[0], w, 1e-6)
    assert J_v == pytest.approx(num_v, abs=1e-7)
    assert J_w == pytest.approx(num_w, abs=1e-7)
