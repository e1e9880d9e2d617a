"""Exact ground truth of one frame, read from the simulation, and its OXTS packet.

The MuJoCo world is a local east-north-up tangent plane at the georeference (x east, y north,
z up). An OXTS packet describes the IMU frame (here the rear-axle midpoint, x forward, y left,
z up) as KITTI does: position as WGS84 lat/lon/alt, attitude as yaw/pitch/roll relative to the
local ENU frame *at the packet's own position* (R = Rz(yaw) Ry(pitch) Rx(roll)), velocities,
specific forces and angular rates. The ENU frames at two points 5 km apart differ by about 0.045
degrees, so the attitude is re-expressed at each packet's latitude and longitude (with pymap3d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

from sim.vehicle import VehicleModel

#: navstat, numsats, posmode, velmode, orimode as KITTI's RT3003 reports a good RTK solution
OXTS_STATUS = (4, 12, 5, 5, 6)


@dataclass
class Truth:
    """The vehicle (IMU) frame at one instant, in the world (local ENU at the georeference)."""

    t: float
    p: np.ndarray  # (3,) rear-axle midpoint
    R: np.ndarray  # (3, 3) vehicle axes in the world
    v_body: np.ndarray  # (3,) velocity of the rear-axle midpoint in the vehicle frame
    w_body: np.ndarray  # (3,) angular rate in the vehicle frame
    f_body: np.ndarray  # (3,) specific force (accelerometer) in the vehicle frame
    steer: tuple[float, float]  # road-wheel angles (left, right)

    @property
    def v_world(self) -> np.ndarray:
        return self.R @ self.v_body

    def T_world_veh(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.p
        return T


def read_truth(vm: VehicleModel) -> Truth:
    """The car's state after ``mj_forward`` (positions, sensors)."""
    d = vm.data
    sd = d.sensordata
    return Truth(
        t=float(d.time),
        p=d.site_xpos[vm.imu_site].copy(),
        R=d.site_xmat[vm.imu_site].reshape(3, 3).copy(),
        v_body=sd[vm.sensor["imu_vel"]].copy(),
        w_body=sd[vm.sensor["imu_gyro"]].copy(),
        f_body=sd[vm.sensor["imu_acc"]].copy(),
        steer=(float(d.qpos[vm.steer_qpos[0]]), float(d.qpos[vm.steer_qpos[1]])),
    )


def _R_ecef_enu(lat: float, lon: float) -> np.ndarray:
    """Columns: the local east, north, up unit vectors in ECEF, as pymap3d rotates them."""
    cols = [np.array(pymap3d.enu2uvw(*e, lat, lon)) for e in np.eye(3)]
    return np.stack(cols, axis=1)


#: KITTI's records carry the OXTS ``vl`` field positive to the RIGHT, whatever dataformat.txt says
#: (stereovo.reference.OXTS_VL_SIGN, where it is measured): the testbench writes it as KITTI does, so
#: that a reader of KITTI's files reads ours alike (tests/sim/test_ground_truth.py holds the two equal)
OXTS_VL_SIGN = -1.0


def oxts_packet(tr: Truth, georef: tuple[float, float, float]) -> np.ndarray:
    """The 30 OXTS fields of the KITTI raw devkit for the vehicle frame ``tr``."""
    lat0, lon0, alt0 = georef
    lat, lon, alt = pymap3d.enu2geodetic(tr.p[0], tr.p[1], tr.p[2], lat0, lon0, alt0)
    # world (ENU at the georeference) -> ECEF -> ENU at the packet's own position
    R_enu_world = _R_ecef_enu(lat, lon).T @ _R_ecef_enu(lat0, lon0)
    R_enu_imu = R_enu_world @ tr.R
    yaw, pitch, roll = Rotation.from_matrix(R_enu_imu).as_euler("ZYX")
    v_enu = R_enu_world @ tr.v_world
    R_level = Rotation.from_euler("z", yaw).as_matrix()  # heading frame, parallel to the ground
    v_lvl = R_level.T @ v_enu
    f_lvl = R_level.T @ (R_enu_imu @ tr.f_body)
    w_lvl = R_level.T @ (R_enu_imu @ tr.w_body)
    return np.array(
        [lat, lon, alt, roll, pitch, yaw,
         v_enu[1], v_enu[0], v_lvl[0], OXTS_VL_SIGN * v_lvl[1], v_enu[2],
         *tr.f_body, *f_lvl, *tr.w_body, *w_lvl,
         0.0, 0.0, *OXTS_STATUS]  # fmt: skip
    )


def format_packet(packet: np.ndarray) -> str:
    """One line of 30 numbers as KITTI writes them, with enough digits for millimetres and
    thousandths of a degree (lat/lon 14 decimals ~ 1e-9 m; angles 12 decimals)."""
    p = packet
    parts = [f"{p[0]:.14f}", f"{p[1]:.14f}", f"{p[2]:.9f}"]
    parts += [f"{x:.12f}" for x in p[3:6]]
    parts += [f"{x:.9f}" for x in p[6:25]]
    parts += [str(int(x)) for x in p[25:30]]
    return " ".join(parts)


def slip_angle(v_body: np.ndarray) -> float:
    """Rear-axle slip angle (rad): direction of travel relative to the car's heading."""
    return math.atan2(float(v_body[1]), max(abs(float(v_body[0])), 1e-6))
