"""The second reference from an OXTS record (its rates dead-reckoned), the record's self-consistency,
and the detection of a reference extrapolated at constant velocity (stereovo/reference.py)."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from stereovo.datasets import open_dataset
from stereovo.errors import DatasetError
from stereovo.reference import (OXTS_FIELDS, OXTS_RATE_DELAY, OXTS_VL_SIGN, Reference, constant_velocity_prefix,
                                dead_reckoned_T_enu_imu, extrapolated_start_note, first_measured_frame, oxts_consistency,
                                oxts_to_T_ecef_imu, read_oxts_folder, velocity_heading_offset)  # fmt: skip
from stereovo.geodesy import T_ecef_enu
from stereovo.geometry import inv_T

LLA0 = (49.011, 8.4236, 115.0)
F = {name: i for i, name in enumerate(OXTS_FIELDS)}


def turning_record(n: int = 200, dt: float = 0.1, delay: float = OXTS_RATE_DELAY) -> tuple[np.ndarray, np.ndarray]:
    """OXTS packets (n, 30) and times of a car speeding up from 6 to 9 m/s while its turn rate swings
    (heading psi(t), level road): poses exact at each packet's time, rates (velocities, gyros) those
    of ``delay`` earlier, as the KITTI records' are."""
    t = np.arange(n) * dt
    T_end = t[-1]
    # heading and position integrated finely (1 ms), so the record itself is exact; from -1 s for the delayed rates
    tf = np.arange(-1000, 1000 * T_end + 1) * 1e-3
    rate_f = 0.15 * np.sin(2 * np.pi * tf / T_end)
    sf = 6.0 + 3.0 * tf / T_end
    psi_f = 0.3 + np.concatenate([[0.0], np.cumsum(np.diff(tf) * 0.5 * (rate_f[1:] + rate_f[:-1]))])
    vel_f = np.stack([sf * np.cos(psi_f), sf * np.sin(psi_f)], 1)  # ENU east/north, heading from east (ENU yaw)
    pos_f = np.concatenate([[[0.0, 0.0]], np.cumsum(np.diff(tf)[:, None] * (vel_f[1:] + vel_f[:-1]) / 2, 0)])
    at = lambda x, when: np.stack([np.interp(when, tf, c) for c in np.atleast_2d(x.T)], 1).squeeze()  # noqa: E731
    psi, pos = at(psi_f, t), at(pos_f, t) - at(pos_f, np.zeros(1))
    vel, speed, psi_dot = at(vel_f, t - delay), at(sf, t - delay), at(rate_f, t - delay)
    lat, lon, alt = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], np.zeros(n), *LLA0)
    p = np.zeros((n, len(OXTS_FIELDS)))
    p[:, F["lat"]], p[:, F["lon"]], p[:, F["alt"]], p[:, F["yaw"]] = lat, lon, alt, psi
    p[:, F["ve"]], p[:, F["vn"]], p[:, F["vf"]] = vel[:, 0], vel[:, 1], speed
    p[:, F["wz"]] = p[:, F["wu"]] = psi_dot
    return p, t


def recorded_enu(packets: np.ndarray) -> np.ndarray:
    return (inv_T(T_ecef_enu(packets[0, :3])) @ oxts_to_T_ecef_imu(packets))[:, :3, 3]


def test_dead_reckoning_a_consistent_record_gives_its_positions_and_heading():
    p, t = turning_record()
    T = dead_reckoned_T_enu_imu(p, t)
    assert np.abs(T[:, :2, 3] - recorded_enu(p)[:, :2]).max() < 0.02  # 340 m of a swinging turn, 10 Hz trapezoids
    heading = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    assert np.abs(heading - p[:, F["yaw"]]).max() < 1e-3
    c = oxts_consistency(p, t)
    assert c["gap_max_m"] < 0.02 and c["heading_rms_mrad"] < 1.0
    assert c["path_from_positions_m"] == pytest.approx(c["path_from_velocities_m"], rel=1e-4)


