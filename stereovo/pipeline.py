"""One pipeline: a dataset through stereo VO, then the same motion stream through the NHC filter.

    dataset -> StereoOdometry.step -> Motion stream -> (a) accumulation: VO alone
                                                     -> (b) VONHCFilter: VO + NHC

Both outputs are camera-0 poses in the local ENU frame of the dataset's reference (origin: camera 0
at the first epoch). The motion stream can be saved and re-filtered with another configuration
without running the front end again (:func:`stereovo.io.save_motions` / :func:`stereovo.io.load_motions`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from stereovo.config import Config
from stereovo.datasets.base import StereoDataset, stream
from stereovo.errors import ImageError, StereoVOError
from stereovo.geodesy import T_ecef_enu
from stereovo.geometry import inv_T, make_T, relative_motion
from stereovo.odometry import StereoOdometry, accumulate
from stereovo.reference import R_ENU_CAM_ODOMETRY, DEFAULT_LLA0, Reference
from stereovo.types import Motion, MotionStatus


@dataclass
class RunResult:
    """Everything one run produced, ready for evaluation and reports."""

    name: str
    timestamps: np.ndarray
    motions: list[Motion]  # one per frame; motions[0] is the FIRST epoch
    T_enu_vo: np.ndarray  # (N, 4, 4) VO alone
    T_enu_vo_nhc: np.ndarray  # (N, 4, 4) VO + NHC
    nhc_applied: np.ndarray  # (N,) bool, NHC update made at that epoch
    v_c_nhc: np.ndarray  # (N, 3) the filter's corrected velocity per epoch (camera frame, m/s)
    omega_nhc: np.ndarray  # (N, 3) the filter's corrected angular rate per epoch (rad/s)
    lla0: np.ndarray
    vo_seconds: float = float("nan")  # wall time of the front end (decoding included)
    filter_seconds: float = float("nan")
    extra: dict = field(default_factory=dict)

    @property
    def flagged(self) -> list[Motion]:
        return [m for m in self.motions if m.status not in (MotionStatus.OK, MotionStatus.FIRST)]

    @property
    def frames(self) -> int:
        return len(self.motions)


def start_velocity(ref: Reference, timestamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Initial v_c and omega_ec_c from the reference's first interval (eq. 6, 9 applied to the truth)."""
    if len(ref) < 2:
        return np.zeros(3), np.zeros(3)
    from stereovo.mechanisation import rates_of_relative_pose

    dt = float(timestamps[1] - timestamps[0])
    return rates_of_relative_pose(relative_motion(ref.T_enu_cam0[0], ref.T_enu_cam0[1]), dt)


def start_state(dataset: StereoDataset, initial_speed: float = 0.0) -> tuple[Reference, np.ndarray, np.ndarray]:
    """The reference (or a placement at the default georeference), and the initial v_c and omega_ec_c.

    The paper takes the initial position, velocity and attitude as known: they come from the
    reference's first two epochs. Where there is no reference, the car starts level, heading north,
    at rest or at ``initial_speed`` (m/s) forward along camera z, without turning.
    """
    ref = dataset.reference
    if ref is None:
        n = len(dataset)
        T0 = np.tile(make_T(R_ENU_CAM_ODOMETRY, np.zeros(3)), (n, 1, 1))
        placed = Reference(T0, DEFAULT_LLA0.copy(), source="none (placed at the default georeference)")
        return placed, np.array([0.0, 0.0, float(initial_speed)]), np.zeros(3)
    return ref, *start_velocity(ref, np.asarray(dataset.reference_timestamps))


#: A run in which fewer than this fraction of the epochs after the first produced a motion is refused
#: (:func:`check_tracked`): VO alone would be the start pose held, VO+NHC pure coasting on the initial
#: speed, and their metrics would look like results. Half: a drive that loses more than every other
#: frame is broken input (cameras, calibration, images or settings), not a hard stretch of road.
MIN_TRACKED_FRACTION = 0.5
#: With no motion at all in this many epochs after the first, the front end stops at once.
ABORT_UNTRACKED_AFTER = 50


def check_tracked(dataset: StereoDataset, motions: list[Motion], final: bool = True) -> None:
    """Refuse a run in which (almost) nothing could be tracked, saying why and the likely causes."""
    epochs = [m for m in motions if m.status is not MotionStatus.FIRST]
    ok = sum(m.ok for m in epochs)
    if not epochs or (ok >= MIN_TRACKED_FRACTION * len(epochs) if final else ok > 0):
        return
    from collections import Counter

    counts = ", ".join(f"{n} {status.value}" for status, n in Counter(m.status for m in epochs if not m.ok).most_common())
    first = next(m.message for m in epochs if not m.ok)
    limit = f"under {MIN_TRACKED_FRACTION:.0%}" if final else "stopped early"
    raise StereoVOError(
        f"{dataset.root}: only {ok} of {len(epochs)} epochs produced a motion ({limit}; {counts}), so there is nothing "
        f"to report. Likely causes: left and right cameras swapped (image_0/image_1 or image_00/image_01), a wrong "
        f"calibration (baseline {dataset.rig.baseline:.3f} m, fx {dataset.rig.fx:.1f} px), or [tracking]/[motion] "
        f"settings. First flagged: {first}"
    )


