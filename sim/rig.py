"""The stereo rig: KITTI-like intrinsics, the mount on the vehicle, and the frames the writer needs.

Frames (all right-handed):
- vehicle / IMU frame: origin at the rear-axle midpoint (wheel-centre height), x forward, y left,
  z up; the OXTS packets describe this frame, so ``vl`` is the rear-axle lateral velocity.
- camera frame (computer vision, the paper's and KITTI's): x right, y down, z forward.
- MuJoCo camera frame: looks along -z with +y up, i.e. x_cv = x_mj, y_cv = -y_mj, z_cv = -z_mj.

Pixel coordinates follow OpenCV/KITTI: the centre of the top-left pixel is (0, 0), so a frustum
symmetric about the optical axis has its principal point at ((W - 1) / 2, (H - 1) / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

#: KITTI's rectified focal length (pixels) for the grey cameras (2011_09_26 calibration).
KITTI_FX = 721.5377
#: KITTI's stereo baseline (metres), rounded as the testbench issue states it.
KITTI_BASELINE = 0.54
#: Camera axes expressed in the vehicle frame for a camera looking straight ahead (columns x, y, z).
R_VEH_CAM_NOMINAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: The MuJoCo camera frame expressed in the computer-vision camera frame (and its own inverse).
R_CV_MJ = np.diag([1.0, -1.0, -1.0])
#: Smallest and largest image side (pixels) the renderer is asked for: a scenario's ``size`` and
#: ``simulate --size`` alike (beyond 8192 MuJoCo's off-screen framebuffer fails or memory runs out).
MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 16, 8192


@dataclass(frozen=True)
class RigSpec:
    """Intrinsics and mount of the stereo pair (identical intrinsics: rectified by construction)."""

    width: int = 1384
    height: int = 1032
    fx: float = KITTI_FX
    baseline: float = KITTI_BASELINE
    #: rear-axle midpoint -> camera 0 perspective centre, in the vehicle frame (x fwd, y left, z up):
    #: 1.30 m ahead of the rear axle, 0.27 m left of the centre line (the pair straddles it), and
    #: 1.345 m above the wheel centres, which puts camera 0 about 1.65 m above the road.
    lever_arm: tuple[float, float, float] = (1.30, 0.27, 1.345)
    #: camera mount error relative to "looking straight ahead", as roll, pitch, yaw about the
    #: vehicle's x, y, z axes (degrees); yaw > 0 turns the camera to the left.
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: (u0, v0) of a rectified geometry whose principal point is off the image centre (KITTI's
    #: 1242x375 pair: (609.5593, 172.854)); None: the centre, ((W - 1) / 2, (H - 1) / 2)
    principal_point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not (MIN_IMAGE_SIDE <= self.width <= MAX_IMAGE_SIDE and MIN_IMAGE_SIDE <= self.height <= MAX_IMAGE_SIDE):
            raise ValueError(f"image size {self.width}x{self.height}: each side must be {MIN_IMAGE_SIDE} to {MAX_IMAGE_SIDE} pixels")
        if self.principal_point is not None and not (
            0 <= self.principal_point[0] <= self.width - 1 and 0 <= self.principal_point[1] <= self.height - 1
        ):
            raise ValueError(f"principal point {self.principal_point} lies outside the {self.width}x{self.height} image")
        if self.fx <= 0 or self.baseline <= 0:
            raise ValueError(f"focal length {self.fx} and baseline {self.baseline} must be positive")

    @property
    def fy(self) -> float:
        return self.fx  # square pixels

    @property
    def u0(self) -> float:
        return (self.width - 1) / 2.0 if self.principal_point is None else float(self.principal_point[0])

    @property
    def v0(self) -> float:
        return (self.height - 1) / 2.0 if self.principal_point is None else float(self.principal_point[1])

    @property
    def principal_offset_px(self) -> tuple[float, float]:
        """MuJoCo's ``principalpixel`` for this principal point: the image centre minus (u0, v0) in
        both axes (measured: an offset (20, 10) puts the optical axis at ((W-1)/2 - 20, (H-1)/2 - 10)
        in the read-back image, rows top-down; the depth-buffer test pins it)."""
        return ((self.width - 1) / 2.0 - self.u0, (self.height - 1) / 2.0 - self.v0)

    @property
    def half_hfov(self) -> float:
        """Largest horizontal angle from the optical axis to an image edge (radians)."""
        return math.atan(max(self.u0 + 0.5, self.width - 0.5 - self.u0) / self.fx)

    @property
    def fovy_deg(self) -> float:
        """MuJoCo's vertical field of view giving focal length ``fy`` for ``height`` pixels."""
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])

    @property
    def P_rect_00(self) -> np.ndarray:
        return np.c_[self.K, np.zeros(3)]

    @property
    def P_rect_01(self) -> np.ndarray:
        P = self.P_rect_00.copy()
        P[0, 3] = -self.fx * self.baseline  # KITTI: P1[0,3] = -fx * b
        return P

    @property
    def R_veh_mount(self) -> np.ndarray:
        """Mount rotation (vehicle frame): Rz(yaw) Ry(pitch) Rx(roll) applied to the nominal camera."""
        roll, pitch, yaw = np.radians(self.mount_rpy_deg)
        return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()

    @property
    def R_veh_cam0(self) -> np.ndarray:
        """Camera-0 axes (computer-vision convention) in the vehicle frame, columns x, y, z."""
        return self.R_veh_mount @ R_VEH_CAM_NOMINAL

    @property
    def p_veh_cam0(self) -> np.ndarray:
        return np.asarray(self.lever_arm, dtype=float)

    @property
    def p_veh_cam1(self) -> np.ndarray:
        """Camera 1 sits ``baseline`` along camera 0's x axis (to the right)."""
        return self.p_veh_cam0 + self.R_veh_cam0[:, 0] * self.baseline

    @property
    def T_veh_cam0(self) -> np.ndarray:
        """4x4 pose of camera 0 in the vehicle frame (maps camera-0 coordinates to vehicle coordinates)."""
        T = np.eye(4)
        T[:3, :3] = self.R_veh_cam0
        T[:3, 3] = self.p_veh_cam0
        return T

    @property
    def T_cam0_imu(self) -> np.ndarray:
        """Maps IMU (= vehicle) coordinates into camera-0 coordinates: what KITTI's calibration chain holds."""
        R, p = self.R_veh_cam0, self.p_veh_cam0
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ p
        return T

    def mujoco_quat(self) -> np.ndarray:
        """Orientation (w, x, y, z) of both MuJoCo cameras in the vehicle frame."""
        R = self.R_veh_cam0 @ R_CV_MJ
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        return np.array([w, x, y, z])
