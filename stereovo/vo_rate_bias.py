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

from stereovo.config import FilterConfig
from stereovo.ekf import DIM_X, RATE, AugmentedErrorStateEKF, Measurement, UpdateResult

#: the bias's error states, after the paper's twelve
BIAS = slice(DIM_X, DIM_X + 3)


class VORateBiasEKF(AugmentedErrorStateEKF):
    """The 12-state error filter augmented with d_b (indices 12:15): Phi is the identity on it, Q
    ``vo_rate_bias_q * dt``, the VO update's H has I on it where it has I on d_omega."""

    def __init__(self, cfg: FilterConfig):
        super().__init__(cfg, [cfg.vo_rate_bias_sigma**2] * 3, [cfg.vo_rate_bias_q] * 3)
        self.vo_rate_bias = np.zeros(3)

    def update(self, m: Measurement) -> UpdateResult:
        if m.name == "vo":  # VO measures omega + b: its rate rows see d_b as they see d_omega
            H = self._pad(m.H)
            H[:, BIAS] = H[:, RATE]
            m = replace(m, H=H)
        return super().update(m)

    def feed_extra(self, dx: np.ndarray) -> None:
        self.vo_rate_bias = self.vo_rate_bias + dx