def run_vo(dataset: StereoDataset, config: Config, progress: bool = True, desc: str = "VO",
           overlap: bool = True) -> tuple[list[Motion], float]:  # fmt: skip
    """The front end over the whole dataset: one Motion per frame (bad frames flagged, never fatal
    unless no epoch in the first ``ABORT_UNTRACKED_AFTER`` after the first produced a motion).
    ``overlap``: :class:`StereoOdometry`'s second thread (off where each core runs its own drive)."""
    vo = StereoOdometry(dataset.rig, config, overlap=overlap)
    motions: list[Motion] = []
    t0 = time.perf_counter()
    bar = tqdm(total=len(dataset), desc=desc, unit="frame", disable=not progress, leave=False)
    bad = 0
    for item in stream(dataset):
        if isinstance(item, ImageError):
            m = vo.skip(item.frame, float(dataset.timestamps[item.frame]), str(item))
        else:
            m = vo.step(item)
        motions.append(m)
        bad += m.status not in (MotionStatus.OK, MotionStatus.FIRST)
        if bad == ABORT_UNTRACKED_AFTER and len(motions) <= ABORT_UNTRACKED_AFTER + 1:
            bar.close()
            check_tracked(dataset, motions, final=False)
        bar.update(1)
        if bad:
            bar.set_postfix(flagged=bad, inliers=m.inliers)
        elif bar.n % 10 == 0:
            bar.set_postfix(inliers=m.inliers)
    bar.close()
    return motions, time.perf_counter() - t0


def run_filter_enu(motions: list[Motion], ref: Reference, v0: np.ndarray, w0: np.ndarray, config: Config,
                   filter_cls: type | None = None):
    """VO + NHC poses in the reference's ENU frame, where NHC was applied, corrected v_c and omega.

    ``filter_cls`` swaps in a subclass of VONHCFilter (the tests' deliberately broken filters).
    """
    from stereovo.filter import VONHCFilter, make_filter

    T_ecef_enu0 = T_ecef_enu(ref.lla0)
    flt = make_filter(T_ecef_enu0 @ ref.T_enu_cam0[0], config, v0, w0, filter_cls=filter_cls or VONHCFilter)
    out, applied, v, w = [ref.T_enu_cam0[0].copy()], [False], [np.asarray(v0, float)], [np.asarray(w0, float)]
    for m in motions[1:]:
        ep = flt.step(m)
        out.append(inv_T(T_ecef_enu0) @ ep.T_ecef_cam0)
        applied.append(bool(ep.nhc_applied))
        v.append(ep.v_c)
        w.append(ep.omega_ec_c)
    return np.stack(out), np.array(applied), np.stack(v), np.stack(w)


def run(dataset: StereoDataset, config: Config | None = None, progress: bool = True, name: str | None = None,
        motions: list[Motion] | None = None, initial_speed: float = 0.0) -> RunResult:
    """Run VO (unless ``motions`` are given) and both estimators on a dataset (``initial_speed``:
    the forward speed at the first epoch where the dataset has no reference, see :func:`start_state`)."""
    config = config or Config()
    if len(dataset) < 2:
        raise StereoVOError(f"{dataset.root}: {len(dataset)} frame(s); a run needs at least 2")
    ref, v0, w0 = start_state(dataset, initial_speed)
    if config.gnss.enabled:  # the GNSS stream checked before the front end runs (stereovo/gnss.py)
        from stereovo.gnss import drive_fixes

        drive_fixes(dataset, config)
    vo_seconds = float("nan")
    if motions is None:
        motions, vo_seconds = run_vo(dataset, config, progress)
    if len(motions) != len(dataset):
        raise StereoVOError(f"{len(motions)} motions for {len(dataset)} frames")
    check_tracked(dataset, motions)
    T_vo = accumulate(ref.T_enu_cam0[0], motions[1:])
    t0 = time.perf_counter()
    T_nhc, applied, v_nhc, w_nhc = run_filter_enu(motions, ref, v0, w0, config)
    filter_seconds = time.perf_counter() - t0
    extra = {}
    if config.gnss.enabled:  # VO+GNSS and VO+NHC+GNSS beside the two above (issue 17)
        from stereovo.gnss import run_for_dataset

        extra["gnss"], extra["gnss_fixes"] = run_for_dataset(dataset, motions, ref, v0, w0, config)
    return RunResult(name or dataset.root.name, np.asarray(dataset.timestamps), motions, T_vo, T_nhc, applied,
                     v_nhc, w_nhc, ref.lla0, vo_seconds, filter_seconds, extra)  # fmt: skip
