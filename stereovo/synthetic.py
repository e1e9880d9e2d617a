"""Synthetic VO outputs: ground-truth drives and the ``Motion`` stream a stereo front end would give.

For the filter's tests and benchmarks, without images. A drive is a list of segments (straights and
turns at a speed) driven by a ground vehicle whose rear axle has no lateral velocity; a forward-
looking KITTI-like stereo camera sits at a lever arm ahead of the rear axle. Each epoch's motion
(eq. 1) is perturbed by noise drawn from an R_pnp that is built like the front end's (eq. 4): the
inverse normal matrix of the stereo reprojection Jacobian (eq. 2) over random street-scene points,
times sigma_px^2. That R_pnp naturally carries the tx-beta (lateral translation / yaw) correlation;
a chosen correlation rho of the lateral-velocity and yaw-rate errors and a lateral-velocity bias can
be imposed instead (the property tests' parameters).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from stereovo.camera import StereoRig
from stereovo.evaluation import rms  # noqa: F401  (re-exported: the filter's tests and benches score with it)
from stereovo.geodesy import T_ecef_enu
from stereovo.geometry import R_to_euler, inv_T, make_T, relative_motion
from stereovo.motion import pnp_covariance, predict
from stereovo.reference import DEFAULT_LLA0, Reference
from stereovo.types import PNP_PARAM_ORDER, Motion, MotionStatus

#: A forward-looking rig like KITTI's grey pair (fx ~ 720 px, 0.54 m baseline, 1242x375).
KITTI_LIKE_RIG = StereoRig(fx=720.0, fy=720.0, u0=610.0, v0=185.0, baseline=0.54, width=1242, height=375)
CAMERA_HEIGHT = 1.65  # m above the road
I_TX, I_BETA = PNP_PARAM_ORDER.index("tx"), PNP_PARAM_ORDER.index("beta")


# ----------------------------------------------------------------------------------- the route
@dataclass(frozen=True)
class Segment:
    """A piece of route at constant speed: a straight of ``length`` m or a turn of ``angle`` rad
    (positive = left, counter-clockwise seen from above) at ``yaw_rate`` rad/s."""

    kind: Literal["straight", "turn"]
    speed: float = 10.0  # m/s
    length: float = 0.0  # m (straight)
    angle: float = 0.0  # rad (turn)
    yaw_rate: float = 0.1  # rad/s, magnitude (turn)

    @property
    def duration(self) -> float:
        if self.kind == "straight":
            return self.length / self.speed
        return abs(self.angle) / self.yaw_rate

    @property
    def signed_yaw_rate(self) -> float:
        return 0.0 if self.kind == "straight" else float(np.sign(self.angle)) * self.yaw_rate


def straight(length: float, speed: float = 10.0) -> Segment:
    return Segment("straight", speed=speed, length=length)


def turn(angle: float, yaw_rate: float = 0.1, speed: float = 10.0) -> Segment:
    return Segment("turn", speed=speed, angle=angle, yaw_rate=yaw_rate)


def _advance(x: float, y: float, psi: float, v: float, w: float, tau: float) -> tuple[float, float, float]:
    """Exact arc of a car at speed v and yaw rate w for tau seconds (heading psi from east, CCW)."""
    if abs(w) < 1e-12:
        return x + v * tau * np.cos(psi), y + v * tau * np.sin(psi), psi
    psi2 = psi + w * tau
    return x + v / w * (np.sin(psi2) - np.sin(psi)), y - v / w * (np.cos(psi2) - np.cos(psi)), psi2


def rear_axle_path(
    segments: Sequence[Segment], dt: float = 0.1, heading0: float = np.pi / 2, slip_sigma: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (N,), rear-axle positions (N, 2) east/north and headings (N,) sampled every ``dt``.

    ``slip_sigma`` (m/s) adds a white lateral velocity of the vehicle (a real car's small slip), so
    the NHC pseudo-measurement is only approximately true.
    """
    if not segments:
        raise ValueError("a drive needs at least one segment")
    pieces = [(s.duration, s.speed, s.signed_yaw_rate) for s in segments]
    total = sum(p[0] for p in pieces)
    n = int(np.floor(total / dt + 1e-9)) + 1
    rng = np.random.default_rng(seed)
    slip = rng.standard_normal(n) * slip_sigma
    x, y, psi = 0.0, 0.0, heading0
    out = np.empty((n, 3))
    out[0] = x, y, psi
    piece, left = 0, pieces[0][0]  # current piece and the time left in it
    for k in range(1, n):
        tau = dt
        while tau > 1e-12:
            step = min(tau, left)
            _, v, w = pieces[piece]
            x, y, psi = _advance(x, y, psi, v, w, step)
            tau -= step
            left -= step
            if left <= 1e-12 and piece + 1 < len(pieces):
                piece += 1
                left = pieces[piece][0]
            elif left <= 1e-12:
                left = np.inf  # past the end: keep the last piece (only rounding gets here)
        x += slip[k] * dt * np.sin(psi)  # rightward = (sin psi, -cos psi)
        y -= slip[k] * dt * np.cos(psi)
        out[k] = x, y, psi
    return np.arange(n) * dt, out[:, :2], out[:, 2]


