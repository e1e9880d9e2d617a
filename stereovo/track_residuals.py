"""Beyond the paper, off by default: a track whose residuals keep one sign weighs less.

Eq. 3's weight treats every epoch's pixel errors as fresh: a point that fitted badly in the last
epochs weighs as much as one that fitted well. A rigid, well-tracked point's final-fit residuals
scatter about zero from epoch to epoch; a point whose residuals keep their sign is one the model
does not describe (a moving object, an occlusion edge, a template that slides over its texture, a
stereo match pulled the same way in every pair), and its next residual is likely to lean the same
way. Each track keeps the mean m of its final-fit residuals (px, per observation row) over the
epochs it was an inlier in a row; in the next epoch its rows' relative sigmas are

    s = sqrt(1 + (m / s_0)^2)                     (``MotionConfig.track_residual_scale`` = s_0)

(the weight of eq. 3-4 as ``row_sigmas``: Sigma -> D Sigma D, D = diag(s)), 1 for a track without
such a history. A track that leaves the inliers loses its history. Written here because no library
keeps a per-track residual memory for a frame-to-frame VO's weights.
"""

from __future__ import annotations

import numpy as np


class TrackResiduals:
    """The residual history of the tracks that were inliers in the last epoch, by track id."""

    def __init__(self, scale_px: float, rows: int):
        self.scale_px = float(scale_px)
        self.rows = int(rows)
        self.ids = np.empty(0, np.int64)  # sorted
        self.count = np.empty(0)
        self.total = np.empty((0, self.rows))

    def _lookup(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For tracks ``ids``: which have a history (mask) and where it is (indices, for those)."""
        if len(self.ids) == 0:
            return np.zeros(len(ids), bool), np.empty(0, int)
        pos = np.minimum(np.searchsorted(self.ids, ids), len(self.ids) - 1)
        seen = self.ids[pos] == ids
        return seen, pos[seen]

    def row_sigmas(self, ids: np.ndarray) -> np.ndarray:
        """(n, rows) relative sigmas of the points of tracks ``ids`` (1 without a history)."""
        ids = np.asarray(ids, np.int64)
        out = np.ones((len(ids), self.rows))
        seen, at = self._lookup(ids)
        out[seen] = np.sqrt(1.0 + (self.total[at] / self.count[at, None] / self.scale_px) ** 2)
        return out

    def update(self, ids: np.ndarray, residuals: np.ndarray) -> None:
        """The epoch's inliers (track ids) and their final-fit residuals (n, rows), obs - pred in px;
        every other track's history ends."""
        ids = np.asarray(ids, np.int64)
        residuals = np.asarray(residuals, float).reshape(len(ids), self.rows)
        count, total = np.ones(len(ids)), residuals.copy()
        seen, at = self._lookup(ids)
        count[seen] += self.count[at]
        total[seen] += self.total[at]
        order = np.argsort(ids)
        self.ids, self.count, self.total = ids[order], count[order], total[order]

    def reset(self) -> None:
        """A failed epoch: no track's history carries over."""
        self.update(np.empty(0, np.int64), np.empty((0, self.rows)))
