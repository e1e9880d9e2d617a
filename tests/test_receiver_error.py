"""The GNSS receiver's slowly varying error as Gauss-Markov states (``[gnss] receiver_error``;
stereovo/gnss.py ReceiverError on stereovo/ekf.py ExtraStates).

A DGPS fix errs mostly by a slowly varying offset (0.33 m per axis, tens of seconds of correlation
time): a filter that takes it as white noise must explain an offset it cannot move by turning the
heading, and rejects the fixes it cannot reach. With the states the offset is the receiver's; the
mutant keeps the states but lets no fix see them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymap3d import enu2geodetic

import stereovo.gnss as gnss
from stereovo.config import Config, GNSSConfig
from stereovo.datasets.gnss import from_reference
from stereovo.ekf import DIM_X, AugmentedErrorStateEKF, ExtraStates
from stereovo.errors import StereoVOError
from stereovo.filter import make_filter
from stereovo.synthetic import VONoise, make_drive, straight


def test_gauss_markov_states_decay_to_their_steady_state_and_random_walks_grow():
    cfg = GNSSConfig(receiver_error=True, receiver_error_sigma=0.4, receiver_error_tau=20.0)
    gm, rw = gnss.ReceiverError(cfg), ExtraStates([1e-6], [1e-8])
    ekf = AugmentedErrorStateEKF(Config().filter, [gm, rw])
    assert gm.cols == slice(DIM_X, DIM_X + 3) and rw.cols == slice(DIM_X + 3, DIM_X + 4)
    gm.value = np.array([1.0, -2.0, 0.5])
    ekf.add_process_noise(0.1)
    assert gm.value == pytest.approx(np.array([1.0, -2.0, 0.5]) * math.exp(-0.1 / 20.0))
    for _ in range(3000):  # 300 s, 15 correlation times
        ekf.add_process_noise(0.1)
    P = ekf.P
    assert np.diag(P)[gm.cols] == pytest.approx([0.16] * 3, rel=1e-6)  # sigma^2 whatever it started at
    assert P[rw.cols, rw.cols][0, 0] == pytest.approx(1e-6 + 1e-8 * 300.1, rel=1e-9)  # q dt, summed


def offset_run(receiver_error: bool, block_cls=None):
    """An 800 m straight; RTK-quality fixes (2 cm) of a track 0.44 m from the truth: the receiver's
    slowly varying error at its size, which the reported sigmas do not include."""
    drive = make_drive([straight(800.0, 10.0)], VONoise(seed=2))
    t = np.array([m.t for m in drive.motions])
    lla0 = drive.reference.lla0
    enu = drive.reference.T_enu_cam0[:, :3, 3] + np.array([0.3, -0.3, 0.1])
    lla = np.stack(enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lla0[0], lla0[1], lla0[2]), axis=1)
    cfg = Config()
    cfg.gnss.receiver_error = receiver_error
    model = gnss.GNSSPosition(from_reference(t, lla, "rtk", [], 1.0, 4), np.zeros(3), cfg.gnss)
    if block_cls is not None:
        model.extra_states = (block_cls(cfg.gnss),)
    flt = make_filter(drive.T_ecef_cam0[0], cfg, -drive.true_motions[1].T / drive.dt, np.zeros(3), extra_measurements=(model,))
    for m in drive.motions[1:]:
        ep = flt.step(m)
    return model.log, flt.ekf, ep


def test_an_offset_within_the_receivers_accuracy_is_the_receivers_not_an_outlier():
    log_off, _, _ = offset_run(False)
    log_on, ekf, _ = offset_run(True)
    assert log_off.rejected > 0  # as white noise the offset fails the gate ...
    assert log_on.rejected == 0  # ... as the receiver's error it does not
    e = ekf.block("gnss_receiver_error").value
    assert np.linalg.norm(e) > 0.2, e  # m: the states carry (part of) the 0.44 m


def test_mutation_states_no_fix_sees_are_no_help():
    class Unseen(gnss.ReceiverError):
        def observe(self, m):
            return m

    log, ekf, _ = offset_run(True, Unseen)
    assert log.rejected > 0
    assert not np.any(ekf.block("gnss_receiver_error").value)


def test_the_fix_noise_left_is_the_reported_less_the_states_share():
    cfg = GNSSConfig(receiver_error=True, receiver_error_sigma=0.3)
    lla = np.array([49.0, 8.4, 110.0])
    R = gnss.fix_covariance(lla, np.array([0.5, 0.5, 0.2]), cfg)
    assert np.trace(R) == pytest.approx(2 * (0.25 - 0.09) + cfg.min_sigma**2)  # vertical 0.2 < 0.3: floored


def test_the_mount_yaw_bank_refuses_the_states_by_name():
    cfg = Config()
    cfg.mount_yaw.estimate = True
    cfg.gnss.receiver_error = True
    drive = make_drive([straight(50.0)], VONoise(seed=1))
    t = np.array([m.t for m in drive.motions])
    from stereovo.geodesy import ecef_to_lla

    model = gnss.GNSSPosition(from_reference(t, ecef_to_lla(drive.reference.T_ecef_cam0[:, :3, 3]), "dgps", [], 1.0, 1), np.zeros(3), cfg.gnss)
    with pytest.raises(StereoVOError, match="receiver_error"):
        make_filter(drive.T_ecef_cam0[0], cfg, extra_measurements=(model,))
