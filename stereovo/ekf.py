"""The 12-state error-state EKF of the paper (eq. 10-16) on filterpy's KalmanFilter.

State (eq. 10), all errors TRUE MINUS ESTIMATED (note 4)::

    x = [dr_e (0:3), dv_c (3:6), eps (6:9), domega_ec_c (9:12)]

with ``r_true = r + dr_e``, ``v_true = v_c + dv_c``, ``omega_true = omega_ec_c + domega_ec_c`` and the
attitude error as a LEFT perturbation in ECEF, ``R_c_e_true = Exp(eps) @ R_c_e`` (to first order
``(I + [eps]x) R_c_e``, the reading of eq. 12's ``Psi R_c_e v_c``). ``dv_c`` and ``domega_ec_c`` are the
errors of the velocity and angular rate that move the pose over the current epoch's interval.

This module holds the algebra: Phi, Q, the VO measurement and the closed-loop feedback. The order
of an epoch is in :mod:`stereovo.filter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from filterpy.kalman import KalmanFilter

from stereovo.config import FilterConfig
from stereovo.geometry import skew
from stereovo.mechanisation import so3_exp, vo_rate_covariance

DIM_X = 12
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATE = slice(9, 12)

#: H of eq. 16: the VO measurement observes dv_c and domega_ec_c.
H_VO = np.zeros((6, DIM_X))
H_VO[:3, VEL] = np.eye(3)
H_VO[3:, RATE] = np.eye(3)


def transition_matrix(R_c_e_next: np.ndarray, v_c: np.ndarray, dt: float) -> np.ndarray:
    """Phi of one mechanisation step (eq. 14, derived for :func:`stereovo.mechanisation.mechanise`).

    With ``R' = R_c_e(k+1)`` and ``v_e = R' v_c``::

        dr'  = dr + R' dt dv - [v_e dt]x eps - [v_e dt]x R' dt domega
        eps' = eps + R' dt domega

    Eq. 14 is this without the dt^2 term (how a rate error turns the displacement within the
    epoch, since the position is moved with the new attitude). docs/filter.md derives it;
    tests/test_mechanisation.py checks it against finite differences of the step.
    """
    Phi = np.eye(DIM_X)
    Rdt = R_c_e_next * dt
    Ve_dt = skew(R_c_e_next @ v_c * dt)
    Phi[POS, VEL] = Rdt
    Phi[POS, ATT] = -Ve_dt
    Phi[POS, RATE] = -Ve_dt @ Rdt
    Phi[ATT, RATE] = Rdt
    return Phi


def process_noise(cfg: FilterConfig, dt: float) -> np.ndarray:
    """Q of eq. 11 for the random walks of eq. 12: q * dt on the velocity and angular-rate errors."""
    Q = np.zeros((DIM_X, DIM_X))
    Q[VEL, VEL] = np.eye(3) * cfg.q_velocity * dt
    Q[RATE, RATE] = np.eye(3) * cfg.q_angular_rate * dt
    return Q


def initial_covariance(cfg: FilterConfig) -> np.ndarray:
    return np.diag(
        [cfg.p0_position] * 3 + [cfg.p0_velocity] * 3 + [cfg.p0_attitude] * 3 + [cfg.p0_angular_rate] * 3
    )


@dataclass
class Measurement:
    """One linear measurement of the error state: z (m, 1) column, H (m, 12), R (m, m).

    ``name`` labels it in an epoch's results; ``gate`` (optional) is a chi-square threshold on the
    NIS y^T S^-1 y above which the update is rejected (an outlier, e.g. a multipath jump).
    """

    z: np.ndarray
    H: np.ndarray
    R: np.ndarray
    name: str = ""
    gate: float | None = None


@dataclass(frozen=True)
class UpdateResult:
    """One update tried: its innovation y = z - H x, S = H P H^T + R, and the NIS y^T S^-1 y."""

    name: str
    accepted: bool  # False: the NIS was above the measurement's gate and nothing changed
    y: np.ndarray
    S: np.ndarray
    nis: float


def vo_measurement(angles: np.ndarray, dt: float, R_pnp: np.ndarray, correlated: bool = True) -> Measurement:
    """The VO update of eq. 15-16: Z = 0, H of eq. 16, R = A R_pnp A^T.

    The nominal v_c and omega_ec_c ARE the VO values, so the innovation is zero; the update only
    shapes P, coupling dv_c and domega_ec_c through R_pnp's translation-rotation block.
    """
    return Measurement(np.zeros((6, 1)), H_VO, vo_rate_covariance(angles, dt, R_pnp, correlated), "vo")


@dataclass
class NominalState:
    """The whole-valued states the errors refer to: r_e, R_c_e, and the epoch's v_c, omega_ec_c."""

    r_e: np.ndarray
    R_c_e: np.ndarray
    v_c: np.ndarray
    omega_ec_c: np.ndarray


