"""The OXTS -> ECEF -> camera-0 chain of the reference, checked against pymap3d and by hand.

The independent constructions here build rotations from their elementary matrices and move vectors
with pymap3d (enu2uvw, enu2ecef, geodetic2ecef), never through stereovo.geodesy's own matrices.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereovo import geodesy
from stereovo.datasets import KittiRaw
from stereovo.geodesy import R_ecef_enu, ecef_to_lla, lla_to_ecef
from stereovo.reference import (OXTS_FIELDS, Reference, leftward_velocity_from_heading, oxts_leftward_velocity, oxts_to_T_ecef_imu,
                                read_oxts_folder)

WGS84_A = 6378137.0
WGS84_B = 6356752.314245

lats = st.floats(-89.9, 89.9)
lons = st.floats(-180.0, 180.0)
alts = st.floats(-500.0, 9000.0)


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def enu_vector_to_ecef(v_enu, lat, lon) -> np.ndarray:
    return np.array(pymap3d.enu2uvw(*v_enu, lat, lon))


def packet(lat, lon, alt, roll, pitch, yaw, vl=0.0) -> np.ndarray:
    p = np.zeros(len(OXTS_FIELDS))
    p[:6] = lat, lon, alt, roll, pitch, yaw
    p[OXTS_FIELDS.index("vl")] = vl
    return p


# KITTI's cam0 <- IMU: camera x = -IMU y (right), camera y = -IMU z (down), camera z = IMU x (forward),
# here with a small mount yaw, and the camera 1.08 m ahead, 0.31 m right and 0.73 m above the IMU.
R_CAM_IMU = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]) @ Rz(0.01)
C_IMU = np.array([1.08, -0.31, 0.73])  # camera centre in IMU coordinates
T_CAM0_IMU = np.eye(4)
T_CAM0_IMU[:3, :3] = R_CAM_IMU
T_CAM0_IMU[:3, 3] = -R_CAM_IMU @ C_IMU


# --- geodesy -------------------------------------------------------------------------------------------


def assert_round_trip(to_ecef, lat, lon, alt):
    back = ecef_to_lla(to_ecef(lat, lon, alt))
    assert back[0] == pytest.approx(lat, abs=1e-9)
    assert (back[1] - lon + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
    assert back[2] == pytest.approx(alt, abs=1e-5)


@settings(max_examples=50, deadline=None)
@given(lat=lats, lon=lons, alt=alts)
def test_lla_ecef_round_trip(lat, lon, alt):
    assert_round_trip(lla_to_ecef, lat, lon, alt)


def test_mutation_swapped_lat_lon_fails_the_round_trip():
    with pytest.raises(AssertionError):
        assert_round_trip(lambda la, lo, al: lla_to_ecef(lo, la, al), 49.0, 8.4, 115.0)


def test_lla_to_ecef_on_the_axes():
    assert lla_to_ecef(0.0, 0.0, 0.0) == pytest.approx([WGS84_A, 0.0, 0.0], abs=1e-6)
    assert lla_to_ecef(0.0, 90.0, 10.0) == pytest.approx([0.0, WGS84_A + 10.0, 0.0], abs=1e-6)
    assert lla_to_ecef(90.0, 0.0, 0.0) == pytest.approx([0.0, 0.0, WGS84_B], abs=1e-5)


def assert_matches_enu2uvw(R_fn, lat, lon):
    R = R_fn(lat, lon)
    for k, unit in enumerate(np.eye(3)):
        assert R[:, k] == pytest.approx(enu_vector_to_ecef(unit, lat, lon), abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(lat=lats, lon=lons)
def test_R_ecef_enu_agrees_with_pymap3d(lat, lon):
    assert_matches_enu2uvw(R_ecef_enu, lat, lon)
    R = R_ecef_enu(lat, lon)
    assert R.T @ R == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_mutation_transposed_R_ecef_enu_fails():
    with pytest.raises(AssertionError):
        assert_matches_enu2uvw(lambda la, lo: R_ecef_enu(la, lo).T, 49.0, 8.4)


def test_T_ecef_enu_places_the_origin():
    lla0 = np.array([49.01, 8.42, 113.0])
    T = geodesy.T_ecef_enu(lla0)
    assert T[:3, 3] == pytest.approx(np.array(pymap3d.geodetic2ecef(*lla0)), abs=1e-6)
    # a point 100 m east, 50 m north, 2 m up of the origin
    p = T @ np.array([100.0, 50.0, 2.0, 1.0])
    assert p[:3] == pytest.approx(np.array(pymap3d.enu2ecef(100.0, 50.0, 2.0, *lla0)), abs=1e-6)


# --- OXTS packet -> ECEF IMU pose -> camera 0 ------------------------------------------------------------


@pytest.mark.parametrize(
    "lat, lon, alt, roll, pitch, yaw",
    [(49.011, 8.4236, 115.0, 0.02, -0.03, 1.2), (-33.9, 151.2, 20.0, -0.1, 0.05, -2.9), (64.1, -21.9, 5.0, 0.0, 0.0, 0.0)],
)
def test_oxts_packet_to_T_ecef_imu_matches_an_independent_construction(lat, lon, alt, roll, pitch, yaw):
    T = oxts_to_T_ecef_imu(packet(lat, lon, alt, roll, pitch, yaw))[0]
    R_enu_imu = Rz(yaw) @ Ry(pitch) @ Rx(roll)  # KITTI raw devkit convention
    assert T[:3, 3] == pytest.approx(np.array(pymap3d.geodetic2ecef(lat, lon, alt)), abs=1e-6)
    for k in range(3):
        assert T[:3, k] == pytest.approx(enu_vector_to_ecef(R_enu_imu[:, k], lat, lon), abs=1e-12)


def test_oxts_angles_follow_kittis_dataformat():
    lat, lon = 49.0, 8.4

    def imu_axes_enu(roll, pitch, yaw):
        R = oxts_to_T_ecef_imu(packet(lat, lon, 100.0, roll, pitch, yaw))[0][:3, :3]
        return R_ecef_enu(lat, lon).T @ R  # columns: IMU x (front), y (left), z (up) in ENU

    assert imu_axes_enu(0, 0, 0)[:, 0] == pytest.approx([1, 0, 0], abs=1e-12)  # yaw 0 = east
    assert imu_axes_enu(0, 0, math.pi / 2)[:, 0] == pytest.approx([0, 1, 0], abs=1e-12)  # counter-clockwise
    assert imu_axes_enu(0, 0.1, 0)[2, 0] < 0  # positive pitch = front down
    assert imu_axes_enu(0.1, 0, 0)[2, 1] > 0  # positive roll = left side up


def test_reference_camera0_pose_matches_an_independent_construction():
    lla = [(49.011, 8.4236, 115.0), (49.0112, 8.4240, 115.4)]
    att = [(0.02, -0.01, 0.7), (0.01, 0.015, 0.75)]
    packets = np.array([packet(*p, *a) for p, a in zip(lla, att)])
    ref = Reference.from_oxts(packets, T_CAM0_IMU)
    T_ecef_cam0 = ref.T_ecef_cam0
    for k, ((lat, lon, alt), (roll, pitch, yaw)) in enumerate(zip(lla, att)):
        R_enu_imu = Rz(yaw) @ Ry(pitch) @ Rx(roll)
        centre = pymap3d.enu2ecef(*(R_enu_imu @ C_IMU), lat, lon, alt)  # lever arm turned into ENU
        assert T_ecef_cam0[k, :3, 3] == pytest.approx(np.array(centre), abs=1e-6)
        R_enu_cam = R_enu_imu @ R_CAM_IMU.T
        for j in range(3):
            assert T_ecef_cam0[k, :3, j] == pytest.approx(enu_vector_to_ecef(R_enu_cam[:, j], lat, lon), abs=1e-9)
    # the local ENU frame sits at camera 0 of the first epoch
    assert ref.T_enu_cam0[0, :3, 3] == pytest.approx(np.zeros(3), abs=1e-6)
    assert ref.lla0 == pytest.approx(ecef_to_lla(T_ecef_cam0[0, :3, 3]), abs=1e-12)
    assert ref.lateral_velocity.tolist() == [0.0, 0.0]


def test_reference_from_T_ecef_cam0_round_trips():
    packets = np.array([packet(49.011, 8.4236, 115.0, 0.0, 0.0, 0.3), packet(49.0111, 8.4237, 115.0, 0.0, 0.0, 0.31)])
    ref = Reference.from_oxts(packets, T_CAM0_IMU)
    again = Reference.from_T_ecef_cam0(ref.T_ecef_cam0)
    # ECEF coordinates are ~6.4e6 m, where float64 resolves 0.93 nm: the ENU -> ECEF -> geodetic ->
    # ENU round trip may lose a few of those steps (1.4 nm with pymap3d 3.2), not more
    assert again.T_enu_cam0 == pytest.approx(ref.T_enu_cam0, abs=8 * np.spacing(6.4e6))


# --- on the real raw extract --------------------------------------------------------------------------


@pytest.mark.kitti
def test_raw_extract_reference_length_and_heading(kitti_raw_drive):
    ds = KittiRaw(kitti_raw_drive)
    p = ds.reference.T_enu_cam0[:, :3, 3]
    length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    assert 68.0 < length < 71.0  # the extract's README: a city drive of about 70 m
    # camera heading (its z axis in ENU, counter-clockwise from east) = OXTS yaw + the mount's yaw
    # in the IMU frame, read off the calibration chain
    z_imu = ds.T_cam0_imu[:3, :3].T[:, 2]  # camera forward axis in IMU coordinates
    mount_yaw = math.atan2(z_imu[1], z_imu[0])
    z_enu = ds.reference.T_enu_cam0[:, :3, 2]
    heading = np.arctan2(z_enu[:, 1], z_enu[:, 0])
    yaw = ds.oxts[:, OXTS_FIELDS.index("yaw")]
    diff = (heading - yaw - mount_yaw + math.pi) % (2 * math.pi) - math.pi
    assert np.degrees(np.abs(diff)).max() < 0.05
    # the camera's y axis points down, and it moves along its z axis
    assert np.all(ds.reference.T_enu_cam0[:, 2, 1] < -0.99)
    step = np.diff(p, axis=0)
    moving = np.linalg.norm(step, axis=1) > 0.2
    fwd = np.einsum("nij,ni->nj", ds.reference.T_enu_cam0[:-1, :3, :3], step)[moving]
    assert np.all(fwd[:, 2] > 0.98 * np.linalg.norm(fwd, axis=1))


@pytest.mark.kitti
def test_raw_extract_poses_are_proper_rotations(kitti_raw_drive):
    # KITTI prints its calibration rotations to 7 digits; the chain must still give rotations
    # (inverses by transpose, quaternions and the KITTI rotation error all assume it)
    R = KittiRaw(kitti_raw_drive).reference.T_enu_cam0[:, :3, :3]
    assert np.einsum("nji,njk->nik", R, R) == pytest.approx(np.broadcast_to(np.eye(3), R.shape), abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(np.ones(len(R)))


@given(st.floats(-math.pi, math.pi), st.floats(-20.0, 20.0), st.floats(-2.0, 2.0))
def test_leftward_velocity_from_heading_is_the_velocity_on_the_heading_frames_left_axis(yaw, forward, left):
    # an independent construction: the level frame's left axis in ENU is Rz(yaw) e_y
    v_enu = Rz(yaw) @ np.array([forward, left, 0.0])
    p = packet(49.0, 8.4, 115.0, 0.0, 0.0, yaw)
    p[OXTS_FIELDS.index("ve")], p[OXTS_FIELDS.index("vn")] = v_enu[0], v_enu[1]
    assert leftward_velocity_from_heading(p)[0] == pytest.approx(left, abs=1e-9)


def test_reference_lateral_velocity_reads_vl_with_kittis_sign():
    p = np.array([packet(49.011, 8.4236, 115.0, 0.0, 0.0, 0.3, vl=0.25), packet(49.0111, 8.4237, 115.0, 0.0, 0.0, 0.3, vl=-0.1)])
    assert Reference.from_oxts(p, T_CAM0_IMU).lateral_velocity.tolist() == pytest.approx([-0.25, 0.1])
    assert oxts_leftward_velocity(p).tolist() == pytest.approx([-0.25, 0.1])


@pytest.mark.parametrize("drive", ["2011_09_26_drive_0039_sync", "2011_09_26_drive_0005_sync"])
def test_kittis_vl_runs_against_its_own_headings_leftward_velocity(kitti, drive):
    """KITTI's records carry vl positive to the right (dataformat.txt: "leftward"): read through
    OXTS_VL_SIGN it agrees with the leftward velocity the same packets' (ve, vn) and yaw give
    (measured 0.99 / 0.97); the mutant, vl read as documented, correlates at -0.99 / -0.97."""
    oxts = kitti / "raw" / "2011_09_26" / drive / "oxts"
    if not oxts.is_dir():
        pytest.skip(f"KITTI raw extract {oxts} not found")
    pk = read_oxts_folder(oxts)
    from_heading = leftward_velocity_from_heading(pk)
    assert np.corrcoef(oxts_leftward_velocity(pk), from_heading)[0, 1] > 0.9
    documented = pk[:, OXTS_FIELDS.index("vl")]  # the mutant: the field as dataformat.txt describes it
    assert np.corrcoef(documented, from_heading)[0, 1] < 0.0
