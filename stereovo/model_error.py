"""Beyond the paper: VO's per-epoch motion error that eq. 4 cannot see, estimated from NHC's innovations.

Eq. 4 propagates independent pixel noise. Errors common to every feature of a frame pair (the
rectification's own error, each camera's exposure, the tracker's response to a whole image) do not
average out over the features and leave no trace in the residuals. On the clean simulated drives
they are absent and R_pnp is within a factor of 2 of the real error; on KITTI they are most of it. On raw 0039 an
epoch's yaw angle errs by 0.19 mrad and its lateral translation by 4.8 mm (std against OXTS), where
eq. 4 says 0.04 mrad and 0.7 mm; and the two errors are measured nearly uncorrelated (+0.17) where
R_pnp claims -0.88 (results/kitti/vo_bias.md). Through that claimed correlation every NHC update
then turns a lateral-velocity error into a yaw-rate correction it does not deserve, and NHC makes the
drive worse (issue: NHC on real drives).

The filter itself can see the excess: on the epochs where NHC applies, the car's lateral velocity is
zero to within sigma_nhc, so the NHC innovation y spreads by about what R_pnp predicts for the
lateral velocity plus sigma_nhc^2 (S_0), unless VO errs more than R_pnp says. Innovation-based
covariance matching (Mehra 1970, "On the identification of variances and adaptive Kalman filtering"):

    sigma_v^2 = (1.4826 MAD(y))^2 - median(S_0)      over the last ``window`` NHC epochs,
                0 where that spread is under significant_excess(n) * median(S_0)

with MAD the median absolute deviation from the median, so that a few bad epochs do not decide. The
spread is taken about the innovations' own centre: a steady lateral bias is not counted. A bias
along VO's own error structure (the lateral-translation / yaw ambiguity that R_pnp's correlation
describes) is exactly what the paper's NHC removes through that correlation, and must keep it.
The model error added to R_pnp is a floor sigma_t^2 on each translation component (PNP_PARAM_ORDER),
sigma_t = sigma_v dt. NHC observes no rotation error; a rotation floor in the ratio measured on raw
0039 (0.19 mrad / 4.8 mm = 0.04 rad/m; 0.02 and 0.08 tried too) changed no figure on any real or
simulated drive to two digits, so there is none. The estimate uses past epochs only, and is zero
until ``min_epochs`` NHC epochs have been seen, so a drive whose VO is as good as R_pnp says (the
clean world) keeps the paper's filter.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: sigma of a Gaussian over its median absolute deviation
MAD_TO_SIGMA = 1.4826
#: the MAD of n Gaussian samples estimates sigma^2 with a relative standard error of about
#: 2.5 / sqrt(n) (0.25 at n = 100, 0.8 at the first n = 10)
MAD_VARIANCE_RELATIVE_SE = 2.5
#: standard errors the spread must exceed R_pnp's prediction by to count. The estimate is tested on
#: every epoch of a drive, over a sliding window, so a chance excess gets many tries: on 48 clean
#: synthetic straights of 400 m (80 s; R_pnp exact, rho -0.77 / 0 / +0.8), a fixed 1.5 x S_0 (about
#: 2 standard errors at n = 100) fired at some epoch on 32 of them, 2 standard errors of n on 26,
#: 3 on 7, 4 on 2. A false excess dilutes an R_pnp that is right and can turn NHC's gain into a loss
#: (hypothesis found VO+NHC 4 % above VO on one such straight). On raw 0039 the spread is about 9 x
#: S_0, far above any of these thresholds.
SIGNIFICANCE_Z = 4.0


def significant_excess(n: int) -> float:
    """The factor over S_0 below which the spread of ``n`` innovations counts as R_pnp's own."""
    return 1.0 + SIGNIFICANCE_Z * MAD_VARIANCE_RELATIVE_SE / np.sqrt(n)


class ModelErrorEstimate:
    """Running estimate of VO's lateral-velocity error beyond R_pnp, as a floor added to R_pnp."""

    def __init__(self, window: int, min_epochs: int):
        self.min_epochs = int(min_epochs)
        self._y: deque[float] = deque(maxlen=int(window))
        self._S0: deque[float] = deque(maxlen=int(window))
        self._sigma: float | None = None  # sigma_v of the samples as they are (None: to be computed)

    @property
    def lateral_velocity_sigma(self) -> float:
        """sigma_v (m/s): VO's lateral-velocity error beyond what R_pnp says; 0 until min_epochs."""
        if self._sigma is None:  # the medians only when a sample came in (the floor is asked every epoch)
            self._sigma = self._estimate()
        return self._sigma

    def _estimate(self) -> float:
        if len(self._y) < self.min_epochs:
            return 0.0
        y = np.asarray(self._y)
        spread2 = (MAD_TO_SIGMA * float(np.median(np.abs(y - np.median(y))))) ** 2
        S0 = float(np.median(self._S0))
        if spread2 < significant_excess(len(y)) * S0:  # as R_pnp predicts, within the estimate's own noise
            return 0.0
        return float(np.sqrt(spread2 - S0))

    def floor(self, dt: float) -> np.ndarray:
        """The 6x6 model-error covariance for an epoch of ``dt`` seconds, in PNP_PARAM_ORDER."""
        sigma_t = self.lateral_velocity_sigma * dt
        return np.diag([0.0] * 3 + [sigma_t**2] * 3)

    def add(self, innovation: float, S0: float) -> None:
        """One NHC epoch: its innovation y (m/s) and the variance S_0 R_pnp and sigma_nhc predict for it."""
        if np.isfinite(innovation) and np.isfinite(S0):
            self._y.append(float(innovation))
            self._S0.append(float(S0))
            self._sigma = None
