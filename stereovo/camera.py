"""The rectified stereo rig: pinhole projection (eq. 2) and stereo triangulation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stereovo.errors import CalibrationError


@dataclass(frozen=True)
class StereoRig:
    """A rectified stereo pair with identical intrinsics; the right camera sits at +baseline on X.

    Camera frame (the paper's): origin at the left perspective centre, X right, Y down, Z forward.
    """

    fx: float
    fy: float
    u0: float
    v0: float
    baseline: float
    width: int = 0
    height: int = 0

    @classmethod
    def from_projections(
        cls, P0: np.ndarray, P1: np.ndarray, size: tuple[int, int] = (0, 0), source: Path | str = "?"
    ) -> StereoRig:
        """From the rectified 3x4 projections of the left and right cameras (KITTI P0/P1, P_rect_00/01)."""
        P0 = np.asarray(P0, dtype=float).reshape(3, 4)
        P1 = np.asarray(P1, dtype=float).reshape(3, 4)
        if not (np.all(np.isfinite(P0)) and np.all(np.isfinite(P1))):  # NaN passes the checks below
            raise CalibrationError(source, "the rectified projections hold a non-finite number (nan or inf)")
        fx, fy, u0, v0 = P0[0, 0], P0[1, 1], P0[0, 2], P0[1, 2]
        if fx <= 0 or fy <= 0:
            raise CalibrationError(source, f"non-positive focal length fx={fx}, fy={fy}")
        if not np.allclose(P0[:, :3], P1[:, :3], rtol=1e-6, atol=1e-6):
            raise CalibrationError(source, "left and right rectified intrinsics differ: not a rectified pair")
        baseline = -(P1[0, 3] - P0[0, 3]) / P1[0, 0]  # KITTI: b = -P1[0,3] / P1[0,0]
        if not np.isfinite(baseline) or baseline <= 0:
            raise CalibrationError(source, f"baseline {baseline:.4f} m is not positive (right camera not at +X)")
        return cls(float(fx), float(fy), float(u0), float(v0), float(baseline), int(size[0]), int(size[1]))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])

    def project(self, X: np.ndarray, right: bool = False) -> np.ndarray:
        """Eq. 2: pixel (u, v) of points X (N, 3) given in the left camera frame; ``right`` shifts by -b."""
        X = np.asarray(X, dtype=float)
        x = X[..., 0] - (self.baseline if right else 0.0)
        inv_z = 1.0 / X[..., 2]
        return np.stack([self.fx * x * inv_z + self.u0, self.fy * X[..., 1] * inv_z + self.v0], axis=-1)

    def projection_jacobian(self, Xc: np.ndarray) -> np.ndarray:
        """d(uL, vL, uR, vR) / d(X, Y, Z) of eq. 2 for points Xc (..., 3) in the left camera frame: (..., 4, 3).

        The one implementation of the stereo projection's Jacobian: the VO's design matrix H of eq. 3
        (:func:`stereovo.motion.predict`), its triangulation weighting and the synthetic R_pnp use it.
        """
        Xc = np.asarray(Xc, dtype=float)
        x, y, z = Xc[..., 0], Xc[..., 1], Xc[..., 2]
        iz = 1.0 / z
        iz2 = iz * iz
        fx, fy, b = self.fx, self.fy, self.baseline
        dP = np.zeros(z.shape + (4, 3))
        dP[..., 0, 0] = dP[..., 2, 0] = fx * iz
        dP[..., 1, 1] = dP[..., 3, 1] = fy * iz
        dP[..., 0, 2] = -fx * x * iz2
        dP[..., 2, 2] = -fx * (x - b) * iz2
        dP[..., 1, 2] = dP[..., 3, 2] = -fy * y * iz2
        return dP

    def triangulate(self, uv_left: np.ndarray, u_right: np.ndarray) -> np.ndarray:
        """Points (N, 3) in the left camera frame from left pixels and the right column (rectified)."""
        uv_left = np.asarray(uv_left, dtype=float)
        d = uv_left[:, 0] - np.asarray(u_right, dtype=float)  # disparity
        Z = self.fx * self.baseline / d
        X = (uv_left[:, 0] - self.u0) * Z / self.fx
        Y = (uv_left[:, 1] - self.v0) * Z / self.fy
        return np.stack([X, Y, Z], axis=1)