class ErrorStateEKF:
    """The error filter: filterpy's KalmanFilter holds x (12, 1) and P and does the algebra."""

    mount_yaw: float | None = None  # not a state here (stereovo.mount_yaw.MountYawEKF carries it)
    mount_yaw_sigma: float = 0.0
    vo_rate_bias: np.ndarray | None = None  # not a state here (stereovo.vo_rate_bias.VORateBiasEKF carries it)

    def extra_values(self) -> tuple:
        """The nominal values of the states beyond the paper's (none here), for a filter's snapshot."""
        return ()

    def restore_extra_values(self, values: tuple) -> None:
        pass

    def __init__(self, cfg: FilterConfig):
        self.cfg = cfg
        self.kf = KalmanFilter(dim_x=DIM_X, dim_z=6)
        self.kf.x = np.zeros((DIM_X, 1))
        self.kf.P = initial_covariance(cfg)
        self._zero_Q = np.zeros((DIM_X, DIM_X))
        self._I = np.eye(DIM_X)

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    @property
    def x(self) -> np.ndarray:
        return self.kf.x[:, 0]

    def add_process_noise(self, dt: float) -> None:
        """The random walk of dv_c and domega_ec_c over one epoch (eq. 11-12): P += Q."""
        self.kf.predict(F=self._I, Q=process_noise(self.cfg, dt))

    def propagate(self, Phi: np.ndarray) -> None:
        """The pose errors carried through one mechanisation step: P = Phi P Phi^T (x is zero)."""
        self.kf.predict(F=Phi, Q=self._zero_Q)

    def update(self, m: Measurement) -> UpdateResult:
        """Eq. 11's measurement update, unless the NIS exceeds ``m.gate``; the innovation z - H x is
        taken before the update."""
        # filterpy keeps x as a (12, 1) column: z must be a column too, or x silently broadcasts.
        if m.z.ndim != 2 or m.z.shape != (m.H.shape[0], 1):
            raise ValueError(f"measurement {m.name!r}: z must be a ({m.H.shape[0]}, 1) column, got shape {m.z.shape}")
        if m.gate is not None:
            y = m.z - m.H @ self.kf.x
            S = m.H @ self.kf.P @ m.H.T + m.R
            nis = float(y[:, 0] @ np.linalg.solve(S, y[:, 0]))
            if nis > m.gate:
                return UpdateResult(m.name, False, y[:, 0].copy(), S, nis)
        self.kf.update(m.z, R=m.R, H=m.H)
        y, S = self.kf.y[:, 0].copy(), self.kf.S.copy()
        return UpdateResult(m.name, True, y, S, float(y @ self.kf.SI @ y))

    def feedback(self, nominal: NominalState) -> NominalState:
        """Closed loop: the estimated errors correct the nominal states, then x is reset to zero."""
        x = self.kf.x[:, 0]
        if not x.any():
            return nominal
        corrected = NominalState(
            r_e=nominal.r_e + x[POS],
            R_c_e=so3_exp(x[ATT]) @ nominal.R_c_e,  # R_true = Exp(eps) R
            v_c=nominal.v_c + x[VEL],
            omega_ec_c=nominal.omega_ec_c + x[RATE],
        )
        # The reset of a small attitude error changes P only to second order (G = I - [eps/2]x):
        # left out, as is usual for error-state filters with small corrections.
        self.kf.x = np.zeros((DIM_X, 1))
        return corrected


