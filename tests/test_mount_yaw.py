"""Online estimation of the camera-to-vehicle mount yaw for NHC (beyond the paper; docs/PAPER-NOTES.md note 8).

Convention: delta > 0 is a camera pointing LEFT of the vehicle's forward axis (a yaw about the
vehicle's up axis, the simulator's ``mount_rpy_deg[2]``). The synthetic drives here put the camera
on the body as ``R_body @ R_mount`` with ``R_mount`` a rotation of delta about the camera's -y (up)
axis, built with scipy independently of ``stereovo.nhc``.

What is checked: the measurement and its Jacobian; a known mount makes NHC whole again; the
estimate converges (and a sign-flipped mutant does not); with the option NHC no longer hurts on a
misaligned drive; with an aligned camera the option keeps NHC's gain; and what VO's own lateral-
velocity error does to the estimate (docs/filter.md, "Mount yaw"): the estimate absorbs its mean,
which is why the estimated mount is only used where the data ask for it.
"""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereovo import synthetic as sy
from stereovo.config import Config
from stereovo.ekf import Measurement
from stereovo.errors import StereoVOError
from stereovo.filter import FilterRun, VONHCFilter, make_filter, run_filter
from stereovo.mount_yaw import EvidenceSums, MountYawBank
from stereovo.nhc import (
    MOUNT,
    NHCUpdate,
    constrained_velocity,
    nhc_measurement,
    vehicle_lateral_axis,
    vehicle_lateral_axis_derivative,
)
from stereovo.reference import DEFAULT_LLA0, Reference
from stereovo.types import Motion, MotionStatus

DEG = np.pi / 180.0
ROUTE = (sy.straight(150, 10), sy.turn(np.pi / 2, 0.3, 6), sy.straight(150, 10))  # ~31 s, 310 epochs
STRAIGHT = (sy.straight(300, 10),)


def mount_rotation(delta: float) -> np.ndarray:
    """Camera axes in the aligned camera frame for a camera yawed delta to the left (about -y = up)."""
    return Rotation.from_rotvec(delta * np.array([0.0, -1.0, 0.0])).as_matrix()


def mounted_drive(segments, noise: sy.VONoise, delta: float) -> sy.SyntheticDrive:
    """``synthetic.make_drive`` with the camera yawed by delta on its mount (same noise draw)."""
    _, xy, psi = sy.rear_axle_path(segments, 0.1, np.pi / 2, 0.0, seed=noise.seed)
    T = sy.camera_poses_enu(xy, psi, seed=noise.seed)
    T[:, :3, :3] = T[:, :3, :3] @ mount_rotation(delta)
    T[:, :3, 3] -= T[0, :3, 3]
    noisy, true = sy.motions_from_poses(T, 0.1, noise)
    return sy.SyntheticDrive(Reference(T, DEFAULT_LLA0.copy(), source="synthetic"), noisy, true, tuple(segments), 0.1)


def config(estimate: bool = False, **keys) -> Config:
    """The configuration with [mount_yaw] estimate; ``mount_yaw`` / ``mount_yaw_<key>`` set [mount_yaw]
    value / <key>, the other keys [nhc]'s."""
    cfg = Config()
    cfg.mount_yaw.estimate = estimate
    for key, value in keys.items():
        if key.startswith("mount_yaw"):
            setattr(cfg.mount_yaw, key.removeprefix("mount_yaw").removeprefix("_") or "value", value)
        else:
            setattr(cfg.nhc, key, value)
    return cfg


def mount_measurement(v, w, dt, delta, cfg: Config):
    """NHC in the vehicle frame, with the mount-yaw column where ``cfg`` estimates it."""
    return nhc_measurement(v, w, dt, cfg.nhc, delta, cfg.mount_yaw if cfg.mount_yaw.estimate else None)


def hrms(run: FilterRun, drive: sy.SyntheticDrive) -> tuple[float, float]:
    """Horizontal RMS (m) of VO alone and of the filter."""
    return (sy.rms(sy.horizontal_errors(run.T_ecef_cam0_vo, drive.reference)),
            sy.rms(sy.horizontal_errors(run.T_ecef_cam0_vo_nhc, drive.reference)))  # fmt: skip


