"""Beyond the paper, off by default (``[motion] regional_noise``): each image region's own pixel noise, measured
from the residuals of the epochs before and used as the weight of eq. 3-4.

Eq. 4 takes one pixel noise for every point. On real KITTI frames the residuals of the final fit
are not alike across the image: in the outer tenth on either side the horizontal rows (uL, uR)
scatter 2-3.5 times the variance of the centre's, at any flow, where the vertical row hardly
changes (rectified, undistorted periphery: resampled, softer; results/kitti/error_sources.md holds
what it changes). With one noise the outer columns pull the fit as hard as the centre; their
residuals there are also biased outward by 0.2-0.45 px, and where the near scene is not spread alike
left and right (parked cars on the right) that becomes a yaw-rate bias (-0.70 mrad/s on raw 0005).

Here the image is cut into ``regional_noise_bands`` vertical bands by the previous left column of
each point. Each band keeps a running mean square of its inliers' residuals, the two horizontal
rows and the vertical row apart: the mean over all its points until it has seen
``regional_noise_memory`` epochs' worth, then an exponential memory of that many epochs; a
point's rows are then weighted by the inverse of its band's mean square over the median band's
(relative, so the unit-weight variance of eq. 4 still comes from the residuals). Where the noise
is alike everywhere (the rendered drives) the weights stay near one.
"""

from __future__ import annotations

import numpy as np

from stereovo.motion import STEREO_ROWS, predict


class RegionalNoise:
    """Running per-band mean squares of the horizontal and the vertical residual rows."""

    def __init__(self, bands: int, memory: float, width: float, stereo_rows: str = "left"):
        self.bands, self.memory, self.width = int(bands), float(memory), float(width)
        self.rows = STEREO_ROWS[stereo_rows]  # the observation rows the fit uses (uL, vL, uR[, vR])
        self.mean_square: np.ndarray | None = None  # (2, bands): horizontal rows, vertical row (px^2)
        self.counted = np.zeros(self.bands)  # points seen in each band so far

    def band(self, u: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(u, float) * self.bands / self.width).astype(int), 0, self.bands - 1)

    def row_sigmas(self, u_prev: np.ndarray) -> np.ndarray | None:
        """(n, r) relative sigma of each point's observation rows (:attr:`rows`), or None before any
        residual has been seen."""
        if self.mean_square is None:
            return None
        rel = np.sqrt(self.mean_square / np.median(self.mean_square, axis=1, keepdims=True))
        b = self.band(u_prev)
        per_row = {0: rel[0, b], 1: rel[1, b], 2: rel[0, b], 3: rel[1, b]}
        return np.stack([per_row[k] for k in self.rows], axis=1)

    def add(self, u_prev: np.ndarray, residuals: np.ndarray) -> None:
        """One epoch's inlier residuals (n, r) (obs - pred, rows as :attr:`rows`) into the bands; each
        band moves toward this epoch's mean square by its share of ``memory`` mean epochs."""
        if len(residuals) == 0:
            return
        r = np.asarray(residuals, float)
        horizontal = [i for i, k in enumerate(self.rows) if k in (0, 2)]
        vertical = [i for i, k in enumerate(self.rows) if k in (1, 3)]
        b = self.band(u_prev)
        n = np.bincount(b, minlength=self.bands).astype(float)
        sums = np.stack([np.bincount(b, np.mean(r[:, horizontal] ** 2, axis=1), self.bands),
                         np.bincount(b, np.mean(r[:, vertical] ** 2, axis=1), self.bands)])  # fmt: skip
        seen = n > 0
        current = np.where(seen, sums / np.maximum(n, 1.0), np.nan)
        self.counted += n
        if self.mean_square is None:
            fill = np.nanmedian(current, axis=1, keepdims=True)
            self.mean_square = np.where(seen, current, fill)
            return
        # the mean of all points so far while a band has seen fewer than ``memory`` epochs' worth,
        # then an exponential memory of that many epochs
        step = n / np.maximum(np.minimum(self.counted, self.memory * max(n.mean(), 1.0)), 1.0)
        self.mean_square = np.where(seen, (1.0 - step) * self.mean_square + step * np.nan_to_num(current), self.mean_square)

    def add_fit(self, params: np.ndarray, X_p: np.ndarray, obs: np.ndarray, u_prev: np.ndarray, rig) -> None:
        """:meth:`add` with the residuals of the motion ``params`` on points X_p observed as ``obs``
        (n, 4: uL, vL, uR, vR)."""
        pred, _ = predict(params, X_p, rig, jacobian=False, rows=self.rows)
        self.add(u_prev, obs[:, self.rows] - pred)
