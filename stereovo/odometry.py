"""Stereo visual odometry: one :class:`StereoOdometry` step per stereo pair yields one :class:`Motion`.

The VO-only trajectory is the accumulation of the motions: ``T_w_c(k) = T_w_c(k-1) @ inv(T_c_p(k))``.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager, nullcontext
from dataclasses import replace

import cv2
import numpy as np

from stereovo.camera import StereoRig
from stereovo.config import Config
from stereovo.disparity_offset import DisparityOffsetEstimate, epoch_offset, scale_right_columns, stereo_observations
from stereovo.geometry import inv_T
from stereovo.motion import STEREO_ROWS, MotionEstimator, motion_from_estimate, predict
from stereovo.regional_noise import RegionalNoise
from stereovo.track_residuals import TrackResiduals
from stereovo.tracking import StereoTracker, StereoTracks
from stereovo.types import Motion, MotionStatus, StereoFrame


@contextmanager
def opencv_pool(threads: int) -> Iterator[None]:
    """OpenCV's own thread pool set to ``threads`` for the block, and set back after it. The pool is
    the process's (OpenCV has no per-call setting)."""
    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def next_pose(T_w_p: np.ndarray, motion: Motion) -> np.ndarray:
    """One step of VO alone: T_w_c = T_w_p @ inv(T_c_p) (eq. 1's motion undone); a non-OK motion keeps the pose."""
    return T_w_p @ inv_T(motion.T_c_p) if motion.ok else T_w_p.copy()


def accumulate(T_w_c0: np.ndarray, motions: list[Motion]) -> np.ndarray:
    """VO-only poses (N+1, 4, 4): the start pose, then one per motion (:func:`next_pose`)."""
    out = [np.asarray(T_w_c0, dtype=float)]
    for m in motions:
        out.append(next_pose(out[-1], m))
    return np.stack(out)


