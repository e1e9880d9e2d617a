"""VO's angular-rate bias as error states (``[filter] estimate_vo_rate_bias``; stereovo/vo_rate_bias.py).

On a synthetic drive whose VO yaw rate runs 1 mrad/s off, GNSS fixes before an outage must teach the
filter the bias, and the outage must then end with less than half the error of the filter without
the states. The mutant sees the bias in the VO update with the wrong sign. Without an absolute
measurement the states must change nothing that matters.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import stereovo.vo_rate_bias as vrb
from stereovo.config import Config
from stereovo.datasets.gnss import from_reference
from stereovo.ekf import RATE
from stereovo.errors import StereoVOError
from stereovo.filter import run_filter
from stereovo.geodesy import ecef_to_lla
from stereovo.gnss import VO_NHC_GNSS, run_gnss_estimators
from stereovo.mechanisation import omega_from_euler
from stereovo.synthetic import VONoise, make_drive, straight, turn, to_enu

BIAS = 0.001  # rad/s on VO's yaw rate (camera y axis)
OUTAGE = (70.0, 130.0)


def biased_drive():
    drive = make_drive([straight(400), turn(np.pi / 2), straight(600), turn(-np.pi / 2), straight(400)], VONoise(seed=5))
    motions = [drive.motions[0]] + [replace(m, angles=m.angles - np.array([0.0, BIAS * m.dt, 0.0])) for m in drive.motions[1:]]
    return replace(drive, motions=motions)


def imposed_bias(drive) -> np.ndarray:
    """The mean of VO's rate minus the true rate (what the states should learn)."""
    d = [omega_from_euler(m.angles, m.dt) - omega_from_euler(t.angles, t.dt) for m, t in zip(drive.motions[1:], drive.true_motions[1:])]
    return np.mean(d, axis=0)


def run(drive, estimate: bool):
    cfg = Config()
    cfg.filter.estimate_vo_rate_bias = estimate
    t = np.array([m.t for m in drive.motions])
    fixes = from_reference(t, ecef_to_lla(drive.reference.T_ecef_cam0[:, :3, 3]), "dgps", [list(OUTAGE)], 1.0, 3)
    v0 = -drive.true_motions[1].T / drive.dt
    r = run_gnss_estimators(drive.motions, drive.reference.T_enu_cam0[0], drive.reference.lla0, v0, np.zeros(3), cfg,
                            fixes, np.zeros(3))  # fmt: skip
    T = r.T_enu[VO_NHC_GNSS]
    err = np.hypot(*(T[:, :2, 3] - drive.reference.T_enu_cam0[:, :2, 3]).T)
    end = int(np.searchsorted(t, OUTAGE[1])) - 1
    return err[end]


def test_gnss_before_an_outage_teaches_the_bias_and_the_outage_drifts_less():
    drive = biased_drive()
    assert imposed_bias(drive)[1] == pytest.approx(BIAS, rel=0.05)  # the drive is what it says
    without = run(drive, False)
    with_states = run(drive, True)
    assert without > 2.0  # m: 60 s, 600 m with a 1 mrad/s heading drift
    assert with_states < 0.5 * without, (with_states, without)


def test_the_bias_learned_is_the_imposed_one():
    drive = biased_drive()
    cfg = Config()
    cfg.filter.estimate_vo_rate_bias = True
    from stereovo.filter import make_filter
    from stereovo.gnss import GNSSPosition

    t = np.array([m.t for m in drive.motions])
    fixes = from_reference(t, ecef_to_lla(drive.reference.T_ecef_cam0[:, :3, 3]), "dgps", [list(OUTAGE)], 1.0, 3)
    flt = make_filter(drive.T_ecef_cam0[0], cfg, -drive.true_motions[1].T / drive.dt, np.zeros(3),
                      extra_measurements=(GNSSPosition(fixes, np.zeros(3), cfg.gnss),))  # fmt: skip
    b = None
    for m in drive.motions[1:]:
        ep = flt.step(m)
        if m.t <= OUTAGE[0]:
            b = ep.vo_rate_bias
    assert b[1] == pytest.approx(BIAS, abs=0.3 * BIAS), b


def test_mutation_the_bias_seen_with_the_wrong_sign_does_not_help(monkeypatch):
    drive = biased_drive()
    without = run(drive, False)

    class Flipped(vrb.VORateBias):
        def observe(self, m):
            if m.name == "vo":
                m.H[:, self.cols] = -m.H[:, RATE][:, self.axes]
            return m

    monkeypatch.setattr(vrb, "VORateBias", Flipped)
    flipped = run(drive, True)
    assert flipped > 0.5 * without, (flipped, without)


def test_without_an_absolute_measurement_the_states_change_almost_nothing():
    drive = biased_drive()
    out = {}
    for estimate in (False, True):
        cfg = Config()
        cfg.filter.estimate_vo_rate_bias = estimate
        out[estimate] = run_filter(drive.T_ecef_cam0[0], drive.motions, cfg).T_ecef_cam0_vo_nhc
    d = np.linalg.norm(to_enu(out[True], drive.reference.lla0)[:, :3, 3] - to_enu(out[False], drive.reference.lla0)[:, :3, 3], axis=1)
    assert d.max() < 0.05, d.max()  # m over 1.9 km


def test_a_combination_it_cannot_serve_is_refused_by_name():
    cfg = Config()
    cfg.filter.estimate_vo_rate_bias = True
    cfg.mount_yaw.estimate = True
    drive = make_drive([straight(50)], VONoise(seed=1))
    with pytest.raises(StereoVOError, match="estimate_vo_rate_bias"):
        run_filter(drive.T_ecef_cam0[0], drive.motions, cfg)


@pytest.mark.parametrize("axes, estimated", [("yaw", (1,)), ("pitch_yaw", (0, 1)), ("all", (0, 1, 2))])
def test_the_axes_chosen_are_the_only_rates_corrected(axes, estimated):
    """``vo_rate_bias_axes``: one bias state per chosen rate axis; the others keep VO's rate as it is
    (a roll-rate bias, which a fix sees only through the lever arm, is left out by default)."""
    drive = biased_drive()
    cfg = Config()
    cfg.filter.estimate_vo_rate_bias = True
    cfg.filter.vo_rate_bias_axes = axes
    from stereovo.filter import make_filter
    from stereovo.gnss import GNSSPosition

    t = np.array([m.t for m in drive.motions])
    fixes = from_reference(t, ecef_to_lla(drive.reference.T_ecef_cam0[:, :3, 3]), "dgps", [list(OUTAGE)], 1.0, 3)
    flt = make_filter(drive.T_ecef_cam0[0], cfg, -drive.true_motions[1].T / drive.dt, np.zeros(3),
                      extra_measurements=(GNSSPosition(fixes, np.zeros(3), cfg.gnss),))  # fmt: skip
    assert flt.ekf.kf.x.shape[0] == 12 + len(estimated)
    for m in drive.motions[1:]:
        ep = flt.step(m)
        if m.t > OUTAGE[0]:
            break
    b = ep.vo_rate_bias
    assert b[1] == pytest.approx(BIAS, abs=0.3 * BIAS), b  # the yaw rate's bias, learned on every choice
    for axis in {0, 1, 2} - set(estimated):
        assert b[axis] == 0.0, b


def test_an_unknown_axes_choice_is_refused_by_name():
    with pytest.raises(StereoVOError, match="vo_rate_bias_axes"):
        Config.from_dict({"filter": {"vo_rate_bias_axes": "roll"}})