def ensemble_rms(segments, delta: float, cfgs: dict[str, Config], seeds, quadruples: bool = False, **noise) -> dict[str, float]:
    """Root of the mean-square horizontal error over drives (and, with ``quadruples``, each drive's
    antithetic quadruple: the distribution is unchanged and the observable/rest cross terms cancel)."""
    ms: dict[str, list[float]] = {"vo": [], **{k: [] for k in cfgs}}
    for seed in seeds:
        base = sy.VONoise(seed=seed, **noise)
        for n in sy.antithetic_quadruple(base) if quadruples else [base]:
            d = mounted_drive(segments, n, delta)
            for name, cfg in cfgs.items():
                vo, est = hrms(run_filter(d.T_ecef_cam0[0], d.motions, cfg), d)
                ms[name].append(est**2)
            ms["vo"].append(vo**2)
    return {k: float(np.sqrt(np.mean(v))) for k, v in ms.items()}


# ------------------------------------------------------------------------------ the measurement
def test_lateral_axis_is_the_vehicle_right_axis():
    """Vehicle forward motion seen by a camera yawed delta to the left has no component along
    e(delta); the camera's own v_x is +v sin(delta) (the sign of the convention)."""
    for delta in (1.0 * DEG, -2.5 * DEG, 0.3):
        R_m = mount_rotation(delta)  # camera axes in the aligned (vehicle) camera frame
        v_cam = R_m.T @ np.array([0.0, 0.0, 8.0])  # the vehicle's forward 8 m/s, camera coordinates
        assert v_cam[0] == pytest.approx(8.0 * np.sin(delta))
        assert vehicle_lateral_axis(delta) @ v_cam == pytest.approx(0.0, abs=1e-12)
        assert vehicle_lateral_axis(delta) == pytest.approx(R_m.T @ np.array([1.0, 0.0, 0.0]))
        eps = 1e-6
        fd = (vehicle_lateral_axis(delta + eps) - vehicle_lateral_axis(delta - eps)) / (2 * eps)
        assert vehicle_lateral_axis_derivative(delta) == pytest.approx(fd, abs=1e-9)


def test_zero_mount_is_the_paper_nhc():
    """With delta = 0 the vehicle-frame measurement is eq. 17-18 exactly, z = 0 - v_x (, 0 - v_y) of
    the constrained velocity and H its Jacobian rows (also with the rear-axle options)."""
    rng = np.random.default_rng(3)
    for vertical, lever, mid in ((False, (0, 0, 0), False), (True, (0.0, 1.4, -1.1), True)):
        cfg = config(vertical=vertical, lever_arm=lever, mid_interval=mid)
        v, w = rng.normal(size=3), rng.normal(size=3) * 0.1
        h, J_v, J_w = constrained_velocity(v, w, 0.1, cfg.nhc)
        rows = [0, 1] if vertical else [0]
        m = nhc_measurement(v, w, 0.1, cfg.nhc, 0.0)
        assert np.array_equal(m.z[:, 0], -h[rows])
        assert np.array_equal(m.H[:, 3:6], J_v[rows]) and np.array_equal(m.H[:, 9:12], J_w[rows])
        assert not m.H[:, :3].any() and not m.H[:, 6:9].any()


