"""The driver: pure pursuit on the path for steering, PI on speed (with feed-forward) for the drive
torque, and a holding brake at stops. It reads the car's true state from the simulation, as a
driver looking at the road would, and writes the actuator controls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.gl import mujoco
from sim.profile import TimingProfile
from sim.route import Route
from sim.vehicle import VehicleModel, ackermann


@dataclass(frozen=True)
class DriverGains:
    lookahead_min: float = 4.0  # m
    lookahead_time: float = 0.7  # s: lookahead grows with speed
    lookahead_max: float = 14.0  # m
    steer_rate: float = 0.7  # rad/s at the road wheels
    kp_speed: float = 1.2  # (m/s^2) per (m/s)
    ki_speed: float = 0.4  # (m/s^2) per (m/s s)
    k_position: float = 0.4  # (m/s) per m behind or ahead of the timing reference
    hold_damping: float = 6000.0  # N m s/rad on each wheel when stopped
    rolling_resistance: float = 0.012  # fraction of weight


@dataclass
class DriverState:
    i_path: int = 0
    s: float = 0.0
    delta: float = 0.0
    integral: float = 0.0
    holding: bool = False


class Driver:
    """Computes and applies the controls of ``vm`` at time ``t`` (call at the control rate)."""

    def __init__(self, route: Route, timing: TimingProfile, vm: VehicleModel, gains: DriverGains | None = None):
        self.route = route
        self.timing = timing
        self.vm = vm
        self.g = gains or DriverGains()
        self.state = DriverState()
        m = vm.model
        self.total_mass = float(m.body_subtreemass[vm.chassis])
        self.spin = list(vm.spin_dof)
        self.free_damping = m.dof_damping[self.spin].copy()

    # ---- state of the car -------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, float, float, float]:
        """Rear-axle position (x, y), heading, forward speed and climb angle (nose up > 0) of the car."""
        d = self.vm.data
        R = d.xmat[self.vm.chassis].reshape(3, 3)
        heading = math.atan2(R[1, 0], R[0, 0])
        climb = math.asin(max(-1.0, min(1.0, R[2, 0])))
        v_fwd = float(d.sensordata[self.vm.sensor["imu_vel"]][0])
        return d.xpos[self.vm.chassis][:2].copy(), heading, v_fwd, climb

    def progress(self, xy: np.ndarray) -> int:
        """Index of the path sample nearest the rear axle, searched near the last one."""
        i0 = self.state.i_path
        lo, hi = max(0, i0 - 40), min(len(self.route.s), i0 + 400)
        d2 = np.sum((self.route.xy[lo:hi] - xy) ** 2, axis=1)
        return lo + int(np.argmin(d2))

    # ---- control ----------------------------------------------------------------------------
    def __call__(self, t: float, dt: float) -> None:
        st, g, vm = self.state, self.g, self.vm
        xy, heading, v, climb = self.pose()
        st.i_path = self.progress(xy)
        st.s = float(self.route.s[st.i_path])
        s_ref, v_ref, a_ref = self.timing.at(t)
        # steering: pure pursuit towards the path point one lookahead ahead (eq. of the
        # circular arc through the rear axle and that point: curvature = 2 sin(alpha) / L_d)
        ld = min(g.lookahead_max, max(g.lookahead_min, g.lookahead_time * abs(v)))
        j = min(len(self.route.s) - 1, int(np.searchsorted(self.route.s, st.s + ld)))
        target = self.route.xy[j] - xy
        alpha = math.atan2(target[1], target[0]) - heading
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        dist = max(float(np.hypot(*target)), 1e-3)
        L = vm.spec.wheelbase
        delta_cmd = math.atan2(2.0 * L * math.sin(alpha), dist)
        delta_cmd = max(-vm.spec.max_steer, min(vm.spec.max_steer, delta_cmd))
        step = g.steer_rate * dt
        st.delta += max(-step, min(step, delta_cmd - st.delta))
        left, right = ackermann(st.delta, L, vm.spec.track)
        d = vm.data
        d.ctrl[vm.steer_act[0]] = left
        d.ctrl[vm.steer_act[1]] = right
        # speed: follow the timing reference; hold still at stops
        stop_here = v_ref < 0.05 and s_ref - st.s < 1.0
        if stop_here and abs(v) < 0.3:
            self._hold(True)
            st.integral = 0.0
            d.ctrl[vm.drive_act[0]] = d.ctrl[vm.drive_act[1]] = 0.0
            return
        self._hold(False)
        v_cmd = max(0.0, v_ref + g.k_position * (s_ref - st.s))
        if v_ref < 0.05:
            v_cmd = min(v_cmd, 0.5 * max(0.0, s_ref - st.s))  # creep up to the stopping point
        err = v_cmd - v
        st.integral = max(-2.0, min(2.0, st.integral + err * dt))
        a_cmd = a_ref + g.kp_speed * err + g.ki_speed * st.integral
        force = self.total_mass * (a_cmd + 9.81 * math.sin(climb) + g.rolling_resistance * 9.81 * (1 if v > 0.1 else 0))
        torque = 0.5 * force * vm.spec.wheel_radius
        lim = vm.spec.max_torque
        d.ctrl[vm.drive_act[0]] = d.ctrl[vm.drive_act[1]] = max(-lim, min(lim, torque))

    def _hold(self, on: bool) -> None:
        if on == self.state.holding:
            return
        m = self.vm.model
        m.dof_damping[self.spin] = self.g.hold_damping if on else self.free_damping
        self.state.holding = on


def run_physics(vm: VehicleModel, driver: Driver, t_end: float, control_dt: float = 0.01) -> None:
    """Advance the simulation to ``t_end``, applying the driver every ``control_dt`` seconds."""
    m, d = vm.model, vm.data
    h = m.opt.timestep
    n = max(1, int(round(control_dt / h)))
    while d.time < t_end - 1e-9:
        whole = int((t_end - d.time) / h + 1e-6)
        if whole == 0:  # the frame falls between two steps (a replay's even clock): one short step lands on it
            m.opt.timestep = t_end - d.time
            try:
                mujoco.mj_step(m, d)
            finally:
                m.opt.timestep = h
            continue
        driver(d.time, control_dt)
        mujoco.mj_step(m, d, nstep=min(n, whole))
    mujoco.mj_forward(m, d)
