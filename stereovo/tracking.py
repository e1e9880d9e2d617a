"""Feature tracking for stereo VO (paper, section 2).

Shi-Tomasi corners with bucketing, pyramidal Lucas-Kanade (KLT, OpenCV) from the previous left image
to the current left image, a left-right correspondence on the rectified pair (row difference and
positive disparity), and the circular check prev-left -> cur-left -> cur-right -> prev-right, which
must land back on the previous right match. Features are replenished every frame in buckets that lost
theirs; by default only those runs of buckets are searched (the corner measure costs as much as the
area it covers), against the quality threshold of the whole image. (OpenCV's Python binding takes no
prebuilt pyramid in calcOpticalFlowPyrLK, so each call builds its own.)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stereovo.config import TrackingConfig


@dataclass
class StereoFeatures:
    """Features of one frame with their stereo match: pixel positions in the left and right images."""

    ids: np.ndarray  # (N,) int64, stable across frames
    left: np.ndarray  # (N, 2) float32
    right: np.ndarray  # (N, 2) float32
    age: np.ndarray  # (N,) int32, frames the feature has been tracked

    @classmethod
    def empty(cls) -> StereoFeatures:
        return cls(np.empty(0, np.int64), np.empty((0, 2), np.float32), np.empty((0, 2), np.float32), np.empty(0, np.int32))

    def __len__(self) -> int:
        return len(self.ids)

    def take(self, keep: np.ndarray) -> StereoFeatures:
        return StereoFeatures(self.ids[keep], self.left[keep], self.right[keep], self.age[keep])

    @staticmethod
    def concat(a: StereoFeatures, b: StereoFeatures) -> StereoFeatures:
        return StereoFeatures(
            np.concatenate([a.ids, b.ids]),
            np.concatenate([a.left, b.left]),
            np.concatenate([a.right, b.right]),
            np.concatenate([a.age, b.age]),
        )


@dataclass
class StereoTracks:
    """Features seen in both stereo pairs of an epoch: previous (left, right) and current (left, right)."""

    ids: np.ndarray
    prev_left: np.ndarray
    prev_right: np.ndarray
    cur_left: np.ndarray
    cur_right: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


class StereoTracker:
    """Tracks stereo features from frame to frame. Call :meth:`process` once per stereo pair."""

    def __init__(self, config: TrackingConfig | None = None):
        self.cfg = config or TrackingConfig()
        c = self.cfg
        self._win = (c.klt_window, c.klt_window)
        self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, c.klt_iterations, c.klt_epsilon)
        self._stereo_levels = c.klt_levels + 1  # disparities reach ~100 px on near points
        self._next_id = 0
        self.features = StereoFeatures.empty()
        self._prev_images: tuple[np.ndarray, np.ndarray] | None = None
        self._strongest: float | None = None  # strongest Shi-Tomasi response of the image (free-cells search)
        self._since_refresh = 0

    def reset(self) -> None:
        """Forget the previous frame (after a failed epoch the next frame starts a new track set)."""
        self.features = StereoFeatures.empty()
        self._prev_images = None
        self._strongest = None

    # -- building blocks -------------------------------------------------------------------------
    def _klt(self, img_a: np.ndarray, img_b: np.ndarray, pts: np.ndarray, guess: np.ndarray | None, levels: int):
        """KLT from image a to image b; returns positions in b and a validity mask."""
        if len(pts) == 0:
            return np.empty((0, 2), np.float32), np.zeros(0, bool)
        p0 = np.ascontiguousarray(pts, dtype=np.float32).reshape(-1, 1, 2)
        flags = 0
        p1 = None
        if guess is not None:
            p1 = np.ascontiguousarray(guess, dtype=np.float32).reshape(-1, 1, 2).copy()
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            img_a, img_b, p0, p1, winSize=self._win, maxLevel=levels, criteria=self._criteria, flags=flags
        )
        return p1.reshape(-1, 2), st.reshape(-1).astype(bool)

    def _inside(self, pts: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        m = 2.0
        return (pts[:, 0] >= m) & (pts[:, 0] < w - 1 - m) & (pts[:, 1] >= m) & (pts[:, 1] < h - 1 - m)

    def _stereo_ok(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        c = self.cfg
        return (np.abs(right[:, 1] - left[:, 1]) <= c.max_row_difference) & (left[:, 0] - right[:, 0] >= c.min_disparity)

    def _cells(self, pts: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        c = self.cfg
        col = np.clip((pts[:, 0] * c.grid_cols / w).astype(int), 0, c.grid_cols - 1)
        row = np.clip((pts[:, 1] * c.grid_rows / h).astype(int), 0, c.grid_rows - 1)
        return row * c.grid_cols + col

    def _detect(self, img: np.ndarray, existing: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners away from existing features, bucketed to at most max_per_cell per cell."""
        c = self.cfg
        n_cells = c.grid_cols * c.grid_rows
        counts = np.bincount(self._cells(existing, img.shape), minlength=n_cells) if len(existing) else np.zeros(n_cells, int)
        room = min(c.max_features - len(existing), int(np.maximum(c.max_per_cell - counts, 0).sum()))
        if room <= 0:
            return np.empty((0, 2), np.float32)
        mask = np.full(img.shape, 255, np.uint8)
        for x, y in existing:
            cv2.circle(mask, (int(x), int(y)), c.min_distance, 0, -1)
        if c.detect_in_free_cells_only:
            # only runs of cells with room worth filling (a third of a cell's cap, or empty) are searched
            need = ((c.max_per_cell - counts) >= max(1, c.max_per_cell // 3)).reshape(c.grid_rows, c.grid_cols)
            found = self._detect_in_runs(img, mask, need)
        else:  # one search over the whole image
            pts = cv2.goodFeaturesToTrack(
                img, maxCorners=4 * n_cells * c.max_per_cell, qualityLevel=c.quality_level,
                minDistance=c.min_distance, mask=mask, blockSize=c.block_size,
            )  # fmt: skip
            found = [pts.reshape(-1, 2)] if pts is not None else []
        if not found:
            return np.empty((0, 2), np.float32)
        corners = np.concatenate(found)
        # each run's corners come sorted by strength, strongest first, and a cell lies in one run
        cells = self._cells(corners, img.shape)
        # rank of each corner inside its cell, in strength order: keep the cell's strongest up to its room
        order = np.argsort(cells, kind="stable")
        sorted_cells = cells[order]
        first = np.searchsorted(sorted_cells, sorted_cells, side="left")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order)) - first
        keep = rank < (c.max_per_cell - counts[cells])
        new = corners[keep]
        return new[:room]

    def _detect_in_runs(self, img: np.ndarray, mask: np.ndarray, need: np.ndarray) -> list[np.ndarray]:
        """Corners in each horizontal run of cells that needs them, strongest first within a run.

        Shi-Tomasi's quality threshold is relative to the strongest corner of the IMAGE, not of the
        run (a run of road or sky would otherwise lower it and let in weak corners that KLT cannot
        hold; on KITTI raw 0005 that cost 0.2 % of scale). The image's strongest response is measured
        over the whole image every ``quality_refresh_every`` frames and raised by any run that beats it.
        """
        c = self.cfg
        h, w = img.shape
        if self._strongest is None or self._since_refresh >= c.quality_refresh_every:
            self._strongest = float(cv2.cornerMinEigenVal(img, c.block_size).max())
            self._since_refresh = 0
        self._since_refresh += 1
        xs = np.round(np.arange(c.grid_cols + 1) * w / c.grid_cols).astype(int)
        ys = np.round(np.arange(c.grid_rows + 1) * h / c.grid_rows).astype(int)
        pad = c.block_size // 2 + 2  # support of the corner measure: block window + Sobel aperture
        found = []
        for r in range(c.grid_rows):
            cols = np.flatnonzero(need[r])
            for run in np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1) if len(cols) else []:
                x0, x1, y0, y1 = xs[run[0]], xs[run[-1] + 1], ys[r], ys[r + 1]
                # the window reaches past the run by the measure's support, masked out there: a crop's
                # own border would be reflected, and a reflected oblique edge is a false corner
                X0, X1, Y0, Y1 = max(x0 - pad, 0), min(x1 + pad, w), max(y0 - pad, 0), min(y1 + pad, h)
                run_mask = np.zeros((Y1 - Y0, X1 - X0), np.uint8)
                run_mask[y0 - Y0 : y1 - Y0, x0 - X0 : x1 - X0] = mask[y0:y1, x0:x1]
                pts, quality = cv2.goodFeaturesToTrackWithQuality(
                    img[Y0:Y1, X0:X1], 4 * len(run) * c.max_per_cell, c.quality_level, c.min_distance, run_mask,
                    blockSize=c.block_size,
                )  # fmt: skip
                if pts is None or len(pts) == 0:
                    continue
                quality = quality.reshape(-1)
                self._strongest = max(self._strongest, float(quality[0]))
                strong = quality >= c.quality_level * self._strongest
                found.append(pts.reshape(-1, 2)[strong] + np.float32([X0, Y0]))
        return found

    # -- one frame -------------------------------------------------------------------------------
    def process(self, left: np.ndarray, right: np.ndarray, predicted_left: np.ndarray | None = None) -> StereoTracks:
        """Track the previous frame's stereo features into this pair (:meth:`track`), replenish
        (:meth:`replenish`), return the tracks."""
        tracks, survivors = self.track(left, right, predicted_left)
        self.replenish(left, right, survivors)
        return tracks

    def track(self, left: np.ndarray, right: np.ndarray,
              predicted_left: np.ndarray | None = None) -> tuple[StereoTracks, StereoFeatures]:  # fmt: skip
        """The previous frame's stereo features tracked into this pair: the epoch's tracks, and the
        features that survive (their current positions), for :meth:`replenish`.

        KLT passes: previous-left -> current-left (temporal); current-left -> current-right (stereo,
        guessed with the previous disparity); current-right -> previous-right, which closes the circle
        prev-left -> cur-left -> cur-right -> prev-right and must land on the previous right match
        (a wrong stereo match of the previous frame fails here too).

        ``predicted_left`` (one row per current feature, e.g. the previous motion applied to the
        triangulated points) seeds the temporal pass, which then needs fewer pyramid levels; every
        pass that starts from a guess uses ``klt_levels_guided``. Reads the tracker's state, changes
        none of it: the motion of the tracks may be estimated while :meth:`replenish` runs.
        """
        c = self.cfg
        prev = self.features
        tracks = StereoTracks(np.empty(0, np.int64), *(np.empty((0, 2), np.float32),) * 4)
        survivors = StereoFeatures.empty()
        if self._prev_images is not None and len(prev):
            prev_left_img, prev_right_img = self._prev_images
            ok = np.zeros(len(prev), bool)
            if predicted_left is not None and len(predicted_left) == len(prev):
                cur_l, ok = self._klt(prev_left_img, left, prev.left, predicted_left, c.klt_levels_guided)
            if ok.mean() < 0.5:  # no prediction, or the motion changed: the full pyramid
                cur_l, ok = self._klt(prev_left_img, left, prev.left, None, c.klt_levels)
            ok &= self._inside(cur_l, left.shape)
            cand, cur_l = prev.take(ok), cur_l[ok]
            disparity = np.zeros((len(cand), 2), np.float32)
            disparity[:, 0] = cand.left[:, 0] - cand.right[:, 0]
            cur_r, ok = self._klt(left, right, cur_l, cur_l - disparity, c.klt_levels_guided)
            ok &= self._inside(cur_r, right.shape) & self._stereo_ok(cur_l, cur_r)
            # back to the previous right image, guessed with the left image's flow (not with the answer)
            back_r, ok_b = self._klt(right, prev_right_img, cur_r, cur_r - (cur_l - cand.left), c.klt_levels_guided)
            ok &= ok_b & (np.linalg.norm(back_r - cand.right, axis=1) <= c.circular_threshold)
            tracks = StereoTracks(cand.ids[ok], cand.left[ok], cand.right[ok], cur_l[ok], cur_r[ok])
            survivors = StereoFeatures(cand.ids[ok], cur_l[ok], cur_r[ok], cand.age[ok] + 1)
        return tracks, survivors

    def replenish(self, left: np.ndarray, right: np.ndarray, survivors: StereoFeatures) -> None:
        """This pair becomes the previous one: its features are the survivors and new corners in the
        buckets they leave free, matched left -> right (:meth:`_new_features`)."""
        self.features = StereoFeatures.concat(survivors, self._new_features(left, right, survivors))
        self._prev_images = (left, right)

    def _new_features(self, left: np.ndarray, right: np.ndarray, survivors: StereoFeatures) -> StereoFeatures:
        """Corners in the buckets that have room, matched into the right image.

        A wrong match here is caught by the next frame's circular check before it is ever used.
        """
        new_l = self._detect(left, survivors.left)
        new_r, ok = self._klt(left, right, new_l, new_l, self._stereo_levels)
        ok &= self._inside(new_r, right.shape) & self._stereo_ok(new_l, new_r)
        n = int(ok.sum())
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return StereoFeatures(ids, new_l[ok].astype(np.float32), new_r[ok].astype(np.float32), np.zeros(n, np.int32))