def camera_poses_enu(
    xy: np.ndarray, heading: np.ndarray, camera_forward: float = 0.0, wobble: float = 0.0, seed: int = 0
) -> np.ndarray:
    """(N, 4, 4) camera poses (x right, y down, z forward) in a local ENU frame.

    The camera sits ``camera_forward`` m ahead of the rear axle at CAMERA_HEIGHT, aligned with the
    body. ``wobble`` (rad) adds smooth random pitch and roll of the body about the rear axle's
    ground point (motion on the suspension), making the motion 3-D; the camera moves with the body,
    so the rear axle's ground point keeps zero lateral velocity.
    """
    n = len(xy)
    T = np.empty((n, 4, 4))
    rng = np.random.default_rng(seed + 7)
    k = np.arange(n)
    pitch = wobble * np.sin(2 * np.pi * k / 37.0 + rng.uniform(0, 2 * np.pi))
    roll = wobble * np.sin(2 * np.pi * k / 53.0 + rng.uniform(0, 2 * np.pi))
    mount = np.array([0.0, -CAMERA_HEIGHT, camera_forward])  # camera in the body frame (y down)
    for i in range(n):
        c, s = np.cos(heading[i]), np.sin(heading[i])
        fwd, right, down = np.array([c, s, 0.0]), np.array([s, -c, 0.0]), np.array([0.0, 0.0, -1.0])
        R_level = np.column_stack([right, down, fwd])
        cp, sp, cr, sr = np.cos(pitch[i]), np.sin(pitch[i]), np.cos(roll[i]), np.sin(roll[i])
        Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])  # pitch about the body X
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])  # roll about the body Z
        R_body = R_level @ Rx @ Rz
        T[i] = make_T(R_body, np.array([xy[i, 0], xy[i, 1], 0.0]) + R_body @ mount)
    return T


# ----------------------------------------------------------------------------------- R_pnp
def street_points(rng: np.random.Generator, n: int, rig: StereoRig = KITTI_LIKE_RIG) -> np.ndarray:
    """(n, 3) points of a street scene in the camera frame: 5-60 m ahead, houses left and right,
    road below (y down, the road at +CAMERA_HEIGHT), all inside the left and right images."""
    out: list[np.ndarray] = []
    got = 0
    while got < n:
        m = 4 * n
        z = rng.uniform(5.0, 60.0, m)
        x = rng.uniform(-15.0, 15.0, m)
        y = rng.uniform(-4.0, CAMERA_HEIGHT, m)
        P = np.stack([x, y, z], axis=1)
        uv_l, uv_r = rig.project(P), rig.project(P, right=True)
        inside = (
            (uv_r[:, 0] > 0) & (uv_l[:, 0] < rig.width) & (uv_l[:, 1] > 0) & (uv_l[:, 1] < rig.height)
        )
        out.append(P[inside])
        got += int(inside.sum())
    return np.concatenate(out)[:n]


def street_R_pnp(points: np.ndarray, sigma_px: float, rig: StereoRig = KITTI_LIKE_RIG) -> np.ndarray:
    """Eq. 4 with P = I / sigma_px^2 over a scene's points: R_pnp = (H^T H)^-1 sigma_px^2, in
    PNP_PARAM_ORDER, H the design matrix of eq. 3 (the left and right pixels of eq. 2 w.r.t. the
    motion of eq. 1) at the identity motion (C_c = C_p)."""
    H = predict(np.zeros(6), np.asarray(points, dtype=float), rig)[1].reshape(-1, 6)
    R = pnp_covariance(H, sigma_px**2)
    return 0.5 * (R + R.T)


