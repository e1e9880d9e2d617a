"""Beyond the paper (``[filter] estimate_vo_rate_bias``): VO's angular-rate bias b as three more error
states beside the paper's twelve.

VO measures omega_true + b: the nominal rate of an epoch is the VO's minus the estimate b_hat, and the
VO update (eq. 15-16, Z = 0) observes d_omega + d_b (H_b = I on its rate rows), nothing else does. VO
alone cannot tell the two apart, NHC and ZUPT constrain the true motion only; an absolute measurement
can: a GNSS fix sees the heading that a rate bias builds, and through the update's correlation
between the heading and d_b the filter learns b while fixes arrive, then carries it through an
outage (issue 17). b is a constant with a slow random walk (``vo_rate_bias_q``), prior sigma
``vo_rate_bias_sigma`` per axis; its nominal value lives here, beside its error, since only the
feedback changes it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from filterpy.kalman import KalmanFilter

from stereovo.config import FilterConfig
from stereovo.ekf import DIM_X, ErrorStateEKF, Measurement, NominalState, UpdateResult, initial_covariance, process_noise

#: the bias's error states, after the paper's twelve
BIAS = slice(DIM_X, DIM_X + 3)
DIM_B = DIM_X + 3


class VORateBiasEKF(ErrorStateEKF):
    """The 12-state error filter augmented with d_b (indices 12:15): Phi is the identity on it, Q
    ``vo_rate_bias_q * dt``, the VO update's H has I on it where it has I on d_omega."""

    def __init__(self, cfg: FilterConfig):
        self.cfg = cfg
        self.kf = KalmanFilter(dim_x=DIM_B, dim_z=6)
        self.kf.x = np.zeros((DIM_B, 1))
        P0 = np.zeros((DIM_B, DIM_B))
        P0[:DIM_X, :DIM_X] = initial_covariance(cfg)
        P0[BIAS, BIAS] = np.eye(3) * cfg.vo_rate_bias_sigma**2
        self.kf.P = P0
        self._zero_Q = np.zeros((DIM_B, DIM_B))
        self._I = np.eye(DIM_B)
        self.vo_rate_bias = np.zeros(3)

    @property
    def vo_rate_bias_sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.kf.P)[BIAS])

    @staticmethod
    def _pad(M: np.ndarray) -> np.ndarray:
        """A 12-column (and 12-row if square) matrix of the paper's filter, zero on d_b."""
        rows = M.shape[0] + (3 if M.shape[0] == DIM_X else 0)
        out = np.zeros((rows, DIM_B))
        out[: M.shape[0], :DIM_X] = M
        return out

    def add_process_noise(self, dt: float) -> None:
        Q = self._pad(process_noise(self.cfg, dt))
        Q[BIAS, BIAS] = np.eye(3) * self.cfg.vo_rate_bias_q * dt
        self.kf.predict(F=self._I, Q=Q)

    def propagate(self, Phi: np.ndarray) -> None:
        F = self._pad(Phi)
        F[BIAS, BIAS] = np.eye(3)
        self.kf.predict(F=F, Q=self._zero_Q)

    def update(self, m: Measurement) -> UpdateResult:
        H = m.H if m.H.shape[1] == DIM_B else self._pad(m.H)
        if m.name == "vo":  # VO measures omega + b: its rate rows see d_b as they see d_omega
            H = H.copy()
            H[:, BIAS] = H[:, DIM_X - 3 : DIM_X]
        return super().update(replace(m, H=H))

    def feedback(self, nominal: NominalState) -> NominalState:
        """The paper's feedback on the first twelve, and b_hat += d_b; x reset to zero."""
        x = self.kf.x[:, 0].copy()
        self.vo_rate_bias = self.vo_rate_bias + x[BIAS]
        self.kf.x = self.kf.x[:DIM_X]
        corrected = super().feedback(nominal)
        self.kf.x = np.zeros((DIM_B, 1))
        return corrected
