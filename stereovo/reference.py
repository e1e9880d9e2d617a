"""Reference trajectories: the camera-0 poses against which estimates are judged.

For KITTI raw drives (and simulated drives, which are written in the same layout) the reference is
built from the OXTS packets through ECEF, as the paper's evaluation needs: lat/lon/alt/roll/pitch/yaw
-> ECEF pose of the IMU -> camera 0 through the calibration chain R_rect_00 * T_cam0_velo * T_velo_imu.
Not pykitti's ``load_oxts_packets_and_poses``, which uses a Mercator projection.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stereovo.errors import DatasetError
from stereovo.geodesy import R_ecef_enu, T_ecef_enu, ecef_to_lla, lla_to_ecef
from stereovo.geometry import inv_T, make_T

#: The 30 fields of a KITTI OXTS packet, in file order (KITTI raw devkit, dataformat.txt).
OXTS_FIELDS: tuple[str, ...] = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)  # fmt: skip

#: Rotation from the KITTI odometry camera frame (x right, y down, z forward) to a local ENU frame
#: in which the car starts heading north: east = x, north = z, up = -y.
R_ENU_CAM_ODOMETRY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

#: Georeference used where a drive has none (KITTI odometry): the KITTI campus in Karlsruhe.
DEFAULT_LLA0 = np.array([49.011, 8.4236, 115.0])


def oxts_packet_files(oxts_dir: Path) -> list[Path]:
    """The packet files ``oxts/data/*.txt``, in file-name order."""
    return sorted((oxts_dir / "data").glob("*.txt"))


def read_oxts_folder(oxts_dir: Path) -> np.ndarray:
    """All packets of ``oxts/data/*.txt`` as an (N, 30) array, in file-name order."""
    files = oxts_packet_files(oxts_dir)
    if not files:
        raise DatasetError(f"no OXTS packets in {oxts_dir / 'data'}")
    rows = np.empty((len(files), len(OXTS_FIELDS)))
    for i, f in enumerate(files):
        try:
            values = [float(x) for x in f.read_text().split()]
        except (OSError, ValueError) as exc:
            raise DatasetError(f"OXTS packet {f} (frame {i}) does not parse: {exc}") from exc
        if len(values) != len(OXTS_FIELDS):
            raise DatasetError(f"OXTS packet {f} (frame {i}) has {len(values)} fields, expected {len(OXTS_FIELDS)}")
        # the pose fields feed the reference; NaN would pass every later comparison unnoticed
        bad = [name for name, v in zip(OXTS_FIELDS[:6], values[:6]) if not np.isfinite(v)]
        if bad:
            raise DatasetError(f"OXTS packet {f} (frame {i}): {', '.join(bad)} not a finite number")
        rows[i] = values
    return rows


def oxts_to_T_ecef_imu(packets: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses of the IMU (x forward, y left, z up) in ECEF from OXTS packets."""
    packets = np.atleast_2d(packets)
    lat, lon, alt, roll, pitch, yaw = (packets[:, i] for i in range(6))
    # IMU attitude in local ENU: R = Rz(yaw) Ry(pitch) Rx(roll) (KITTI raw paper, devkit).
    R_enu_imu = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_matrix()
    p = lla_to_ecef(lat, lon, alt)
    out = np.empty((len(packets), 4, 4))
    for i in range(len(packets)):
        out[i] = make_T(R_ecef_enu(lat[i], lon[i]) @ R_enu_imu[i], p[i])
    return out


@dataclass
class Reference:
    """Camera-0 poses in a local ENU frame whose origin is camera 0 at the first epoch.

    ``T_enu_cam0[k]`` maps camera-0 coordinates at epoch k into that ENU frame; ``lla0`` is the
    frame's geodetic origin, so the ECEF poses follow (``T_ecef_cam0``).
    """

    T_enu_cam0: np.ndarray
    lla0: np.ndarray
    source: str = ""
    lateral_velocity: np.ndarray | None = None  # vehicle lateral velocity per frame, where known

    def __len__(self) -> int:
        return len(self.T_enu_cam0)

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        return T_ecef_enu(self.lla0) @ self.T_enu_cam0

    @classmethod
    def from_T_ecef_cam0(cls, T_ecef_cam0: np.ndarray, source: str = "", **kw) -> Reference:
        lla0 = ecef_to_lla(T_ecef_cam0[0, :3, 3])
        return cls(inv_T(T_ecef_enu(lla0)) @ T_ecef_cam0, lla0, source, **kw)

    @classmethod
    def from_oxts(cls, packets: np.ndarray, T_cam0_imu: np.ndarray, source: str = "oxts") -> Reference:
        """The paper's reference: OXTS -> ECEF IMU pose -> camera 0 (T_cam0_imu maps IMU to cam-0 coords)."""
        T_ecef_cam0 = oxts_to_T_ecef_imu(packets) @ inv_T(T_cam0_imu)
        return cls.from_T_ecef_cam0(T_ecef_cam0, source, lateral_velocity=packets[:, OXTS_FIELDS.index("vl")])

    @classmethod
    def from_camera_poses(cls, T_cam00_cam0: np.ndarray, lla0: np.ndarray = DEFAULT_LLA0, source: str = "") -> Reference:
        """From KITTI odometry poses (in the frame of the first camera-0 pose), placed at ``lla0``."""
        T_enu_cam00 = make_T(R_ENU_CAM_ODOMETRY, np.zeros(3))
        return cls(T_enu_cam00 @ T_cam00_cam0, np.asarray(lla0, dtype=float), source)