def test_mount_measurement_jacobian_matches_finite_differences():
    """H of the augmented measurement against finite differences of z = 0 - e(delta) . h(v, omega)
    (true minus estimated: z(est) - z(est + dx) = H dx to first order)."""
    cfg = config(estimate=True, lever_arm=(0.1, 1.4, -1.1), mid_interval=True)
    rng = np.random.default_rng(5)
    v, w, dt, delta = np.array([0.2, 0.05, 9.0]), rng.normal(size=3) * 0.05, 0.1, 0.7 * DEG

    def z(v_, w_, d_):
        h, _, _ = constrained_velocity(v_, w_, dt, cfg.nhc)
        return -(vehicle_lateral_axis(d_) @ h)

    H = mount_measurement(v, w, dt, delta, cfg).H[0]
    eps = 1e-6
    for i in range(3):
        e = np.eye(3)[i] * eps
        assert H[3 + i] == pytest.approx(-(z(v + e, w, delta) - z(v - e, w, delta)) / (2 * eps), abs=1e-6)
        assert H[9 + i] == pytest.approx(-(z(v, w + e, delta) - z(v, w - e, delta)) / (2 * eps), abs=1e-6)
    assert H[MOUNT] == pytest.approx(-(z(v, w, delta + eps) - z(v, w, delta - eps)) / (2 * eps), abs=1e-6)
    slow = mount_measurement(v * 0.1, w, dt, delta, cfg)  # 0.9 m/s < mount_yaw_min_speed
    assert slow.H.shape == (1, 13) and slow.H[0, MOUNT] == 0.0


def test_config_from_toml(tmp_path):
    p = tmp_path / "mount.toml"
    p.write_text("[mount_yaw]\nestimate = true\nsigma = 0.02\nmin_speed = 3\n")
    cfg = Config.from_toml(p)
    assert cfg.mount_yaw.estimate and cfg.mount_yaw.sigma == 0.02 and cfg.mount_yaw.min_speed == 3.0
    assert Config().mount_yaw.estimate is False and Config().mount_yaw.value == 0.0
    old = tmp_path / "old.toml"  # the keys' former place in [nhc]: an error that says where they went
    old.write_text("[nhc]\nestimate_mount_yaw = true\n")
    with pytest.raises(StereoVOError, match=r"old.toml: \[nhc\] estimate_mount_yaw has moved: write it as \[mount_yaw\] estimate"):
        Config.from_toml(old)
    T0 = sy.make_drive([sy.straight(10)]).T_ecef_cam0[0]
    for key, value, words in (("mount_yaw_sigma", 0.0, "sigma"), ("mount_yaw_q", -1.0, "q"), ("mount_yaw", float("nan"), "value")):
        with pytest.raises(StereoVOError, match=rf"\[mount_yaw\] {words}"):
            make_filter(T0, config(estimate=True, **{key: value}))


# ------------------------------------------------------------------------------ a known mount
def test_known_mount_makes_nhc_whole_again():
    """NHC on a camera yawed 1 degree: with the true mount configured it does what it does on the
    aligned camera (same VO noise); with the paper's assumption, or the sign flipped, it hurts."""
    seeds = range(3)
    aligned = ensemble_rms(STRAIGHT, 0.0, {"nhc": config()}, seeds, rho=0.9)
    yawed = ensemble_rms(STRAIGHT, 1.0 * DEG, {"plain": config(), "known": config(mount_yaw=1.0 * DEG),
                                               "flipped": config(mount_yaw=-1.0 * DEG)}, seeds, rho=0.9)  # fmt: skip
    assert aligned["nhc"] < 0.8 * aligned["vo"]  # NHC's gain here, to be recovered
    assert yawed["known"] == pytest.approx(aligned["nhc"], rel=0.05)
    assert yawed["plain"] > 10 * yawed["vo"] and yawed["flipped"] > 10 * yawed["vo"]


# ------------------------------------------------------------------------------ estimation
class FlippedMountNHC(NHCUpdate):
    """Mutant: the rotation's sign flipped (vehicle right taken as (cos d, 0, +sin d))."""

    def measurement(self, ctx):
        m = super().measurement(ctx)
        if m is None or ctx.mount_yaw == 0.0 and self.estimated is None:
            return m
        m = nhc_measurement(ctx.v_vo, ctx.omega_vo, ctx.dt, self.cfg, -ctx.mount_yaw, self.estimated)
        H = m.H.copy()
        if H.shape[1] > MOUNT:
            H[:, MOUNT] *= -1.0  # consistent with the flipped model: d/d delta of e(-delta) . h
        self._last = Measurement(m.z, H, m.R, m.name)
        return self._last