class StereoOdometry:
    """Frame-to-frame stereo VO (paper, section 2): tracking, triangulation, RANSAC + Gauss-Newton.

    ``overlap``: the new corners of a pair (:meth:`StereoTracker.replenish`, which neither the
    motion nor the disparity offset needs) are found on a second thread while the epoch's motion is
    estimated, and the epoch's own disparity-offset fit runs there while the next pair is tracked
    (OpenCV and numpy's larger operations release the GIL). That fit joins the running estimate
    after the next epoch's motion, with or without the overlap: epoch k is estimated with the offset
    of the epochs before k - 1 (a running mean over the drive, which one epoch moves by a fraction
    of its standard error), so the motions are the same either way. ``opencv_threads``: OpenCV's
    own pool while a step overlaps (:func:`opencv_pool`; None, the default, leaves it as it is), as the
    odometry's own threads (this one, the second one, a dataset's prefetch) already fill the cores.
    One thread there was measured at KITTI size on 2 cores, the two taken in turn (``python -m
    bench.bench_vo``, two runs of 5 passes): on odometry 00 20.5 / 22.6 against 22.1 / 22.8 ms a frame,
    on raw 0005 23.4 / 23.3 against 22.8 / 23.9, at 1384x1032 38.7 / 39.7 against 38.0 / 38.0: within
    the machine's spread, not the default. The motions are the same either way, as OpenCV's parallel loops split
    the points or rows, not the sums.
    """

    def __init__(self, rig: StereoRig, config: Config | None = None, overlap: bool = True,
                 opencv_threads: int | None = None):  # fmt: skip
        self.rig = rig
        self.opencv_threads = opencv_threads
        self.config = config or Config()
        self.tracker = StereoTracker(self.config.tracking)
        self.estimator = MotionEstimator(rig, self.config.motion)
        self._t_prev: float | None = None
        self._last_params: np.ndarray | None = None
        self.last_tracks: StereoTracks | None = None
        mc = self.config.motion
        self.disparity_offset = DisparityOffsetEstimate(mc.disparity_offset_prior_epochs, mc.disparity_offset,
                                                        mc.disparity_offset_floor)  # fmt: skip
        self.regional_noise = (RegionalNoise(mc.regional_noise_bands, mc.regional_noise_memory, rig.width or 2.0 * rig.u0,
                                             mc.stereo_rows) if mc.regional_noise else None)  # fmt: skip
        self.track_residuals = (TrackResiduals(mc.track_residual_scale, len(STEREO_ROWS[mc.stereo_rows]))
                                if mc.track_residual_weighting else None)  # fmt: skip
        self._replenisher = ThreadPoolExecutor(1, thread_name_prefix="stereovo-replenish") if overlap else None
        self._offset_fit = None  # the last epoch's disparity-offset fit (a Future), not yet in the estimate

    def right_columns_calibrated(self, tracks: StereoTracks) -> StereoTracks:
        """The tracks with their right columns through ``[motion] right_column_scale``
        (:func:`scale_right_columns`; the tracker keeps the pixels it measured), as the motion, its
        disparity-offset fit and :meth:`observations` take them."""
        s, u0 = self.config.motion.right_column_scale, self.rig.u0
        return replace(tracks, prev_right=scale_right_columns(tracks.prev_right, u0, s),
                       cur_right=scale_right_columns(tracks.cur_right, u0, s))

    def observations(self, tracks: StereoTracks) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Previous-frame points (triangulated, eq. 2 inverted, the disparity offset undone), current
        (uL, vL, uR, vR), previous (uL, vL, uR), and which tracks they are (indices into ``tracks``)."""
        X_p, obs, prev = stereo_observations(tracks.prev_left, tracks.prev_right[:, 0], tracks.cur_left,
                                             tracks.cur_right, self.rig, self.disparity_offset.delta)  # fmt: skip
        keep = np.flatnonzero((X_p[:, 2] > 0.5) & (X_p[:, 2] < self.config.motion.max_depth))
        return X_p[keep], obs[keep], prev[keep], keep

    def blank_reason(self, frame: StereoFrame) -> str | None:
        """Why a frame cannot be tracked (a uniform image), naming the file, or None."""
        for img, path, side in ((frame.left, frame.left_path, "left"), (frame.right, frame.right_path, "right")):
            std = float(img[::4, ::4].std())
            if std < self.config.tracking.min_texture_std:
                name = path if path is not None else f"{side} image"
                return f"frame {frame.index}: {name} is blank (grey-level std {std:.2f}): no features to track"
        return None

    def _predict_left(self) -> np.ndarray | None:
        """Where the tracked features should appear if the last motion repeats (seeds the KLT)."""
        feats = self.tracker.features
        if self._last_params is None or len(feats) == 0:
            return None
        from stereovo.motion import predict

        right = scale_right_columns(feats.right, self.rig.u0, self.config.motion.right_column_scale)
        X_p = self.rig.triangulate(feats.left, right[:, 0] + self.disparity_offset.delta)
        with np.errstate(all="ignore"):
            uv = predict(self._last_params, X_p, self.rig, jacobian=False)[0][:, :2]
        bad = ~np.isfinite(uv).all(axis=1) | (X_p[:, 2] <= 0.5)
        uv[bad] = feats.left[bad]
        return uv.astype(np.float32)

    def skip(self, index: int, t: float, reason: str) -> Motion:
        """Flag an epoch whose images could not be used; the next good frame bridges the gap."""
        dt = float(t - self._t_prev) if self._t_prev is not None else 0.0
        return Motion(index, t, dt, status=MotionStatus.BAD_FRAME, message=reason)

    def step(self, frame: StereoFrame) -> Motion:
        """Process one stereo pair and return the motion since the previous good pair."""
        reason = self.blank_reason(frame)
        if reason is not None:
            return self.skip(frame.index, frame.t, reason)
        pool = self._replenisher is not None and self.opencv_threads is not None
        with opencv_pool(self.opencv_threads) if pool else nullcontext():
            tracks, survivors = self.tracker.track(frame.left, frame.right, self._predict_left())
            self.last_tracks = tracks
            if self._replenisher is None:
                self.tracker.replenish(frame.left, frame.right, survivors)
                return self.motion_from_tracks(tracks, frame.index, frame.t)
            replenished = self._replenisher.submit(self.tracker.replenish, frame.left, frame.right, survivors)
            try:
                return self.motion_from_tracks(tracks, frame.index, frame.t)
            finally:
                replenished.result()  # the next pair is tracked from these features; raises what replenishing raised

    def motion_from_tracks(self, tracks: StereoTracks, index: int, t: float) -> Motion:
        """Eq. 1-4 on one epoch's stereo tracks (the first call only starts the clock), then the
        disparity offset's update from the epoch's inliers."""
        if self._t_prev is None:
            self._t_prev = t
            return Motion(index, t, 0.0, status=MotionStatus.FIRST, message="first frame")
        dt = float(t - self._t_prev)
        self._t_prev = t
        tracks = self.right_columns_calibrated(tracks)
        X_p, obs, prev_obs, which = self.observations(tracks)
        sigmas = self.regional_noise.row_sigmas(prev_obs[:, 0]) if self.regional_noise is not None else None
        if self.track_residuals is not None:  # each track's residual history (stereovo/track_residuals.py)
            ids = tracks.ids[which]
            own = self.track_residuals.row_sigmas(ids)
            sigmas = own if sigmas is None else sigmas * own
        est = self.estimator.estimate(X_p, obs, self._last_params, prev_obs, sigmas)
        if self.regional_noise is not None and not isinstance(est, str):  # for the epochs after this one
            inl = est.inliers
            self.regional_noise.add_fit(est.params, X_p[inl], obs[inl], prev_obs[inl, 0], self.rig)
        if self.track_residuals is not None:
            if isinstance(est, str):
                self.track_residuals.reset()
            else:
                inl, rows = est.inliers, STEREO_ROWS[self.config.motion.stereo_rows]
                pred = predict(est.params, X_p[inl], self.rig, jacobian=False, rows=rows)[0]
                self.track_residuals.update(ids[inl], obs[inl][:, rows] - pred)
        motion = motion_from_estimate(index, t, dt, est, len(tracks))
        motion.disparity_offset = self.disparity_offset.delta
        self._join_offset_fit()
        if motion.ok:
            self._last_params = np.concatenate([motion.angles, motion.T])
            if self.config.motion.estimate_disparity_offset:  # from this epoch's inliers
                self._start_offset_fit(self._last_params, tracks, which[est.inliers])
        else:
            self._last_params = None
            motion.message = f"frame {index}: {motion.message}"
        return motion

    def _start_offset_fit(self, params: np.ndarray, tracks: StereoTracks, inliers: np.ndarray) -> None:
        """This epoch's own disparity-offset fit (:func:`epoch_offset`), on the second thread where
        there is one; it joins the running estimate after the next epoch's motion."""
        args = (params, tracks, inliers, self.rig, self.disparity_offset.delta)
        if self._replenisher is None:
            future: Future = Future()
            future.set_result(epoch_offset(*args))
        else:
            future = self._replenisher.submit(epoch_offset, *args)
        self._offset_fit = future

    def _join_offset_fit(self) -> None:
        """Add the pending epoch's fit to the running estimate (raises what the fit raised)."""
        if self._offset_fit is not None:
            fit, self._offset_fit = self._offset_fit, None
            self.disparity_offset.add(*fit.result())

    def finish(self) -> None:
        """Add the last epoch's disparity-offset fit to the estimate (its value at the drive's end)."""
        self._join_offset_fit()
