"""What the final fits' residuals say about the tracker's pixel errors (a diagnostic: bench/pixel_noise.py).

The residuals r = obs - pred of a point's current rows (uL, vL, uR) carry its current pixels'
errors and, through G = d pred / d previous (uL, vL, uR) (:func:`stereovo.motion.prediction_jacobian`),
its previous ones: E[r r^T] = S_cur + G S_prev G^T. Two models of S:

- independent, equally noisy pixels (eq. 4, the default triangulation weighting): S_cur = S_prev =
  s^2 I, so E[r r^T] = s^2 (I + G G^T); uL and uR correlate only through G;
- the tracking chain (``[motion] weighting = "tracking"``, :func:`stereovo.motion.tracking_chain`):
  current uL = t + a, current uR = t + m_c, previous uR = m_p, previous uL exact (t the temporal
  pass's error, which the stereo match of the spot at its answer carries into uR; a any error of
  the left pixel that uR does not share; m a stereo match's). Horizontally, with g = G's column
  for the previous uR: E[r_uL^2] = t^2 + a^2 + m^2 <g_L^2>, E[r_uL r_uR] = t^2 + m^2 <g_L g_R>,
  E[r_uR^2] = t^2 + m^2 + m^2 <g_R^2>. The weighting takes a = 0, m = t (each pass equally noisy).

:class:`ResidualMoments` keeps a drive's mean <r r^T>, <G G^T> and <g g^T>, gives the uL / uR
correlation and the uR / uL variance ratio measured and as each model predicts them, and solves the
chain's three moments for t, a and m. What the residuals cannot show is the part of a stereo match
error that a feature keeps from frame to frame (m_c and m_p alike): it cancels in r_uR, while it is
a depth error that moves the motion; so the learnt m is a lower bound.
"""

from __future__ import annotations

import numpy as np

from stereovo.camera import StereoRig
from stereovo.motion import STEREO_ROWS, predict, prediction_jacobian, tracking_chain


class ResidualMoments:
    """A drive's mean second moments of the inlier residuals (uL, vL, uR) and of G."""

    def __init__(self):
        self.rr = np.zeros((3, 3))
        self.GG = np.zeros((3, 3))
        self.gg = np.zeros((3, 3))
        self.count = 0

    def add(self, residuals: np.ndarray, G: np.ndarray) -> None:
        """One epoch's inlier residuals (n, 3) (obs - pred of uL, vL, uR) and G (n, 3, 3)."""
        r, G = np.asarray(residuals, float), np.asarray(G, float)
        self.rr += r.T @ r
        self.GG += np.einsum("nij,nkj->ik", G, G)
        self.gg += G[:, :, 2].T @ G[:, :, 2]
        self.count += len(r)

    def add_fit(self, params: np.ndarray, X_p: np.ndarray, obs: np.ndarray, prev_obs: np.ndarray, rig: StereoRig) -> None:
        """:meth:`add` with the residuals and G of the motion ``params`` on an epoch's inliers: points
        X_p observed as ``obs`` (n, 4: uL, vL, uR, vR), triangulated from ``prev_obs`` (n, 3)."""
        pred, _ = predict(params, X_p, rig, jacobian=False, rows=STEREO_ROWS["left"])
        self.add(np.asarray(obs)[:, :3] - pred, prediction_jacobian(params, prev_obs, rig, "left"))

    def mean_square(self) -> np.ndarray:
        """<r r^T> (3, 3) over uL, vL, uR."""
        return self._mean(self.rr)

    def _mean(self, M: np.ndarray) -> np.ndarray:
        return M / max(self.count, 1)

    @staticmethod
    def _corr_ratio(C: np.ndarray) -> tuple[float, float]:
        return float(C[0, 2] / np.sqrt(C[0, 0] * C[2, 2])), float(C[2, 2] / C[0, 0])

    def measured(self) -> tuple[float, float]:
        """(corr(r_uL, r_uR), var r_uR / var r_uL) of the residuals."""
        return self._corr_ratio(self._mean(self.rr))

    def independent(self) -> tuple[float, float]:
        """The same as independent, equally noisy pixels predict them: I + <G G^T>."""
        return self._corr_ratio(np.eye(3) + self._mean(self.GG))

    def pure_chain(self) -> tuple[float, float]:
        """The same as the weighting's chain (a = 0, m = t) predicts them."""
        S_prev, S_cur = tracking_chain("left")
        return self._corr_ratio(S_cur + S_prev[2, 2] * self._mean(self.gg))

    def variances(self) -> tuple[float, float, float]:
        """(t^2, a^2, m^2) of the horizontal rows: the chain's three moments solved."""
        R, g = self._mean(self.rr), self._mean(self.gg)
        m2 = (R[2, 2] - R[0, 2]) / (1.0 + g[2, 2] - g[0, 2])
        t2 = R[0, 2] - m2 * g[0, 2]
        return float(t2), float(R[0, 0] - t2 - m2 * g[0, 0]), float(m2)