def impose_correlation(R_pnp: np.ndarray, rho: float) -> np.ndarray:
    """R_pnp with corr(tx, beta) = rho and tx, beta uncorrelated with the other four parameters.

    v_x = -tx/dt and omega_y ~ -beta/dt, so rho is also corr(v_x, omega_y). Keeping the variances
    and the 4x4 block of the others keeps the matrix positive definite for |rho| < 1.
    """
    if not -1.0 < rho < 1.0:
        raise ValueError(f"rho must lie in (-1, 1), got {rho}")
    R = np.array(R_pnp, dtype=float)
    for i in (I_TX, I_BETA):
        d = R[i, i]
        R[i, :] = 0.0
        R[:, i] = 0.0
        R[i, i] = d
    R[I_TX, I_BETA] = R[I_BETA, I_TX] = rho * np.sqrt(R[I_TX, I_TX] * R[I_BETA, I_BETA])
    return R


@dataclass(frozen=True)
class VONoise:
    """How the synthetic VO errs.

    ``lateral_bias`` (m/s, plus ``lateral_bias_sigmas`` times the v_x sigma of R_pnp) is a
    systematic error of v_x. With ``bias_mode="correlated"`` it is a
    systematic error along the VO's own error structure: the other five parameters carry the
    regression of R_pnp on tx (E[d | d_tx = -b dt]), as a bias of the lateral-translation/yaw
    ambiguity would; with ``rho=0`` that is a pure v_x bias. ``"lateral"`` puts it on tx alone
    whatever R_pnp says: a model mismatch that a correlation-exploiting NHC turns into a yaw-rate
    error (the same mechanism as a camera-mount yaw, docs/PAPER-NOTES.md note 8).
    """

    sigma_px: float = 1.0  # pixel noise of the fit; scales R_pnp
    n_points: int = 200  # inliers of the fit
    rho: float | None = None  # impose corr(v_x, omega_y); None keeps the scene's own
    lateral_bias: float = 0.0  # m/s
    lateral_bias_sigmas: float = 0.0  # more bias, in units of the VO's own v_x sigma per epoch
    bias_mode: Literal["correlated", "lateral"] = "correlated"
    scene_per_epoch: bool = False  # redraw the scene (and R_pnp) every epoch
    seed: int = 0
    # Antithetic variates (variance reduction for Monte Carlo comparisons): the noise splits into
    # the part explained by the tx error (what NHC observes: its regression on tx) and the rest,
    # which are independent; each flag negates one part. The distribution is unchanged.
    flip_observable: bool = False
    flip_rest: bool = False

    def R_pnp(self, rng: np.random.Generator, rig: StereoRig = KITTI_LIKE_RIG) -> np.ndarray:
        R = street_R_pnp(street_points(rng, self.n_points, rig), self.sigma_px, rig)
        return R if self.rho is None else impose_correlation(R, self.rho)

    def bias(self, R_pnp: np.ndarray, dt: float) -> np.ndarray:
        """Mean of the parameter error (PNP_PARAM_ORDER) for the lateral bias."""
        sigma_vx = np.sqrt(R_pnp[I_TX, I_TX]) / dt
        d_tx = -(self.lateral_bias + self.lateral_bias_sigmas * sigma_vx) * dt  # v_x = -tx/dt
        if self.bias_mode == "lateral":
            mu = np.zeros(6)
            mu[I_TX] = d_tx
            return mu
        return R_pnp[:, I_TX] / R_pnp[I_TX, I_TX] * d_tx

    def perturbation(self, R_pnp: np.ndarray, L: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Zero-mean parameter error L z, with the antithetic flips applied."""
        d = L @ z
        if self.flip_observable or self.flip_rest:
            d_obs = R_pnp[:, I_TX] / R_pnp[I_TX, I_TX] * d[I_TX]  # E[d | d_tx]
            d = (-1.0 if self.flip_observable else 1.0) * d_obs + (-1.0 if self.flip_rest else 1.0) * (d - d_obs)
        return d


def antithetic_quadruple(noise: VONoise) -> list[VONoise]:
    """The four sign combinations of (observable part, rest) of one noise draw."""
    return [replace(noise, flip_observable=a, flip_rest=b) for a in (False, True) for b in (False, True)]


# ----------------------------------------------------------------------------------- drives
@dataclass
class SyntheticDrive:
    """A ground-truth drive and its noisy VO output (one Motion per frame, FIRST at frame 0)."""

    reference: Reference  # camera-0 truth in local ENU (origin camera 0 at frame 0) + lla0
    motions: list[Motion]  # noisy, as the front end would give them
    true_motions: list[Motion]  # noise-free
    segments: tuple[Segment, ...]
    dt: float

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        return self.reference.T_ecef_cam0

    @property
    def true_yaw_rate(self) -> np.ndarray:
        """omega_y of the noise-free motions (rad/s), 0 at frame 0."""
        from stereovo.mechanisation import omega_from_euler

        return np.array([0.0] + [omega_from_euler(m.angles, m.dt)[1] for m in self.true_motions[1:]])


def motions_from_poses(
    T_w_c: np.ndarray, dt: float, noise: VONoise, rig: StereoRig = KITTI_LIKE_RIG
) -> tuple[list[Motion], list[Motion]]:
    """The (noisy, true) motions of eq. 1 between consecutive poses, FIRST at frame 0."""
    rng = np.random.default_rng(noise.seed)
    first = Motion(index=0, t=0.0, dt=0.0, status=MotionStatus.FIRST)
    noisy, true = [first], [first]
    R_pnp = noise.R_pnp(rng, rig)
    L = np.linalg.cholesky(R_pnp)
    mu = noise.bias(R_pnp, dt)
    z = rng.standard_normal((len(T_w_c), 6))
    for k in range(1, len(T_w_c)):
        if noise.scene_per_epoch and k > 1:
            R_pnp = noise.R_pnp(rng, rig)
            L = np.linalg.cholesky(R_pnp)
            mu = noise.bias(R_pnp, dt)
        T_c_p = relative_motion(T_w_c[k - 1], T_w_c[k])  # C_c = R_p_c C_p + T
        angles, T = R_to_euler(T_c_p[:3, :3]), T_c_p[:3, 3].copy()
        d = mu + noise.perturbation(R_pnp, L, z[k])
        kw = dict(index=k, t=k * dt, dt=dt, R_pnp=R_pnp, inliers=noise.n_points, tracks=noise.n_points)
        true.append(Motion(angles=angles, T=T, **kw))
        noisy.append(Motion(angles=angles + d[:3], T=T + d[3:], **kw))
    return noisy, true


def make_drive(
    segments: Sequence[Segment],
    noise: VONoise = VONoise(),
    dt: float = 0.1,
    camera_forward: float = 0.0,
    slip_sigma: float = 0.0,
    wobble: float = 0.0,
    heading0: float = np.pi / 2,
    lla0: np.ndarray = DEFAULT_LLA0,
    rig: StereoRig = KITTI_LIKE_RIG,
) -> SyntheticDrive:
    """A drive along ``segments`` with VO noise ``noise`` (seeded by ``noise.seed``)."""
    _, xy, psi = rear_axle_path(segments, dt, heading0, slip_sigma, seed=noise.seed)
    T_enu = camera_poses_enu(xy, psi, camera_forward, wobble, seed=noise.seed)
    T_enu[:, :3, 3] -= T_enu[0, :3, 3]  # origin: camera 0 at frame 0
    noisy, true = motions_from_poses(T_enu, dt, noise, rig)
    ref = Reference(T_enu, np.asarray(lla0, dtype=float), source="synthetic")
    return SyntheticDrive(ref, noisy, true, tuple(segments), dt)


# ----------------------------------------------------------------------------------- scores
def to_enu(T_ecef: np.ndarray, lla0: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ECEF poses into the local ENU frame at ``lla0``."""
    return inv_T(T_ecef_enu(lla0)) @ T_ecef


def horizontal_errors(T_ecef_est: np.ndarray, reference: Reference) -> np.ndarray:
    """(N,) horizontal (east-north) position error in m of estimated ECEF poses."""
    d = to_enu(T_ecef_est, reference.lla0)[:, :2, 3] - reference.T_enu_cam0[:, :2, 3]
    return np.hypot(d[:, 0], d[:, 1])


def heading_errors(T_ecef_est: np.ndarray, reference: Reference) -> np.ndarray:
    """(N,) heading error in rad (camera Z axis projected on the horizontal), wrapped to (-pi, pi]."""
    f_est = to_enu(T_ecef_est, reference.lla0)[:, :3, 2]
    f_ref = reference.T_enu_cam0[:, :3, 2]
    d = np.arctan2(f_est[:, 1], f_est[:, 0]) - np.arctan2(f_ref[:, 1], f_ref[:, 0])
    return np.angle(np.exp(1j * d))
