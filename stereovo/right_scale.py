"""The right image's column scale (``[motion] right_column_scale``), calibrated against a reference's
yaw rate.

A rectified pair whose right image is magnified against the left (its focal length off by a few
parts in 10^4, which a calibration can leave) carries a disparity error that grows with the
column (:func:`stereovo.disparity_offset.scale_right_columns`). During forward motion the motion
fit takes it up as a yaw rate and leaves no residual that shows it, so the images of one epoch say
little about it (``python -m bench.right_scale``: on the twins rendered with a known magnification
the two stereo pairs' own fit finds 85-90 % of it, on the real extracts a third of what the gyro
says). It is calibrated the way a gyro calibrates a heading: VO runs at a few fixed scales, its
yaw-rate bias against the reference's is fitted as a line in the scale, and the scale where the
line crosses zero is taken. On a raw KITTI drive the reference should be its OXTS gyros
(``reference_from = "rates"``). A drive whose yaw rate hardly answers the scale (raw 0039, a
straight: 0.04 mrad/s per 1e-3 against 1.1 on the turning 0005) cannot tell it; the fit's
standard error says so.

Hand-written: no library calibrates a stereo pair's relative scale against a gyro.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from stereovo.config import Config
from stereovo.errors import StereoVOError

#: the scales VO is run at (|s| up to 9e-4: 0.56 px at the borders of KITTI's images)
SCALES = (-9e-4, -6e-4, -3e-4, 0.0, 3e-4)
#: a calibration whose standard error is above this does not tell the scale (a third of the sweep's reach)
RESOLVED_SIGMA = 3e-4


@dataclass
class ScaleFit:
    """The scale where VO's yaw-rate bias crosses zero, and what it was fitted from."""

    scale: float
    sigma: float  # its standard error: the bias's over the line's slope
    slope: float  # d bias / d scale, rad/s per unit scale
    bias_at_zero: float  # rad/s: the line at scale 0
    biases: list[tuple[float, float, float]]  # (scale, mean, standard error of the mean), rad/s

    @property
    def resolved(self) -> bool:
        return bool(np.isfinite(self.sigma) and self.sigma <= RESOLVED_SIGMA)


def zero_crossing(scales, means, sems) -> ScaleFit:
    """The least-squares line through the biases ``means`` (rad/s) at ``scales``, and its zero. The
    biases come from the same frames, so their errors move together and the line's slope is far
    better known than any one bias: the zero's standard error is the mean bias error over the slope."""
    s, b, e = (np.asarray(x, float) for x in (scales, means, sems))
    if len(s) < 2 or np.ptp(s) == 0.0:
        raise ValueError("the zero crossing needs biases at two scales at least")
    slope, intercept = np.polyfit(s, b, 1)
    scale = -intercept / slope if slope != 0.0 else float("nan")
    sigma = float(np.mean(e) / abs(slope)) if slope != 0.0 else float("inf")
    return ScaleFit(float(scale), sigma, float(slope), float(intercept), [(float(x), float(y), float(z)) for x, y, z in zip(s, b, e)])


def yaw_rate_bias(ds, motions) -> tuple[float, float]:
    """VO's mean yaw-rate error against the reference's pose increments and its standard error (rad/s)."""
    from stereovo.diagnostics import motion_error_statistics, motion_rates, pose_increment_rates

    ref = pose_increment_rates(ds.reference.T_enu_cam0, ds.reference_timestamps)
    st = motion_error_statistics(motion_rates(motions)[0], ref)["yaw_rate"]
    return float(st["mean"]), float(st["sem"])


def calibrate(ds, config: Config, scales=SCALES, progress: bool = True) -> ScaleFit:
    """VO over ``ds`` at each of ``scales``, the rest of ``config`` as given, and the zero crossing of
    its yaw-rate bias against ``ds``'s reference (:func:`zero_crossing`)."""
    from stereovo.pipeline import run_vo

    if ds.reference is None:
        raise StereoVOError(f"{ds.root}: no reference (poses file or OXTS record) to calibrate the right image's scale against")
    means, sems = [], []
    for s in scales:
        cfg = copy.deepcopy(config)
        cfg.motion.right_column_scale = float(s)
        cfg.check(f"right_column_scale {s}")
        motions, _ = run_vo(ds, cfg, progress=progress, desc=f"VO at scale {s:+.1e}")
        m, e = yaw_rate_bias(ds, motions)
        means.append(m)
        sems.append(e)
    return zero_crossing(scales, means, sems)