def test_a_wandering_position_record_is_measured_and_left_out_of_the_dead_reckoned_reference():
    """The mutant of the record (its GNSS positions drift 2.5 m north over the drive, as raw 0005's
    do): the consistency check must see the drift, and the rates reference must not follow it."""
    p, t = turning_record()
    wander = p.copy()
    north = 2.5 * t / t[-1]
    wander[:, F["lat"]] += np.degrees(north / 6378137.0)
    c = oxts_consistency(wander, t)
    assert c["gap_final_m"] == pytest.approx(2.5, abs=0.05)
    ref_good = Reference.from_oxts_rates(p, t, np.eye(4)).T_enu_cam0
    ref_wander = Reference.from_oxts_rates(wander, t, np.eye(4)).T_enu_cam0
    assert np.abs(ref_wander[:, :3, 3] - ref_good[:, :3, 3]).max() < 1e-6
    # and the recorded-poses reference does follow it (so the two references differ where the record wanders)
    rec = Reference.from_oxts(wander, np.eye(4)).T_enu_cam0
    assert np.linalg.norm(rec[-1, :2, 3] - ref_wander[-1, :2, 3]) == pytest.approx(2.5, abs=0.05)


def test_a_wandering_heading_record_averages_out_of_the_dead_reckoned_heading():
    """The record's heading swings +-12 mrad about its gyros (raw 0005): the dead-reckoned heading is
    aligned to the record as a whole, so its start is within the wander's mean, not at packet 0's
    (the mutant anchored there would start 12 mrad off)."""
    p, t = turning_record()
    swing = p.copy()
    swing[:, F["yaw"]] += 0.012 * np.cos(2 * np.pi * 3 * t / (t[-1] + t[1]))  # three whole periods, +12 at the start
    T = dead_reckoned_T_enu_imu(swing, t)
    heading = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    assert np.abs(heading - p[:, F["yaw"]]).max() < 1.5e-3
    c = oxts_consistency(swing, t)
    assert c["heading_rms_mrad"] == pytest.approx(12.0 / np.sqrt(2), rel=0.1)


