"""Beyond the paper (``[filter] estimate_vo_rate_bias``): VO's angular-rate bias b as error states
beside the paper's twelve, one per rate axis of ``vo_rate_bias_axes`` (pitch and yaw by default).

VO measures omega_true + b: the nominal rate of an epoch is the VO's minus the estimate b_hat, and the
VO update (eq. 15-16, Z = 0) observes d_omega + d_b (H_b = I on its rate rows), nothing else does. VO
alone cannot tell the two apart, NHC and ZUPT constrain the true motion only; an absolute measurement
can: a GNSS fix sees the heading that a yaw-rate bias builds (and the height a pitch-rate bias
does), and through the update's correlation between the attitude and d_b the filter learns b while
fixes arrive, then carries it through an outage (issue 17). A roll-rate bias a fix sees only through
the lever arm, a rotation of the antenna about camera 0's forward axis: left out by default, since
its poorly observed estimate wanders and turns it into heading in the turns. b is a constant with a
slow random walk (``vo_rate_bias_q``), prior sigma ``vo_rate_bias_sigma`` per axis; its nominal value
lives here, beside its error, since only the feedback changes it.
"""

from __future__ import annotations

import numpy as np

from stereovo.config import FilterConfig
from stereovo.ekf import RATE, AugmentedErrorStateEKF, ExtraStates, Measurement

#: camera axes of the rates each ``vo_rate_bias_axes`` estimates a bias of (x: pitch, y: yaw, z: roll)
AXES = {"pitch_yaw": (0, 1), "yaw": (1,), "all": (0, 1, 2)}


class VORateBias(ExtraStates):
    """d_b on the chosen axes: constants with a random walk ``vo_rate_bias_q``, which the VO update
    sees beside d_omega (H has I on them where it has I on those axes' d_omega)."""

    name = "vo_rate_bias"

    def __init__(self, cfg: FilterConfig):
        self.axes = list(AXES[cfg.vo_rate_bias_axes])
        super().__init__([cfg.vo_rate_bias_sigma**2] * len(self.axes), cfg.vo_rate_bias_q)

    def observe(self, m: Measurement) -> Measurement:
        if m.name == "vo":  # VO measures omega + b: its rate rows see d_b as they see d_omega
            m.H[:, self.cols] = m.H[:, RATE][:, self.axes]
        return m

    @property
    def rate_bias(self) -> np.ndarray:
        """The 3-vector VO's rates are corrected by (zero on the axes without a state)."""
        b = np.zeros(3)
        b[self.axes] = self.value
        return b


class VORateBiasEKF(AugmentedErrorStateEKF):
    """The 12-state error filter with :class:`VORateBias` (indices 12, 13, ...) and any further
    ``blocks`` (a GNSS receiver's error, stereovo/gnss.py); ``vo_rate_bias`` the 3-vector estimate."""

    def __init__(self, cfg: FilterConfig, blocks=()):
        super().__init__(cfg, [VORateBias(cfg), *blocks])

    @property
    def vo_rate_bias(self) -> np.ndarray:
        return self.blocks[0].rate_bias