class FlippedJacobianNHC(NHCUpdate):
    """Mutant: the d/d delta column of H with the wrong sign (the innovation right)."""

    def measurement(self, ctx):
        m = super().measurement(ctx)
        if m is not None and m.H.shape[1] > MOUNT:
            m.H[:, MOUNT] *= -1.0
        return m


class UnrotatedNHC(NHCUpdate):
    """Mutant: the innovation of the camera's v_x (no rotation by the estimate), H as it should be."""

    def measurement(self, ctx):
        m = super().measurement(ctx)
        if m is not None and self.estimated is not None:
            m.z = nhc_measurement(ctx.v_vo, ctx.omega_vo, ctx.dt, self.cfg, 0.0).z
        return m


class FlippedMountFilter(VONHCFilter):
    nhc_model = FlippedMountNHC


class FlippedJacobianFilter(VONHCFilter):
    nhc_model = FlippedJacobianNHC


class UnrotatedFilter(VONHCFilter):
    nhc_model = UnrotatedNHC


def estimates(delta: float, seeds, filter_cls: type[VONHCFilter] = VONHCFilter, segments=ROUTE, **noise):
    """Final mount-yaw estimate, its sigma and whether the estimated model was selected, per seed."""
    out = []
    for seed in seeds:
        d = mounted_drive(segments, sy.VONoise(seed=seed, **noise), delta)
        run = run_filter(d.T_ecef_cam0[0], d.motions, config(estimate=True), filter_cls)
        out.append((run.mount_yaw[-1], run.mount_yaw_sigma[-1], bool(run.mount_yaw_selected[-1])))
    return np.array(out)


def test_estimate_converges_and_is_consistent():
    """1 degree, 12 drives with a turn: every estimate within 0.1 degree, the estimated model selected,
    and the errors consistent with the claimed sigma (NEES in the two-sided 99 % chi-square band)."""
    est = estimates(1.0 * DEG, range(12))
    err = est[:, 0] - 1.0 * DEG
    assert np.all(np.abs(err) < 0.1 * DEG), err / DEG
    assert np.all(est[:, 2])
    nees = float(np.mean((err / est[:, 1]) ** 2))
    assert 0.26 < nees < 2.18, nees  # chi2(12)/12 at 0.5 % and 99.5 %


@pytest.mark.parametrize("mutant", [FlippedMountFilter, FlippedJacobianFilter, UnrotatedFilter])
def test_mutants_do_not_converge(mutant):
    est = estimates(1.0 * DEG, range(3), mutant)
    assert np.all(np.abs(est[:, 0] - 1.0 * DEG) > 0.1 * DEG), est[:, 0] / DEG


def test_option_makes_nhc_harmless_on_a_misaligned_camera():
    """1 degree: with the option VO+NHC is no worse than VO (antithetic quadruples of 6 drives with a
    turn), and far better than without it. Expect little more than "no worse": the estimate absorbs
    VO's mean lateral error and with it most of NHC's gain (next tests); measured 0.90-0.95 of VO."""
    r = ensemble_rms(ROUTE, 1.0 * DEG, {"off": config(), "on": config(estimate=True)}, range(6), quadruples=True)
    assert r["on"] <= r["vo"], r
    assert r["off"] > 10 * r["on"], r


@pytest.mark.parametrize("rho", [0.9, -0.9])
def test_aligned_camera_keeps_nhc_gain(rho):
    """No mount yaw: the option leaves NHC's horizontal RMS within 3 % (antithetic quadruples of 4
    straights of 300 m; rho < 0, the sign of a real street scene, gives NHC the smaller gain)."""
    r = ensemble_rms(STRAIGHT, 0.0, {"nhc": config(), "on": config(estimate=True)}, range(4), quadruples=True, rho=rho)
    assert r["nhc"] < 0.9 * r["vo"], r  # there is a gain to keep
    assert r["on"] <= 1.03 * r["nhc"], r