def poses_from_speeds(speed: np.ndarray, rate: np.ndarray, dt: float = 0.1) -> np.ndarray:
    """Camera-like poses (x right, z forward) driving at ``speed`` and turning at ``rate`` per increment."""
    T = [np.eye(4)]
    for v, w in zip(speed, rate):
        inc = np.eye(4)
        c, s = np.cos(w * dt), np.sin(w * dt)
        inc[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        inc[2, 3] = v * dt
        T.append(T[-1] @ inc)
    return np.stack(T)


def test_constant_velocity_prefix_finds_an_extrapolated_start():
    speed = np.concatenate([np.full(10, 8.29), np.linspace(8.35, 9.5, 30)])  # then speeding up, 0.04 m/s a frame
    rate = np.concatenate([np.full(10, -0.02), np.linspace(-0.018, 0.01, 30)])
    T, t = poses_from_speeds(speed, rate), np.arange(41) * 0.1
    assert constant_velocity_prefix(T, t) == 10 and first_measured_frame(T, t) == 10
    assert "first 10 increments" in extrapolated_start_note(T, t)


def test_a_measured_start_is_not_called_extrapolated():
    """The mutant: the same start measured, with a centimetre of position noise per pose."""
    speed = np.concatenate([np.full(10, 8.29), np.linspace(8.3, 9.5, 30)])
    T = poses_from_speeds(speed, np.zeros(40))
    T[:, :3, 3] += np.random.default_rng(1).normal(0.0, 0.01, (41, 3))
    t = np.arange(41) * 0.1
    assert constant_velocity_prefix(T, t) == 1 and first_measured_frame(T, t) == 0
    assert extrapolated_start_note(T, t) is None
    assert constant_velocity_prefix(T[:1], t[:1]) == 0


def test_use_reference_rates_on_a_raw_drive_and_its_errors(kitti_raw_drive, kitti_odometry_seq):
    ds = open_dataset(kitti_raw_drive)
    recorded = ds.reference.T_enu_cam0.copy()
    part = open_dataset(kitti_raw_drive).limit(10, 50).use_reference("rates")
    assert len(part.reference) == 50 and "rates" in part.reference.source
    cut_after = open_dataset(kitti_raw_drive).use_reference("rates").limit(10, 50).use_reference("poses")
    assert np.allclose(cut_after.reference.T_enu_cam0, open_dataset(kitti_raw_drive).limit(10, 50).reference.T_enu_cam0)
    ds.use_reference("rates").use_reference("rates")
    assert not np.allclose(ds.reference.T_enu_cam0[:, :3, 3], recorded[:, :3, 3], atol=0.5)
    assert ds.reference.source.count("rates dead-reckoned") == 1
    assert np.array_equal(ds.use_reference("poses").reference.T_enu_cam0, recorded)  # and back
    with pytest.raises(DatasetError, match="unknown reference 'gps'"):
        ds.use_reference("gps")
    with pytest.raises(DatasetError, match="needs an OXTS record"):
        open_dataset(kitti_odometry_seq).use_reference("rates")


def test_the_shared_extracts_references_as_measured(kitti, kitti_raw_drive, kitti_odometry_seq):
    """What results/kitti/reference_error.md reports: raw 0005's positions 3.1 m from its own rates
    (no RTK fix), raw 0039's within 0.3 m, and sequence 00's ground truth extrapolated over 13 increments."""
    c = oxts_consistency(open_dataset(kitti_raw_drive).oxts, open_dataset(kitti_raw_drive).recorded_timestamps)
    assert c["gap_final_m"] > 2.0 and c["path_from_velocities_m"] - c["path_from_positions_m"] > 1.5
    d39 = kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0039_sync"
    if d39.is_dir():
        ds = open_dataset(d39)
        c = oxts_consistency(ds.oxts, ds.recorded_timestamps)
        assert c["gap_max_m"] < 0.5 and c["heading_rms_mrad"] < 2.0
        assert constant_velocity_prefix(ds.reference.T_enu_cam0, ds.reference_timestamps) == 1
    odo = open_dataset(kitti_odometry_seq)
    assert constant_velocity_prefix(odo.reference.T_enu_cam0, odo.reference_timestamps) == 13


def test_the_rates_are_taken_their_delay_late():
    """A record whose rates are on time (the mutant of the KITTI records, whose rates lag 50-70 ms)
    is dead-reckoned 55 ms ahead of itself: its positions then part from the record by decimetres."""
    p, t = turning_record(delay=0.0)
    assert oxts_consistency(p, t)["gap_max_m"] > 0.2
    late, t = turning_record()
    assert oxts_consistency(late, t)["gap_max_m"] < 0.02


def _packets(vf: np.ndarray, wu: np.ndarray, v_left: np.ndarray) -> np.ndarray:
    p = np.zeros((len(vf), len(OXTS_FIELDS)))
    p[:, OXTS_FIELDS.index("vf")], p[:, OXTS_FIELDS.index("wu")] = vf, wu
    p[:, OXTS_FIELDS.index("vl")] = OXTS_VL_SIGN * v_left  # written as KITTI writes it
    return p


def test_velocity_heading_offset_separates_the_heading_error_from_the_lever_arm_in_turns():
    rng = np.random.default_rng(3)
    vf, wu = rng.uniform(4.0, 10.0, 60), rng.uniform(-0.08, 0.08, 60)
    beta, x = 0.012, -0.3  # the velocity 0.7 degrees left of the heading; the unit 0.3 m behind the rear axle
    p = _packets(vf, wu, vf * beta + x * wu)
    got_beta, got_x, n = velocity_heading_offset(p)
    assert n == 60 and got_beta == pytest.approx(beta, abs=1e-9) and got_x == pytest.approx(x, abs=1e-9)
    # hard turns (lateral acceleration above 1 m/s^2) are left out: there the tyres slip
    hard = _packets(np.full(10, 10.0), np.full(10, 0.3), np.full(10, 5.0))
    assert velocity_heading_offset(np.concatenate([p, hard]))[:2] == pytest.approx((beta, x), abs=1e-9)
    assert velocity_heading_offset(p[:19]) is None  # too few to say


def test_turned_reference_turns_each_camera_about_the_vertical_and_keeps_its_position():
    # a camera moving north along its own axis, recorded with a heading 0.01 rad too far right (clockwise)
    n, a = 5, 0.01
    T = np.tile(np.eye(4), (n, 1, 1))
    R_true = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # camera z north, y down
    c, s = np.cos(-a), np.sin(-a)
    T[:, :3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_true
    T[:, 1, 3] = np.arange(n) * 1.0
    fixed = Reference(T, np.zeros(3)).turned(a)
    assert fixed.T_enu_cam0[:, :3, :3] == pytest.approx(np.tile(R_true, (n, 1, 1)), abs=1e-12)
    assert fixed.T_enu_cam0[:, :3, 3] == pytest.approx(T[:, :3, 3])
    # the mutant, turned the other way, doubles the error instead
    assert not np.allclose(Reference(T, np.zeros(3)).turned(-a).T_enu_cam0[:, :3, :3], R_true, atol=1e-3)


def test_sequence_00_ground_truth_turned_by_its_records_slip_travels_along_the_camera_axis(kitti):
    """The ground truth of sequence 00's first 100 frames is the OXTS record's heading through the
    calibration; over those frames the record's velocity points 0.6 degrees left of its heading, and
    the ground truth's direction of travel in camera 0 is -10 mrad. Turned by that angle it is near 0."""
    from stereovo.diagnostics import pose_increment_rates

    seq, oxts = kitti / "odometry" / "sequences" / "00", kitti / "reference" / "oxts" / "2011_10_03_drive_0027"
    if not (seq.is_dir() and oxts.is_dir()):
        pytest.skip(f"needs {seq} and {oxts}")
    ds = open_dataset(seq)
    first = first_measured_frame(ds.reference.T_enu_cam0, ds.reference_timestamps)
    slip = velocity_heading_offset(read_oxts_folder(oxts)[first : len(ds)])[0]
    t = ds.reference_timestamps

    def direction_mrad(ref):  # v_x / v_z of camera 0 on the straights, mrad
        r = pose_increment_rates(ref.T_enu_cam0, t)[first + 1 :]
        straight = np.abs(r[:, 4]) < 0.01
        return 1e3 * np.mean(r[straight, 0] / r[straight, 2])

    assert np.degrees(slip) == pytest.approx(0.6, abs=0.1)
    assert direction_mrad(ds.reference) < -6.0
    assert abs(direction_mrad(ds.reference.turned(slip))) < 3.0


def test_use_reference_rates_on_velocity_turns_the_rates_reference_by_the_records_heading_offset(kitti_raw_drive):
    rates = open_dataset(kitti_raw_drive).use_reference("rates").reference
    ds = open_dataset(kitti_raw_drive).use_reference("rates-on-velocity")
    beta = velocity_heading_offset(ds.oxts)[0]
    assert abs(np.degrees(beta)) > 0.5  # raw 0005: the record's heading 1 degree off its velocity
    assert np.allclose(ds.reference.T_enu_cam0[:, :3, 3], rates.T_enu_cam0[:, :3, 3])  # positions kept
    assert np.allclose(ds.reference.T_enu_cam0, rates.turned(beta).T_enu_cam0)
    assert "heading turned onto the record's velocity" in ds.reference.source
    too_few = open_dataset(kitti_raw_drive).limit(0, 15)
    recorded = too_few.reference.T_enu_cam0.copy()
    with pytest.raises(DatasetError, match="too few to measure the record's heading"):
        too_few.use_reference("rates-on-velocity")
    assert np.array_equal(too_few.reference.T_enu_cam0, recorded)  # left as it was