class ExtraStates:
    """A block of error states beside the paper's twelve (beyond the paper): constants with a random
    walk (``tau`` infinite) or first-order Gauss-Markov processes of correlation time ``tau`` (s),
    driven by white noise of PSD ``q`` ((unit)^2/s each), initial variances ``p0``::

        x' = a x + w,   a = exp(-dt / tau),   Q = q dt (random walk) or q tau / 2 (1 - a^2)

    (a Gauss-Markov process's steady-state variance is q tau / 2). ``value`` holds their nominal
    values, which each feedback moves by the estimated errors and which decay with ``a``. A
    subclass says which measurements see them (:meth:`observe`), e.g. the VO update a rate bias
    (stereovo/vo_rate_bias.py) or a GNSS fix its receiver's slowly varying error (stereovo/gnss.py).
    """

    name = "extra"

    def __init__(self, p0, q, tau: float = math.inf):
        self.p0 = np.asarray(p0, dtype=float)
        self.q = np.broadcast_to(np.asarray(q, dtype=float), self.p0.shape).copy()
        self.tau = float(tau)
        self.value = np.zeros(len(self.p0))
        self.cols = slice(DIM_X, DIM_X + len(self.p0))  # where the filter put them (set by it)

    def decay(self, dt: float) -> float:
        return 1.0 if math.isinf(self.tau) else math.exp(-dt / self.tau)

    def process_variance(self, dt: float) -> np.ndarray:
        if math.isinf(self.tau):
            return self.q * dt
        return self.q * self.tau / 2.0 * (1.0 - self.decay(dt) ** 2)

    def observe(self, m: Measurement) -> Measurement:
        """``m`` as it sees these states: fill their columns of ``m.H`` (a fresh array of the whole
        state's width) and shift z by what their nominal values predict. Default: unseen."""
        return m


class AugmentedErrorStateEKF(ErrorStateEKF):
    """The paper's twelve error states and the ``blocks`` of :class:`ExtraStates` after them; a
    measurement with the paper's 12 columns sees none of them unless a block's :meth:`observe`
    says so. Each feedback moves the blocks' nominal values (:meth:`feed_extra`). Phi is ``a`` on
    them (1 for a random walk)."""

    def __init__(self, cfg: FilterConfig, blocks):
        self.cfg = cfg
        self.blocks = list(blocks)
        n = DIM_X
        for b in self.blocks:
            b.cols = slice(n, n + len(b.p0))
            n = b.cols.stop
        self.kf = KalmanFilter(dim_x=n, dim_z=6)
        self.kf.x = np.zeros((n, 1))
        self.kf.P = self._pad(initial_covariance(cfg), np.concatenate([b.p0 for b in self.blocks]))
        self._zero_Q = np.zeros((n, n))
        self._I = np.eye(n)

    def block(self, name: str) -> ExtraStates | None:
        return next((b for b in self.blocks if b.name == name), None)

    def _pad(self, M: np.ndarray, corner=0.0) -> np.ndarray:
        """A 12-column (and 12-row if square) matrix of the paper's filter, zero on the extra states
        (``corner`` on their diagonal when square)."""
        k = self.kf.dim_x - DIM_X
        rows = M.shape[0] + (k if M.shape[0] == DIM_X else 0)
        out = np.zeros((rows, DIM_X + k))
        out[: M.shape[0], :DIM_X] = M
        if rows == DIM_X + k:
            out[DIM_X:, DIM_X:] = np.diag(np.broadcast_to(corner, (k,)))
        return out

    def add_process_noise(self, dt: float) -> None:
        """Eq. 11-12's P += Q, and the extra states' own transition (the identity for random walks)."""
        F, Q = self._I, self._pad(process_noise(self.cfg, dt), np.concatenate([b.process_variance(dt) for b in self.blocks]))
        if any(not math.isinf(b.tau) for b in self.blocks):
            F = self._I.copy()
            for b in self.blocks:
                a = b.decay(dt)
                F[b.cols, b.cols] *= a
                b.value = b.value * a
        self.kf.predict(F=F, Q=Q)

    def propagate(self, Phi: np.ndarray) -> None:
        self.kf.predict(F=self._pad(Phi, 1.0), Q=self._zero_Q)

    def update(self, m: Measurement) -> UpdateResult:
        m = replace(m, H=m.H.copy() if m.H.shape[1] == self.kf.dim_x else self._pad(m.H))
        for b in self.blocks:
            m = b.observe(m)
        return super().update(m)

    def feed_extra(self, dx: np.ndarray) -> None:
        """The extra states' errors into their nominal values."""
        for b in self.blocks:
            b.value = b.value + dx[b.cols.start - DIM_X : b.cols.stop - DIM_X]

    def extra_values(self) -> tuple:
        return tuple(b.value.copy() for b in self.blocks)

    def restore_extra_values(self, values: tuple) -> None:
        for b, v in zip(self.blocks, values):
            b.value = v.copy()

    def feedback(self, nominal: NominalState) -> NominalState:
        """The paper's feedback on the first twelve, :meth:`feed_extra` on the rest; x reset to zero."""
        self.feed_extra(self.kf.x[DIM_X:, 0].copy())
        self.kf.x = self.kf.x[:DIM_X]  # the paper's feedback resets x to 12 zeros
        corrected = super().feedback(nominal)
        self.kf.x = np.zeros((self.kf.dim_x, 1))
        return corrected
