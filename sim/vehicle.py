"""The car as a MuJoCo model: a sprung chassis on four wheels with Ackermann steering and driven
rear wheels, on a ground plane (or a height field for roads with a grade).

- Chassis: a free body whose frame is the vehicle/IMU frame (rear-axle midpoint at wheel-centre
  height, x forward, y left, z up); its centre of mass sits ahead of and above that point.
- Each corner: a slide joint (suspension spring and damper, pre-loaded so that the car rests
  level with the joint at zero), then for the front wheels a steering hinge about z driven by a
  position actuator, then the wheel's spin hinge about y. Rear spin hinges carry motor actuators
  (drive and regenerative braking); a holding brake is joint damping switched on at standstill
  (implicit in the integrator, so stable at any strength).
- Tyres: spheres with elliptic friction cones and soft contacts; the softness of the friction
  constraint is what lets the tyres slip sideways under load, as real tyres do (about a degree of
  slip angle at 2 m/s^2 of lateral acceleration).

The render model never sees this model: only the chassis pose is copied to the camera rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.gl import mujoco
from sim.rig import RigSpec

WHEELS = ("fl", "fr", "rl", "rr")


@dataclass(frozen=True)
class VehicleSpec:
    """A mid-size saloon (dimensions near KITTI's VW Passat B6)."""

    wheelbase: float = 2.71
    track: float = 1.55
    wheel_radius: float = 0.31
    mass: float = 1450.0  # sprung mass (kg)
    wheel_mass: float = 22.0
    cg_x: float = 1.50  # centre of mass ahead of the rear axle (m)
    cg_z: float = 0.25  # centre of mass above the wheel centres (m)
    body: tuple[float, float, float] = (4.77, 1.82, 1.2)  # for the inertia of the sprung mass
    suspension_hz: float = 1.4
    suspension_damping: float = 0.45  # ratio of critical
    max_steer: float = 0.60  # road-wheel angle (rad)
    steer_kp: float = 3000.0  # Nm/rad
    max_torque: float = 1500.0  # Nm per driven wheel
    friction: float = 1.0
    tyre_solref: tuple[float, float] = (0.02, 1.0)  # normal contact softness (time constant, damping ratio)
    #: softness of the tyres' friction: sets how much they slip sideways under a lateral load
    tyre_solreffriction: tuple[float, float] = (0.05, 1.0)  # ~0.6 deg rear slip angle at 1.8 m/s^2
    timestep: float = 0.002

    def corner_load(self, front: bool) -> float:
        """Static vertical load (N) on one wheel of the front or rear axle from the sprung mass."""
        share = self.cg_x / self.wheelbase if front else 1.0 - self.cg_x / self.wheelbase
        return 0.5 * share * self.mass * 9.81


@dataclass
class VehicleModel:
    model: mujoco.MjModel
    data: mujoco.MjData
    spec: VehicleSpec
    chassis: int  # body id
    imu_site: int
    steer_act: tuple[int, int]  # (left, right) actuators
    drive_act: tuple[int, int]  # (rear left, rear right)
    spin_dof: tuple[int, int, int, int]  # dof addresses of the wheel spin joints (fl, fr, rl, rr)
    steer_qpos: tuple[int, int]  # qpos addresses of the steering hinges (fl, fr)
    sensor: dict[str, slice]


def _wheel_pos(v: VehicleSpec, name: str) -> tuple[float, float]:
    x = v.wheelbase if name[0] == "f" else 0.0
    y = 0.5 * v.track if name[1] == "l" else -0.5 * v.track
    return x, y


def build_vehicle(
    v: VehicleSpec | None = None,
    rig: RigSpec | None = None,
    hfield: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> VehicleModel:
    """Compile the car on flat ground, or on ``hfield`` = (x_edges (2,), y_edges (2,), heights (ny, nx))."""
    v = v or VehicleSpec()
    rig = rig or RigSpec()
    spec = mujoco.MjSpec()
    spec.modelname = "stereovo_car"
    spec.compiler.degree = False  # angles (joint ranges) in radians
    spec.option.timestep = v.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    world = spec.worldbody
    if hfield is None:
        world.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], friction=[v.friction, 0.005, 0.0001])
    else:
        xs, ys, h = hfield
        lo, hi = float(h.min()), float(h.max())
        span = max(hi - lo, 1e-3)
        spec.add_hfield(
            name="terrain", size=[0.5 * (xs[1] - xs[0]), 0.5 * (ys[1] - ys[0]), span, 1.0],
            nrow=h.shape[0], ncol=h.shape[1], userdata=((h - lo) / span).reshape(-1).tolist(),
        )  # fmt: skip
        world.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain",
            pos=[0.5 * (xs[0] + xs[1]), 0.5 * (ys[0] + ys[1]), lo], friction=[v.friction, 0.005, 0.0001],
        )  # fmt: skip
    car = world.add_body(name="chassis", pos=[0, 0, v.wheel_radius])
    car.add_freejoint(name="root")
    bx, by, bz = v.body
    car.mass = v.mass
    car.ipos = [v.cg_x, 0.0, v.cg_z]
    car.inertia = [v.mass / 12 * (by**2 + bz**2), v.mass / 12 * (bx**2 + bz**2), v.mass / 12 * (bx**2 + by**2)]
    car.explicitinertial = True
    car.add_site(name="imu", pos=[0, 0, 0])
    for k, p in enumerate((rig.p_veh_cam0, rig.p_veh_cam1)):
        car.add_site(name=f"cam{k}", pos=list(p))
    omega = 2 * math.pi * v.suspension_hz
    for name in WHEELS:
        front = name[0] == "f"
        m_corner = v.corner_load(front) / 9.81
        k = m_corner * omega**2
        c = 2 * v.suspension_damping * math.sqrt(k * m_corner)
        x, y = _wheel_pos(v, name)
        hub = car.add_body(name=f"hub_{name}", pos=[x, y, 0])
        hub.add_joint(
            name=f"susp_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], stiffness=k, damping=c,
            springref=-v.corner_load(front) / k, range=[-0.15, 0.15], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )  # fmt: skip
        hub.mass = 8.0
        hub.inertia = [0.1, 0.1, 0.1]
        hub.explicitinertial = True
        parent = hub
        if front:
            parent = hub.add_body(name=f"knuckle_{name}")
            parent.add_joint(
                name=f"steer_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], damping=80.0, armature=1.0,
                range=[-v.max_steer, v.max_steer], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            )  # fmt: skip
            parent.mass = 4.0
            parent.inertia = [0.05, 0.05, 0.05]
            parent.explicitinertial = True
        wheel = parent.add_body(name=f"wheel_{name}")
        wheel.add_joint(name=f"spin_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.5)
        wheel.add_geom(
            name=f"tyre_{name}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[v.wheel_radius, 0, 0], mass=v.wheel_mass,
            friction=[v.friction, 0.005, 0.0001], condim=3, group=3, contype=0, conaffinity=0,
        )  # fmt: skip
        # explicit tyre-ground pair: the only contacts of the model, with their own friction softness
        spec.add_pair(
            geomname1=f"tyre_{name}", geomname2="ground", condim=3, friction=[v.friction, v.friction, 0.005, 0.0001, 0.0001],
            solref=list(v.tyre_solref), solreffriction=list(v.tyre_solreffriction),
        )  # fmt: skip
    for side in ("fl", "fr"):
        spec.add_actuator(
            name=f"steer_{side}", target=f"steer_{side}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[v.steer_kp] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -v.steer_kp, -60.0] + [0] * 7,
            ctrlrange=[-v.max_steer, v.max_steer], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )  # fmt: skip
    for side in ("rl", "rr"):
        spec.add_actuator(
            name=f"drive_{side}", target=f"spin_{side}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrlrange=[-v.max_torque, v.max_torque], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )  # fmt: skip
    spec.add_sensor(name="imu_vel", type=mujoco.mjtSensor.mjSENS_VELOCIMETER, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    spec.add_sensor(name="imu_acc", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    model = spec.compile()
    data = mujoco.MjData(model)

    def jid(n: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)

    def aid(n: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)

    sensor = {}
    for n in ("imu_vel", "imu_gyro", "imu_acc"):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, n)
        adr = int(model.sensor_adr[sid])
        sensor[n] = slice(adr, adr + int(model.sensor_dim[sid]))
    return VehicleModel(
        model=model, data=data, spec=v,
        chassis=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis"),
        imu_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "imu"),
        steer_act=(aid("steer_fl"), aid("steer_fr")), drive_act=(aid("drive_rl"), aid("drive_rr")),
        spin_dof=tuple(int(model.jnt_dofadr[jid(f"spin_{n}")]) for n in WHEELS),  # type: ignore[arg-type]
        steer_qpos=(int(model.jnt_qposadr[jid("steer_fl")]), int(model.jnt_qposadr[jid("steer_fr")])),
        sensor=sensor,
    )  # fmt: skip


def ackermann(delta: float, wheelbase: float, track: float) -> tuple[float, float]:
    """Left and right road-wheel angles for a bicycle-model steering angle ``delta`` (> 0 left).

    Both front wheels point at the same turning centre on the rear-axle line:
    tan(d_left) = L / (R - t/2), tan(d_right) = L / (R + t/2), with R = L / tan(delta).
    """
    if abs(delta) < 1e-9:
        return 0.0, 0.0
    R = wheelbase / math.tan(delta)
    return math.atan(wheelbase / (R - 0.5 * track)), math.atan(wheelbase / (R + 0.5 * track))


def place(vm: VehicleModel, xy: np.ndarray, z: float, heading: float, speed: float = 0.0) -> None:
    """Put the car (rear-axle midpoint) at ``xy``/``z`` heading ``heading``, rolling at ``speed``."""
    m, d = vm.model, vm.data
    mujoco.mj_resetData(m, d)
    d.qpos[0:3] = [xy[0], xy[1], z + vm.spec.wheel_radius]
    d.qpos[3:7] = [math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]
    d.qvel[0:3] = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
    for dof in vm.spin_dof:
        d.qvel[dof] = speed / vm.spec.wheel_radius
    mujoco.mj_forward(m, d)


def start(vm: VehicleModel, xy: np.ndarray, z: float, heading: float, speed: float = 0.0, settle_s: float = 1.5) -> None:
    """Put the car at the start, let suspension and tyres settle at rest (brakes on), then set it
    rolling at ``speed`` along ``heading`` from exactly ``xy``; the clock then starts at 0."""
    m, d = vm.model, vm.data
    place(vm, xy, z, heading, 0.0)
    damping = m.dof_damping[list(vm.spin_dof)].copy()
    m.dof_damping[list(vm.spin_dof)] = 5000.0
    d.ctrl[:] = 0.0
    mujoco.mj_step(m, d, nstep=int(settle_s / m.opt.timestep))
    m.dof_damping[list(vm.spin_dof)] = damping
    d.qpos[0:2] = xy
    d.qvel[:] = 0.0
    d.qvel[0:3] = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
    for dof in vm.spin_dof:
        d.qvel[dof] = speed / vm.spec.wheel_radius
    d.qacc_warmstart[:] = 0.0
    d.time = 0.0
    mujoco.mj_forward(m, d)
