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
covariance matching (Mehra 1970, "On the identification of variances and adaptive Kalman filtering")
compares the innovations' spread over the last ``window`` NHC epochs with that prediction:

    spread^2 = (1.4826 MAD(y))^2,   an excess only where spread^2 >= significant_excess(n) * median(S_0),

with MAD the median absolute deviation from the median, so that a few bad epochs do not decide. The
spread is taken about the innovations' own centre: a steady lateral bias is not counted. A bias
along VO's own error structure (the lateral-translation / yaw ambiguity that R_pnp's correlation
describes) is exactly what the paper's NHC removes through that correlation, and must keep it.
Where the spread exceeds that prediction, its excess is split in two (the model below, ``covariance``):

    R_pnp' = k^2 R_pnp + diag(0, 0, 0, sigma_t^2, sigma_t^2, sigma_t^2),   sigma_t = sigma_v dt,
    k^2 = min(max((spread^2 - sigma_nhc^2) / P, 1), scale_cap^2),
    sigma_v^2 = spread^2 - sigma_nhc^2 - k^2 P,

with P = median over the window of R_pnp's own lateral-velocity variance of the innovation. The first
part says R_pnp is too small as a whole, its correlations right: what exact truth measures on the
rendered drives with KITTI-like images, where VO's motion errors follow R_pnp's structure (the
lateral-velocity / yaw-rate correlation -0.93 to -0.94 against R_pnp's -0.89 to -0.90) but their
NEES averages 16.9-18.4 instead of 6 on the three long routes (a factor 1.68-1.75 on the sigmas;
1.51-1.57 with clean images): errors common to many features of a pair that eq. 4's residual
variance cannot see (not the renderer's lock onto the pixel grid: with each pixel integrated over its
area the NEES stays 14 / 19, clean / kitti, on results/yaw_bias_sources.md's straight). Scaled so, the
lateral-velocity / yaw-rate correlation is kept and NHC corrects the heading through it as the paper
intends. ``scale_cap`` (default 1.7, the kitti profile's measured factor) bounds that part; the rest
of the excess is taken as lateral error independent of the rotation (the floor), as on raw 0039,
where the spread is 5-9 x R_pnp's and the measured correlation of the errors +0.14 to +0.17.
``scale_cap = 1`` is the former estimate (all of the excess in the floor, sigma_v^2 = spread^2 -
median(S_0)). NHC observes no rotation error; a rotation floor in the ratio measured on raw 0039
(0.19 mrad / 4.8 mm = 0.04 rad/m; 0.02 and 0.08 tried too) changed no figure on any real or
simulated drive to two digits, so there is none. The estimate uses past epochs only, and is zero
until ``min_epochs`` NHC epochs have been seen, so a drive whose VO is as good as R_pnp says (the
clean world) keeps the paper's filter.
"""

from __future__ import annotations

from collections import deque
from statistics import median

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
    """Running estimate of VO's error beyond R_pnp: a scale k^2 of R_pnp and a lateral floor."""

    def __init__(self, window: int, min_epochs: int, scale_cap: float = 1.0):
        if not scale_cap >= 1.0:
            raise ValueError(f"scale_cap = {scale_cap}: at least 1 (1: no scaling, the floor takes all of the excess)")
        self.min_epochs = int(min_epochs)
        self.scale_cap = float(scale_cap)
        self._y: deque[float] = deque(maxlen=int(window))
        self._S0: deque[float] = deque(maxlen=int(window))
        self._R_nhc: deque[float] = deque(maxlen=int(window))
        self._estimated: tuple[float, float] | None = None  # (k^2, sigma_v) of the samples (None: to be computed)

    @property
    def R_pnp_scale(self) -> float:
        """k^2: the factor R_pnp is too small by as a whole; 1 until min_epochs or without an excess."""
        return self._estimate()[0]

    @property
    def lateral_velocity_sigma(self) -> float:
        """sigma_v (m/s): VO's lateral-velocity error beyond k^2 R_pnp; 0 until min_epochs."""
        return self._estimate()[1]

    @property
    def acts(self) -> bool:
        """Whether :meth:`covariance` differs from R_pnp: a scale or a floor was estimated."""
        k2, sigma_v = self._estimate()
        return k2 != 1.0 or sigma_v > 0.0

    def _estimate(self) -> tuple[float, float]:
        if self._estimated is None:  # the medians only when a sample came in (asked every epoch)
            self._estimated = self._split()
        return self._estimated

    def _split(self) -> tuple[float, float]:
        if len(self._y) < self.min_epochs:
            return 1.0, 0.0
        # statistics.median: the same values as np.median, six times faster on these 100-sample
        # windows (the filter asks for them at every NHC epoch; a fifth of a filter step with numpy)
        y_med = median(self._y)
        spread2 = (MAD_TO_SIGMA * median([abs(v - y_med) for v in self._y])) ** 2
        S0 = float(median(self._S0))
        if spread2 < significant_excess(len(self._y)) * S0:  # as R_pnp predicts, within the estimate's own noise
            return 1.0, 0.0
        R_nhc = float(median(self._R_nhc))
        P = max(S0 - R_nhc, 1e-30)  # R_pnp's own share of the predicted spread
        k2 = min(max((spread2 - R_nhc) / P, 1.0), self.scale_cap**2)
        return k2, float(np.sqrt(max(spread2 - R_nhc - k2 * P, 0.0)))

    def covariance(self, R_pnp: np.ndarray, dt: float) -> np.ndarray:
        """R_pnp' = k^2 R_pnp + floor(dt), the motion covariance the VO update applies (PNP_PARAM_ORDER)."""
        return self.R_pnp_scale * R_pnp + self.floor(dt)

    def floor(self, dt: float) -> np.ndarray:
        """The 6x6 model-error covariance for an epoch of ``dt`` seconds, in PNP_PARAM_ORDER."""
        sigma_t = self.lateral_velocity_sigma * dt
        return np.diag([0.0] * 3 + [sigma_t**2] * 3)

    def add(self, innovation: float, S0: float, R_nhc: float = 0.0) -> None:
        """One NHC epoch: its innovation y (m/s), the variance S_0 R_pnp and sigma_nhc predict for it,
        and sigma_nhc^2 (``R_nhc``), the part of S_0 that is not VO's."""
        if np.isfinite(innovation) and np.isfinite(S0) and np.isfinite(R_nhc):
            self._y.append(float(innovation))
            self._S0.append(float(S0))
            self._R_nhc.append(float(R_nhc))
            self._estimated = None