def test_estimating_absorbs_the_mean_vo_lateral_error():
    """Why the estimated mount is used only when the evidence asks for it. Forced on an aligned
    camera, the estimate IS VO's mean lateral-velocity error divided by the speed (to within its own
    sigma), and absorbing that mean costs NHC most of its position gain: the mean lateral error is
    what carries the yaw-rate bias (the heading ramp) that NHC removes through the correlation."""
    forced = config(estimate=True, mount_yaw_min_log_evidence=-np.inf)
    gap, ms = [], {"vo": [], "nhc": [], "forced": []}
    for seed in range(12):
        d = mounted_drive(STRAIGHT, sy.VONoise(seed=seed, rho=0.9), 0.0)
        run = run_filter(d.T_ecef_cam0[0], d.motions, forced)
        vx_err = [-(m.T[0] - t.T[0]) / m.dt for m, t in zip(d.motions[1:], d.true_motions[1:])]  # eq. 6
        gap.append((run.mount_yaw[-1] - np.mean(vx_err) / 10.0) / run.mount_yaw_sigma[-1])
        vo, ms["forced"] = hrms(run, d)[0], ms["forced"] + [hrms(run, d)[1] ** 2]
        ms["vo"].append(vo**2)
        ms["nhc"].append(hrms(run_filter(d.T_ecef_cam0[0], d.motions, config()), d)[1] ** 2)
    assert np.max(np.abs(gap)) < 0.5, gap
    m = {k: float(np.mean(v)) for k, v in ms.items()}
    kept = (m["vo"] - m["forced"]) / (m["vo"] - m["nhc"])  # share of NHC's mean-square gain kept
    assert m["nhc"] < 0.8 * m["vo"] and kept < 0.5, (kept, m)


def test_correlated_vo_lateral_bias_is_read_as_a_mount_yaw():
    """The limit of any VO-only estimate (docs/filter.md): at constant speed a constant VO lateral
    bias b along R_pnp's error structure looks exactly like a mount yaw b / v. The option reads it
    as one (and then no longer removes the yaw-rate bias that comes with it)."""
    b = 0.03  # m/s, about 4 sigma of the VO's v_x per epoch
    est = estimates(0.0, range(3), segments=STRAIGHT, lateral_bias=b)
    assert np.all(est[:, 2])
    assert est[:, 0] == pytest.approx(np.full(3, np.arctan2(b, 10.0)), rel=0.15)


class _UnscaledEvidence(EvidenceSums):
    def log_evidence(self) -> float:
        return 0.0 if self.rows == 0 else self.d_nis / 2.0 - 0.5 * self.d_logdet


class UnscaledEvidenceBank(MountYawBank):
    """Mutant: the evidence taken at R_pnp's word (no rescaling by the innovations' own NIS)."""

    evidence_cls = _UnscaledEvidence


@pytest.mark.parametrize("mutant", [False, True])
def test_overconfident_r_pnp_does_not_make_vo_bias_a_mount(mutant):
    """R_pnp's sigmas 3x too small (as the front end's are on the simulated drives) and a VO lateral
    bias along R_pnp's structure of 0.1 sigma per epoch (1.7 sigma of the 300-epoch mean: not
    significant): the estimated mount is selected on none of 6 drives; the mutant that takes the
    innovations at R_pnp's word selects it on at least half of them. The evidence's rescaling is the
    mechanism under test, so the filter's model-error estimate, which answers an overconfident
    R_pnp in its own way (stereovo/model_error.py; with it on, seed 5 selects the mount at +0.72
    nats), is off here."""
    cfg = config(estimate=True, lateral_sigma=0.002)  # R_pnp, not the pseudo-noise, dominates S
    cfg.filter.adaptive_model_error = False
    selected = []
    for seed in range(6):
        d = mounted_drive(STRAIGHT, sy.VONoise(seed=seed, lateral_bias_sigmas=0.1), 0.0)
        told = [m if m.R_pnp is None else replace(m, R_pnp=m.R_pnp / 9.0) for m in d.motions]
        run = run_filter(d.T_ecef_cam0[0], told, cfg, bank_cls=UnscaledEvidenceBank if mutant else MountYawBank)
        selected.append(bool(run.mount_yaw_selected[-1]))
    assert (sum(selected) >= 3) if mutant else not any(selected), selected


