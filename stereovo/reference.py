"""Reference trajectories: the camera-0 poses against which estimates are judged.

For KITTI raw drives (and simulated drives, which are written in the same layout) the reference is
built from the OXTS packets through ECEF, as the paper's evaluation needs: lat/lon/alt/roll/pitch/yaw
-> ECEF pose of the IMU -> camera 0 through the calibration chain R_rect_00 * T_cam0_velo * T_velo_imu.
Not pykitti's ``load_oxts_packets_and_poses``, which uses a Mercator projection.

A second reference from the same record, :meth:`Reference.from_oxts_rates`, dead-reckons the record's
own velocities and gyros instead of taking its positions and heading, and :func:`oxts_consistency`
says how far the two disagree: on a short extract without an RTK fix the recorded positions can
wander by metres while the velocities stay smooth (``results/kitti/reference_error.md``).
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

#: The sign that turns a KITTI OXTS record's ``vl`` field into the LEFTWARD velocity its dataformat.txt
#: names: KITTI's records carry vl positive to the right. Measured on every record in the shared KITTI
#: folder (two raw extracts, seven whole drives; ``python -m bench.oxts_lateral``,
#: results/kitti/oxts_lateral.md): vl is the negative of the leftward velocity the same packet's
#: (ve, vn) and yaw give (correlation -0.90 to -0.99, sample by sample), while ``al``, the leftward
#: acceleration, agrees with vf * wu (slope 1.00: the frame's y axis is left); and our VO's lateral
#: velocity of camera 0, which owes OXTS nothing, matches the record's rates better with vl negated.
#: :func:`oxts_leftward_velocity` is the one reader of the field; the testbench writes it the same way
#: (sim/truth.py), so that its files read as KITTI's do.
OXTS_VL_SIGN = -1.0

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


def _field(packets: np.ndarray, name: str) -> np.ndarray:
    return packets[:, OXTS_FIELDS.index(name)]


def leftward_velocity_from_heading(packets: np.ndarray) -> np.ndarray:
    """(N,) the leftward velocity a packet's own ENU velocity (ve, vn) and heading give, in the level
    frame turned by yaw (yaw 0 = east, counter-clockwise): -sin(yaw) ve + cos(yaw) vn. What ``vl``
    should say if it meant what dataformat.txt says (:data:`OXTS_VL_SIGN` is measured against it)."""
    p = np.atleast_2d(packets)
    yaw = _field(p, "yaw")
    return -np.sin(yaw) * _field(p, "ve") + np.cos(yaw) * _field(p, "vn")


def velocity_heading_offset(packets: np.ndarray, max_lateral_acceleration: float = 1.0, min_speed: float = 2.0,
                            min_epochs: int = 20) -> tuple[float, float, int] | None:  # fmt: skip
    """(beta rad, x m, epochs): how far an OXTS record's velocity points from its own heading, and where
    its unit sits from the car's point of zero lateral velocity, from the gentle epochs (above
    ``min_speed``, lateral acceleration |vf wu| below ``max_lateral_acceleration``)::

        v_left / vf = x * wu / vf + beta        (least squares; v_left: :func:`oxts_leftward_velocity`)

    A car does not crab (its rear axle's lateral velocity is ~0 at these accelerations), so beta is the
    record's heading error over those packets, and x the unit's distance ahead of the rear axle. Over
    the shared whole drives beta is within 0.08 degrees of zero on six of seven (0.51 on
    2011_09_30_drive_0028) and x is -0.1 to -0.4 m (``results/kitti/oxts_lateral.md``). None with fewer
    than ``min_epochs`` gentle epochs."""
    p = np.atleast_2d(packets)
    vf, wu = _field(p, "vf"), _field(p, "wu")
    keep = (vf > min_speed) & (np.abs(vf * wu) < max_lateral_acceleration)
    if keep.sum() < min_epochs:
        return None
    A = np.stack([wu[keep] / vf[keep], np.ones(int(keep.sum()))], axis=1)
    x, beta = np.linalg.lstsq(A, oxts_leftward_velocity(p)[keep] / vf[keep], rcond=None)[0]
    return float(beta), float(x), int(keep.sum())


def oxts_leftward_velocity(packets: np.ndarray) -> np.ndarray:
    """(N,) the leftward velocity (m/s, parallel to the ground) of KITTI OXTS packets: the ``vl``
    field with the sign KITTI's records actually carry (:data:`OXTS_VL_SIGN`)."""
    return OXTS_VL_SIGN * _field(np.atleast_2d(packets), "vl")


#: s: the OXTS record's rates (velocities, gyros) lag its poses and the camera by this much. The
#: images' yaw rate matches the gyro best 50-70 ms later on all three shared drives (two dates; the
#: RMS of the difference falls from 3.7 / 6.5 / 9.2 to 1.8 / 2.4 / 3.0 mrad/s on 0039 / 0005 /
#: sequence 00, libviso2's and the recorded heading's alike): each packet's rates are about the
#: 100 ms before it (``results/kitti/reference_error.md``).
OXTS_RATE_DELAY = 0.055


def interval_rates(rate: np.ndarray, t: np.ndarray, delay: float = OXTS_RATE_DELAY) -> np.ndarray:
    """The mean of samples ``rate`` (N, ...) over each interval k -> k+1 of the times ``t`` (N,):
    linearly interpolated at the interval's midpoint plus ``delay`` (held at the ends). (N - 1, ...)"""
    t = np.asarray(t, dtype=float)
    at = np.clip(0.5 * (t[1:] + t[:-1]) + delay, t[0], t[-1])
    flat = rate.reshape(len(t), -1)
    out = np.stack([np.interp(at, t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((len(t) - 1,) + rate.shape[1:])


def _integrate(rate: np.ndarray, t: np.ndarray, delay: float) -> np.ndarray:
    """Running integral of an OXTS rate (N, ...) over the times t (N,) (:func:`interval_rates`), 0 at t[0]."""
    dt = np.diff(np.asarray(t, dtype=float)).reshape(-1, *([1] * (rate.ndim - 1)))
    steps = interval_rates(rate, t, delay) * dt
    return np.concatenate([np.zeros((1,) + rate.shape[1:]), np.cumsum(steps, axis=0)])


def dead_reckoned_heading(packets: np.ndarray, t: np.ndarray, delay: float = OXTS_RATE_DELAY) -> np.ndarray:
    """Heading (N,) from the record's gyros, aligned to the record's heading as a whole.

    The ZYX Euler rate of heading from the body rates, psi_dot = (wy sin(roll) + wz cos(roll)) /
    cos(pitch), integrated ``delay`` late (:data:`OXTS_RATE_DELAY`); then shifted by the one constant
    that fits the recorded heading best in least squares (the mean difference), so that no single
    packet's heading anchors it and the record's wander about its gyros (4 mrad RMS on raw 0005)
    averages out.
    """
    roll, pitch = _field(packets, "roll"), _field(packets, "pitch")
    psi_dot = (_field(packets, "wy") * np.sin(roll) + _field(packets, "wz") * np.cos(roll)) / np.cos(pitch)
    psi = _integrate(psi_dot, t, delay)
    return psi + np.mean(np.unwrap(_field(packets, "yaw")) - psi)


def dead_reckoned_T_enu_imu(packets: np.ndarray, t: np.ndarray, delay: float = OXTS_RATE_DELAY) -> np.ndarray:
    """(N, 4, 4) IMU poses in the ENU frame at packet 0's position, from the record's rates alone.

    Position: the integral of the record's (ve, vn, vu) (GNSS Doppler blended with the inertial
    solution; the RT3003 quotes 0.05 km/h RMS), taken ``delay`` late (:data:`OXTS_RATE_DELAY` for a
    KITTI record, 0 for the testbench's, whose rates are those of the packet's instant). Heading:
    :func:`dead_reckoned_heading`. Roll and pitch: the record's own (levelled by gravity; 0.03 deg quoted). Over the 10-20 s of an
    extract the gyro's bias (2 deg/h quoted) moves the heading by 0.01-0.02 mrad, the velocity's
    noise the position by centimetres; the ENU frames of packet 0 and packet N differ by the arc
    between them over the earth's radius (30 urad per 200 m), far below both.
    """
    packets = np.atleast_2d(packets)
    p = _integrate(np.stack([_field(packets, "ve"), _field(packets, "vn"), _field(packets, "vu")], axis=1), t, delay)
    angles = np.stack([dead_reckoned_heading(packets, t, delay), _field(packets, "pitch"), _field(packets, "roll")], axis=1)
    R = Rotation.from_euler("ZYX", angles).as_matrix()
    out = np.tile(np.eye(4), (len(packets), 1, 1))
    out[:, :3, :3], out[:, :3, 3] = R, p
    return out


def oxts_consistency(packets: np.ndarray, t: np.ndarray, delay: float = OXTS_RATE_DELAY) -> dict[str, float]:
    """How far an OXTS record's positions and heading are from its own rates, dead-reckoned.

    Horizontal path length from the positions and from the velocities (m), the horizontal gap
    between the recorded and the dead-reckoned positions at the end and at its largest (m), and the
    recorded heading minus :func:`dead_reckoned_heading` at the first packet (the start heading a
    VO's trajectory inherits from the reference) and as an RMS (mrad).
    """
    packets = np.atleast_2d(packets)
    T_enu0 = inv_T(T_ecef_enu(packets[0, :3]))
    p_rec = (T_enu0 @ oxts_to_T_ecef_imu(packets))[:, :2, 3]
    p_dr = dead_reckoned_T_enu_imu(packets, t, delay)[:, :2, 3]
    gap = np.linalg.norm(p_rec - p_dr, axis=1)
    d_psi = np.unwrap(_field(packets, "yaw")) - dead_reckoned_heading(packets, t, delay)
    return {
        "path_from_positions_m": float(np.linalg.norm(np.diff(p_rec, axis=0), axis=1).sum()),
        "path_from_velocities_m": float(np.linalg.norm(np.diff(p_dr, axis=0), axis=1).sum()),
        "gap_final_m": float(gap[-1]),
        "gap_max_m": float(gap.max()),
        "heading_first_mrad": 1e3 * float(d_psi[0]),
        "heading_rms_mrad": 1e3 * float(np.sqrt(np.mean(d_psi**2))),
    }


def constant_velocity_prefix(T: np.ndarray, t: np.ndarray, tol_speed: float = 0.01, tol_rate: float = 1e-3) -> int:
    """How many leading increments of poses T (N, 4, 4) at times t (N,) keep the first one's speed
    (m/s) and angular velocity (rad/s, the increment's rotation over its interval) within the
    tolerances: a start extrapolated at constant velocity, not measured.

    KITTI odometry sequence 00's ground truth holds 8.29 m/s and one turn rate over its first 13
    increments, where the drive's OXTS velocities (and any VO) show the car accelerating from
    7.0 m/s; a measured reference jitters by more than the tolerances from one increment to the
    next. Returns 1 where the second increment already differs, 0 for fewer than two poses.
    """
    T, t = np.asarray(T, dtype=float), np.asarray(t, dtype=float)
    if len(T) < 2:
        return 0
    dt = np.diff(t)
    Rt_prev = np.swapaxes(T[:-1, :3, :3], 1, 2)
    inc_R = Rt_prev @ T[1:, :3, :3]  # each increment in its previous pose's frame
    speed = np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=1) / dt
    rate = Rotation.from_matrix(inc_R).as_rotvec() / dt[:, None]
    same = (np.abs(speed - speed[0]) <= tol_speed) & (np.linalg.norm(rate - rate[0], axis=1) <= tol_rate)
    return int(np.argmin(same)) if not same.all() else len(same)


#: increments alike at a reference's start before it counts as extrapolated (two in a row happen by chance)
MIN_EXTRAPOLATED = 3


def first_measured_frame(T: np.ndarray, t: np.ndarray) -> int:
    """The first frame after a start extrapolated at constant velocity (:func:`constant_velocity_prefix`,
    at least ``MIN_EXTRAPOLATED`` increments alike), or 0 where the reference starts measured."""
    n = constant_velocity_prefix(T, t)
    return n if n >= MIN_EXTRAPOLATED else 0


def extrapolated_start_note(T: np.ndarray, t: np.ndarray) -> str | None:
    """A line for the report where a reference starts extrapolated (:func:`first_measured_frame`), else None."""
    n = first_measured_frame(T, t)
    if not n:
        return None
    return (f"the reference's first {n} increments keep one speed and turn rate: extrapolated, not measured; "
            f"its error there is in every score (--first {n} scores from the first measured frame)")


@dataclass
class Reference:
    """Camera-0 poses in a local ENU frame whose origin is camera 0 at the first epoch.

    ``T_enu_cam0[k]`` maps camera-0 coordinates at epoch k into that ENU frame; ``lla0`` is the
    frame's geodetic origin, so the ECEF poses follow (``T_ecef_cam0``). ``sample_times`` (s, on the
    origin of the drive's recorded frame stamps) says when each pose was sampled where that is not
    the frame's own instant: a KITTI raw drive's OXTS packets, the nearest of a 100 Hz record to
    each image's stamp (2.9 ms apart RMS, 8 ms at most on raw 0005), so its pose increments are
    rates over these intervals (:attr:`stereovo.datasets.base.StereoDataset.reference_timestamps`).
    """

    T_enu_cam0: np.ndarray
    lla0: np.ndarray
    source: str = ""
    lateral_velocity: np.ndarray | None = None  # vehicle lateral velocity per frame, where known
    sample_times: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.T_enu_cam0)

    def turned(self, angle: float, source: str | None = None) -> Reference:
        """The same reference with every camera attitude turned by ``angle`` (rad, counter-clockwise
        seen from above) about the local vertical, positions kept: a heading error taken out."""
        c, s = np.cos(angle), np.sin(angle)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T = self.T_enu_cam0.copy()
        T[:, :3, :3] = Rz @ T[:, :3, :3]
        return Reference(T, self.lla0.copy(), self.source if source is None else source, self.lateral_velocity,
                         self.sample_times)

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        return T_ecef_enu(self.lla0) @ self.T_enu_cam0

    @classmethod
    def from_T_ecef_cam0(cls, T_ecef_cam0: np.ndarray, source: str = "", **kw) -> Reference:
        lla0 = ecef_to_lla(T_ecef_cam0[0, :3, 3])
        return cls(inv_T(T_ecef_enu(lla0)) @ T_ecef_cam0, lla0, source, **kw)

    @classmethod
    def from_oxts(cls, packets: np.ndarray, T_cam0_imu: np.ndarray, source: str = "oxts",
                  sample_times: np.ndarray | None = None) -> Reference:  # fmt: skip
        """The paper's reference: OXTS -> ECEF IMU pose -> camera 0 (T_cam0_imu maps IMU to cam-0 coords);
        ``sample_times``: the packets' own instants, where the record has them."""
        T_ecef_cam0 = oxts_to_T_ecef_imu(packets) @ inv_T(T_cam0_imu)
        return cls.from_T_ecef_cam0(T_ecef_cam0, source, lateral_velocity=oxts_leftward_velocity(packets),
                                    sample_times=sample_times)  # fmt: skip

    @classmethod
    def from_oxts_rates(cls, packets: np.ndarray, timestamps: np.ndarray, T_cam0_imu: np.ndarray,
                        source: str = "oxts rates", delay: float = OXTS_RATE_DELAY) -> Reference:  # fmt: skip
        """Camera 0 along the record's rates dead-reckoned (:func:`dead_reckoned_T_enu_imu`), not its
        positions: the reference to judge short extracts by where the positions wander. Its poses are
        at ``timestamps``, the instants it was integrated over (its ``sample_times``)."""
        packets = np.atleast_2d(packets)
        T_ecef_imu = T_ecef_enu(packets[0, :3]) @ dead_reckoned_T_enu_imu(packets, timestamps, delay)
        return cls.from_T_ecef_cam0(T_ecef_imu @ inv_T(T_cam0_imu), source,
                                    lateral_velocity=oxts_leftward_velocity(packets),
                                    sample_times=np.asarray(timestamps, dtype=float))  # fmt: skip

    @classmethod
    def from_camera_poses(cls, T_cam00_cam0: np.ndarray, lla0: np.ndarray = DEFAULT_LLA0, source: str = "") -> Reference:
        """From KITTI odometry poses (in the frame of the first camera-0 pose), placed at ``lla0``."""
        T_enu_cam00 = make_T(R_ENU_CAM_ODOMETRY, np.zeros(3))
        return cls(T_enu_cam00 @ T_cam00_cam0, np.asarray(lla0, dtype=float), source)
