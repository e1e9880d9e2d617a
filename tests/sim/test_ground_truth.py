"""The written ground truth against MuJoCo's own camera pose, read back through the estimator's
KITTI reader (OXTS -> ECEF IMU pose -> calibration chain -> camera 0)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.drive import simulate
from sim.gl import mujoco
from sim.rig import RigSpec
from sim.truth import Truth, oxts_packet
from stereovo.datasets import KittiRaw
from stereovo.geodesy import T_ecef_enu
from stereovo.reference import OXTS_FIELDS, oxts_to_T_ecef_imu
from tests.sim.conftest import scenario_path

MM, DEG = 1e-3, 0.01


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude()))


def _record(name: str, tmp_path, frames: int, size=(320, 240)):
    rec: dict[int, dict] = {}

    def on_frame(info):
        entry = {"v_local": None}
        if info.renderer is not None:  # the pose of the camera that rendered the frame
            p, R_mj = info.renderer.camera_pose(0)
            entry["cam"] = (p, R_mj)
        vm = info.vehicle
        res = np.zeros(6)
        mujoco.mj_objectVelocity(vm.model, vm.data, mujoco.mjtObj.mjOBJ_SITE, vm.imu_site, res, 1)
        entry["v_local"] = res[3:].copy()  # velocity of the rear-axle midpoint in the chassis axes
        entry["xpos"] = vm.data.xpos[vm.chassis].copy()  # the chassis frame origin is the rear-axle midpoint
        entry["xmat"] = vm.data.xmat[vm.chassis].reshape(3, 3).copy()
        entry["t"] = info.t
        rec[info.k] = entry

    drive = simulate(scenario_path(name), tmp_path, frames=frames, size=size, progress=False, on_frame=on_frame)
    return drive, rec


@pytest.mark.render
@pytest.mark.parametrize("name,frames", [("turn_90", 130), ("misaligned_mount", 40), ("hill", 80)])
def test_reader_reference_equals_mujoco_camera(tmp_path, name, frames):
    drive, rec = _record(name, tmp_path, frames)
    ds = KittiRaw(drive)
    assert len(ds) == frames
    g = json.loads((drive / "sim_meta.json").read_text())["georeference"]
    world_from_ecef = np.linalg.inv(T_ecef_enu(np.array([g["lat"], g["lon"], g["alt"]])))
    T = world_from_ecef @ ds.reference.T_ecef_cam0  # camera 0 in MuJoCo's world, via the reader
    flip = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera (looks along -z, y up) -> x right, y down, z forward
    dp, da = [], []
    for k in range(frames):
        p_mj, R_mj = rec[k]["cam"]
        dp.append(np.linalg.norm(T[k, :3, 3] - p_mj))
        da.append(_angle_deg(T[k, :3, :3], R_mj @ flip))
    assert max(dp) < MM, f"camera position differs by up to {max(dp) * 1e3:.3f} mm"
    assert max(da) < DEG, f"camera attitude differs by up to {max(da):.5f} deg"
    # the odometry-format poses: relative to the first camera-0 pose
    poses = np.loadtxt(drive / "ground_truth" / "cam0_poses.txt").reshape(-1, 3, 4)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = rec[0]["cam"][1] @ flip, rec[0]["cam"][0]
    for k in (1, frames // 2, frames - 1):
        Tk = np.eye(4)
        Tk[:3, :3], Tk[:3, 3] = rec[k]["cam"][1] @ flip, rec[k]["cam"][0]
        rel = np.linalg.inv(T0) @ Tk
        assert np.linalg.norm(poses[k, :, 3] - rel[:3, 3]) < MM
        assert _angle_deg(poses[k, :, :3], rel[:3, :3]) < DEG
    # rear-axle lateral velocity: OXTS vl and vehicle.csv against MuJoCo's body velocity
    vl = ds.reference.lateral_velocity
    table = np.genfromtxt(drive / "ground_truth" / "vehicle.csv", delimiter=",", names=True, dtype=None, encoding=None)
    mj_vl = np.array([rec[k]["v_local"][1] for k in range(frames)])
    assert np.abs(table["v_lateral"] - mj_vl).max() < 1e-6
    assert np.abs(vl - mj_vl).max() < 2e-3  # OXTS vl is parallel to the ground, the body's y axis rolls a little
    # the file carries vl as KITTI's records do, positive to the right (stereovo.reference.OXTS_VL_SIGN)
    vl_file = np.array([np.loadtxt(f)[OXTS_FIELDS.index("vl")] for f in sorted((drive / "oxts" / "data").glob("*.txt"))])
    assert np.abs(vl_file + mj_vl).max() < 2e-3
    # and against the rear axle's own motion: central differences of its positions, in the body axes
    for k in range(1, frames - 1):
        dt = rec[k + 1]["t"] - rec[k - 1]["t"]
        v = rec[k]["xmat"].T @ (rec[k + 1]["xpos"] - rec[k - 1]["xpos"]) / dt
        assert abs(v[1] - table["v_lateral"][k]) < 5e-3, f"frame {k}: lateral velocity {table['v_lateral'][k]} vs {v[1]} from positions"


def test_oxts_attitude_is_relative_to_the_packets_own_east_north_up():
    """5 km from the georeference the local ENU frames differ by ~0.045 deg: the packet must carry it."""
    georef = (49.0069, 8.4037, 115.0)
    R = Rotation.from_euler("ZYX", [0.7, 0.01, -0.02]).as_matrix()
    tr = Truth(0.0, np.array([3500.0, -3600.0, 4.0]), R, np.zeros(3), np.zeros(3), np.array([0, 0, 9.81]), (0.0, 0.0))
    T_expected = T_ecef_enu(np.array(georef)) @ tr.T_world_veh()

    def errors(packet):
        T = oxts_to_T_ecef_imu(packet[None, :])[0]
        return np.linalg.norm(T[:3, 3] - T_expected[:3, 3]), _angle_deg(T[:3, :3], T_expected[:3, :3])

    dp, da = errors(oxts_packet(tr, georef))
    assert dp < MM and da < DEG
    # mutation: the attitude left relative to the georeference's ENU frame is off by more than the tolerance
    wrong = oxts_packet(tr, georef)
    wrong[5], wrong[4], wrong[3] = Rotation.from_matrix(R).as_euler("ZYX")
    assert errors(wrong)[1] > DEG


def test_calibration_chain_holds_the_true_mount():
    """A yawed mount is written into calib_velo_to_cam: camera-0 axes in the vehicle frame."""
    rig = RigSpec(mount_rpy_deg=(0.0, 0.0, 1.0))
    R_veh_cam = np.linalg.inv(rig.T_cam0_imu)[:3, :3]
    # camera z (optical axis) points 1 degree left of the vehicle's x axis
    z = R_veh_cam[:, 2]
    assert np.isclose(np.degrees(np.arctan2(z[1], z[0])), 1.0, atol=1e-9)
    assert np.allclose(R_veh_cam[:, 1], [0, 0, -1])  # camera y still points down