def test_slow_epochs_leave_delta_alone_and_failed_epochs_coast():
    """Below mount_yaw_min_speed NHC does not update delta; a failed VO epoch coasts as without the option."""
    slow = mounted_drive((sy.straight(30, 1.5),), sy.VONoise(seed=1), 1.0 * DEG)
    run = run_filter(slow.T_ecef_cam0[0], slow.motions, config(estimate=True))
    prior = Config().mount_yaw.sigma
    assert run.mount_yaw_sigma[-1] == pytest.approx(prior, rel=1e-6) and run.mount_yaw[-1] == 0.0
    d = mounted_drive(ROUTE, sy.VONoise(seed=2), 1.0 * DEG)
    motions = list(d.motions)
    motions[40] = Motion(index=40, t=motions[40].t, dt=motions[40].dt, status=MotionStatus.RANSAC_FAILED)
    run = run_filter(d.T_ecef_cam0[0], motions, config(estimate=True))
    assert abs(run.mount_yaw[-1] - 1.0 * DEG) < 0.1 * DEG
    assert np.all(np.isfinite(run.T_ecef_cam0_vo_nhc))


# ------------------------------------------------------------------------------ the rendered drive
@pytest.mark.render
@pytest.mark.xdist_group("scenario-misaligned_mount")  # the scenario suite's run of it, on its worker
def test_rendered_misaligned_mount(scenario_run_of):
    """scenarios/misaligned_mount.toml (camera yawed 1 degree left, mount_rpy_deg = [0, 0, 1]):
    the estimate is within 0.2 degree of the truth, and with the option NHC no longer hurts: within
    1 % of VO's horizontal RMS (measured 34.20 against 34.12 mm with the default tracking-chain
    weight, 32.5 against 35.5 mm with the independent-pixel "triangulation" weight), where without
    the option it is 13-20 times VO's. The front end's motions are the scenario suite's (the option
    changes only the filter)."""
    pytest.importorskip("sim.gl", reason="the scenario is simulated with MuJoCo")
    from stereovo.simulated import SCENARIOS

    from stereovo.evaluation import drive_metrics
    from stereovo.geodesy import T_ecef_enu
    from stereovo.pipeline import run, start_state

    sr = scenario_run_of(SCENARIOS / "misaligned_mount.toml")
    ds = sr.dataset
    meta = json.loads(next(ds.root.rglob("sim_meta.json")).read_text())
    true_delta = meta["mount_rpy_deg"][2] * DEG  # yaw about the vehicle's up axis, > 0 = left: ours
    on = config(estimate=True)
    assert on.tracking == sr.config.tracking and on.motion == sr.config.motion  # the same front end
    r_on = run(ds, on, progress=False, motions=sr.result.motions)
    r_off = run(ds, config(), progress=False, motions=r_on.motions)
    ref = ds.reference.T_enu_cam0
    vo = drive_metrics(r_on.T_enu_vo, ref).horizontal_rms_m
    nhc_off = drive_metrics(r_off.T_enu_vo_nhc, ref).horizontal_rms_m
    nhc_on = drive_metrics(r_on.T_enu_vo_nhc, ref).horizontal_rms_m
    ref0, v0, w0 = start_state(ds)
    f = make_filter(T_ecef_enu(ref0.lla0) @ ref0.T_enu_cam0[0], copy.deepcopy(on), v_c0=v0, omega0=w0)
    ep = [f.step(m) for m in r_on.motions[1:]][-1]
    assert abs(ep.mount_yaw - true_delta) < 0.2 * DEG, ep.mount_yaw / DEG
    assert ep.mount_yaw_selected
    assert nhc_off > 2 * vo  # the problem is there ...
    assert nhc_on <= 1.01 * vo, (vo, nhc_off, nhc_on)  # ... and the option removes it
