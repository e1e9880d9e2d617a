"""The data contracts that flow one way through the package (see the README's architecture)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Order of the six unknowns of eq. 3 and of the rows/columns of ``Motion.R_pnp``.
PNP_PARAM_ORDER: tuple[str, ...] = ("alpha", "beta", "gamma", "tx", "ty", "tz")


class MotionStatus(str, enum.Enum):
    """Outcome of one epoch of motion estimation."""

    OK = "ok"
    FIRST = "first"  # the first frame: nothing to estimate yet
    FEW_FEATURES = "few_features"  # too few stereo tracks to estimate a motion
    RANSAC_FAILED = "ransac_failed"  # no hypothesis with enough inliers, or the fit diverged
    BAD_FRAME = "bad_frame"  # the image could not be read or carries no texture


@dataclass
class StereoFrame:
    """One rectified stereo pair. ``left``/``right`` are 8-bit grey images (H, W)."""

    index: int
    t: float
    left: np.ndarray
    right: np.ndarray
    left_path: Path | None = None
    right_path: Path | None = None


@dataclass
class Motion:
    """Motion between the previous and the current camera-0 frames (eq. 1).

    ``C_c = R_p_c @ C_p + T`` with ``R_p_c = Rx(alpha) @ Ry(beta) @ Rz(gamma)``. ``R_pnp`` is the 6x6
    covariance of eq. 4 in the order ``PNP_PARAM_ORDER`` = (alpha, beta, gamma, tx, ty, tz).
    For any status other than OK the motion is identity and ``R_pnp`` is None.
    """

    index: int
    t: float
    dt: float
    angles: np.ndarray = field(default_factory=lambda: np.zeros(3))
    T: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R_pnp: np.ndarray | None = None
    inliers: int = 0
    tracks: int = 0
    residual_rms: float = float("nan")
    status: MotionStatus = MotionStatus.OK
    message: str = ""
    disparity_offset: float = 0.0  # px, the stereo disparity offset this epoch's points were triangulated with

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.OK

    @property
    def R_p_c(self) -> np.ndarray:
        from stereovo.geometry import euler_rotation

        return euler_rotation(self.angles)

    @property
    def T_c_p(self) -> np.ndarray:
        """4x4 transform taking previous-frame coordinates to current-frame coordinates."""
        M = np.eye(4)
        M[:3, :3] = self.R_p_c
        M[:3, 3] = self.T
        return M
