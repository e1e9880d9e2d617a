"""GNSS (issue 17): the simulated receivers, the stream reader, the position measurement in the
filter, its gate, and the outages; synthetic motions only (stereovo.synthetic), no rendering.

Each property has a mutant beside it that breaks it (a flipped innovation, the gate off, a flipped
NHC), so the test can fail.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.stats
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from sim.gnss import RECEIVERS, GNSSSpec, add_gnss, parse_gnss_table, simulate_receiver
from stereovo.config import Config
from stereovo.datasets.gnss import RECEIVER_NOISE, GNSSFixes, from_reference, read_gnss_folder
from stereovo.errors import DatasetError, StereoVOError
from stereovo.geodesy import ecef_to_lla
from stereovo.gnss import VO_GNSS, VO_NHC_GNSS, GNSSPosition, run_gnss_estimators
from stereovo.outages import outage_metrics
from stereovo.synthetic import VONoise, antithetic_quadruple, make_drive, straight, turn
from stereovo.types import Motion, MotionStatus


# ---- the simulated receivers -----------------------------------------------------------------
def _open_sky(receiver: str, hours: float = 10.0, seed: int = 1):
    t = np.arange(0.0, hours * 3600.0, 1.0)
    z = np.zeros((len(t), 3))
    none = np.zeros(len(t), dtype=bool)
    return simulate_receiver(t, z, RECEIVERS[receiver], seed, none, none)


def test_dgps_has_the_rt3003_cep_and_rtk_its_two_centimetres():
    d = _open_sky("dgps")
    h = np.hypot(d.enu[:, 0], d.enu[:, 1])
    assert np.median(h) == pytest.approx(0.4, rel=0.1)  # CEP: half the fixes within 0.4 m
    r = _open_sky("rtk", 2.0)
    assert np.sqrt(np.mean(np.sum(r.enu[:, :2] ** 2, axis=1))) == pytest.approx(0.0255, rel=0.15)  # 1.8 cm per axis


def test_standard_receiver_wanders_for_about_a_minute_and_jumps():
    s = _open_sky("standard")
    e = s.enu[:, 0][~s.multipath]
    rms_h = math.sqrt(np.mean(np.sum(s.enu[~s.multipath, :2] ** 2, axis=1)))
    assert 2.0 <= rms_h <= 3.0  # 2-3 m
    ac60 = np.corrcoef(e[:-60], e[60:])[0, 1]  # Gauss-Markov part 1.7 of 1.77 m: ~0.92 * e^-1
    assert 0.25 < ac60 < 0.45
    jumps = int(np.sum(np.diff(s.multipath.astype(int)) == 1))
    assert 60 <= jumps <= 180  # one about every five minutes in ten hours


def test_receivers_are_reproducible_from_the_seed_and_outages_cut_without_redrawing():
    t = np.arange(0.0, 600.0, 1.0)
    z = np.zeros((len(t), 3))
    none = np.zeros(len(t), dtype=bool)
    out = (t >= 100) & (t < 160)
    a = simulate_receiver(t, z, RECEIVERS["standard"], 5, none, none)
    b = simulate_receiver(t, z, RECEIVERS["standard"], 5, none, out)
    c = simulate_receiver(t, z, RECEIVERS["standard"], 6, none, none)
    np.testing.assert_array_equal(a.enu[~out], b.enu)
    assert not np.any(np.isin(b.t, t[out]))
    assert not np.allclose(a.enu, c.enu)


def test_a_degraded_canyon_is_noisier_sparser_and_reports_it():
    t = np.arange(0.0, 3600.0, 1.0)
    z = np.zeros((len(t), 3))
    canyon = t >= 1800
    s = simulate_receiver(t, z, RECEIVERS["dgps"], 3, canyon, np.zeros(len(t), dtype=bool), GNSSSpec(degraded_sigma_scale=4.0))
    inside = s.t >= 1800
    assert 0.5 < inside.sum() / 1800 < 0.7  # availability 0.6
    assert s.sigma[inside, 0].min() == pytest.approx(4 * RECEIVERS["dgps"].sigma_h)
    assert s.multipath[inside].sum() > 10 and not s.multipath[~inside].any()


def test_the_estimator_imitates_the_simulator_receivers():
    for name, (wh, gh, wu, gu, tau) in RECEIVER_NOISE.items():
        m = RECEIVERS[name]
        assert (wh, gh, wu, gu, tau) == pytest.approx((m.white_h, m.gm_h, m.white_u, m.gm_u, m.tau))


def test_the_gnss_table_is_checked_naming_the_key():
    err = ValueError
    assert parse_gnss_table({"receiver": "rtk", "outages": [[10, 40]]}, err).outages == ((10.0, 40.0),)
    for bad, key in (({"receiver": "phone"}, "receiver"), ({"outages": [[40, 10]]}, r"outages\[0\]"),
                     ({"rate_hz": 0}, "rate_hz"), ({"tunnel": 1}, "unknown")):  # fmt: skip
        with pytest.raises(ValueError, match=key):
            parse_gnss_table(bad, err)
    with pytest.raises(StereoVOError, match=r"\[gnss\] outages\[0\]"):
        Config.from_dict({"gnss": {"outages": [[5, 5]]}})


# ---- the stream on disk ----------------------------------------------------------------------
def _tiny_drive(tmp_path, n: int = 120):
    """image_00 timestamps and OXTS packets of a car going north at 10 m/s (no images)."""
    drive = tmp_path / "2030_01_01" / "2030_01_01_drive_0001_sync"
    (drive / "image_00").mkdir(parents=True)
    (drive / "oxts" / "data").mkdir(parents=True)
    start = np.datetime64("2030-01-01T12:00:00", "ns")
    stamps = start + (np.arange(n) * 1e8).astype(np.int64).astype("timedelta64[ns]")
    (drive / "image_00" / "timestamps.txt").write_text("".join(str(s).replace("T", " ") + "\n" for s in stamps))
    lat = 49.0 + np.arange(n) * 1.0 / 111_200.0  # ~1 m per frame north
    for k in range(n):
        (drive / "oxts" / "data" / f"{k:010d}.txt").write_text(f"{lat[k]:.12f} 8.4 115.0 " + " ".join(["0"] * 27) + "\n")
    return drive, lat


def test_a_written_stream_reads_back_beside_the_truth(tmp_path):
    drive, lat = _tiny_drive(tmp_path)
    add_gnss(drive, GNSSSpec(receiver="rtk", rate_hz=1.0, outages=((4.0, 7.0),)), seed=2)
    fixes = read_gnss_folder(drive / "gnss")
    assert fixes.t.tolist() == [0.0, 1.0, 2.0, 3.0, 7.0, 8.0, 9.0, 10.0, 11.0]
    assert fixes.outages == [(4.0, 7.0)] and fixes.receiver == "rtk"
    north_err = (fixes.lla[:, 0] - lat[(fixes.t * 10).round().astype(int)]) * 111_200.0
    assert np.abs(north_err).max() < 0.1 and np.abs(north_err).max() > 0  # noisy, at RTK's level
    meta = json.loads((drive / "gnss" / "meta.json").read_text())
    assert "not this" in meta["what"]  # never to be taken for the reference
    rows = (drive / "gnss" / "data.csv").read_text().splitlines()
    (drive / "gnss" / "data.csv").write_text("\n".join(rows[:3] + [rows[3].replace(",rtk", ",nan,rtk")] + rows[4:]) + "\n")
    with pytest.raises(DatasetError, match="row 4"):
        read_gnss_folder(drive / "gnss")


# ---- the filter with GNSS (synthetic motions) --------------------------------------------------
def _fixes_from_truth(drive, receiver: str, outages=(), rate_hz: float = 1.0, seed: int = 0) -> GNSSFixes:
    """A receiver at camera 0 (lever arm zero) on a synthetic drive."""
    t = np.array([m.t for m in drive.motions])
    return from_reference(t, ecef_to_lla(drive.reference.T_ecef_cam0[:, :3, 3]), receiver, list(outages), rate_hz, seed)


def _run(drive, fixes, cfg=None, **kw):
    cfg = cfg or Config()
    v0 = -drive.true_motions[1].T / drive.dt
    return run_gnss_estimators(drive.motions, drive.reference.T_enu_cam0[0], drive.reference.lla0, v0, np.zeros(3), cfg, fixes,
                               np.zeros(3), **kw)  # fmt: skip


def _h(T_enu, drive) -> np.ndarray:
    return np.hypot(*(T_enu[:, :2, 3] - drive.reference.T_enu_cam0[:, :2, 3]).T)


# VO that errs as its R_pnp says (the clean simulated drives), noisy enough to drift ~10 m in 2 minutes.
# (A lateral-velocity bias R_pnp does not know makes the NHC filter's heading overconfident: its GNSS
# fixes are then gated out until gate_reset_s, and it holds only a few metres.)
DRIFTING = VONoise(sigma_px=2.0, seed=4)


class FlippedGNSS(GNSSPosition):
    """Mutant: the innovation with the wrong sign (z = predicted - measured)."""

    def measurement(self, ctx):
        m = super().measurement(ctx)
        return None if m is None else replace(m, z=-m.z)


def test_the_filter_with_gnss_converges_to_the_truth_within_the_receiver_accuracy():
    drive = make_drive([straight(300), turn(np.pi / 2), straight(300), turn(-np.pi / 2), straight(300)], DRIFTING)
    fixes = _fixes_from_truth(drive, "dgps", seed=1)
    run = _run(drive, fixes)
    later = np.array([m.t for m in drive.motions]) > 30.0
    from stereovo.odometry import accumulate

    vo_alone = _h(accumulate(drive.reference.T_enu_cam0[0], drive.motions[1:]), drive)
    sigma_2d = math.sqrt(2) * math.hypot(*RECEIVER_NOISE["dgps"][:2])  # 0.48 m: one fix's 2-D RMS
    assert vo_alone.max() > 5 * sigma_2d  # what GNSS has to correct
    for name in (VO_GNSS, VO_NHC_GNSS):
        e = _h(run.T_enu[name], drive)[later]
        assert math.sqrt(np.mean(e**2)) < sigma_2d, name
        assert run.logs[name].rejected == 0
    flipped = _run(drive, fixes, model_cls=FlippedGNSS)
    assert math.sqrt(np.mean(_h(flipped.T_enu[VO_GNSS], drive)[later] ** 2)) > 3 * sigma_2d


class JumpingFixes:
    """A DGPS stream with a 12 m multipath jump for 6 s at t = 60 s that the receiver does not report."""

    @staticmethod
    def make(drive) -> GNSSFixes:
        f = _fixes_from_truth(drive, "dgps", seed=2)
        jump = (f.t >= 60.0) & (f.t < 66.0)
        lla = f.lla.copy()
        lla[jump, 1] += 12.0 / (111_320.0 * math.cos(math.radians(lla[0, 0])))  # 12 m east
        return replace(f, lla=lla), jump


def test_a_multipath_jump_is_rejected_by_the_gate_and_the_mutant_lets_it_in():
    drive = make_drive([straight(1000)], DRIFTING)
    fixes, jump = JumpingFixes.make(drive)
    t = np.array([m.t for m in drive.motions])
    at_jump = (t >= 60.0) & (t < 67.0)
    gated = _run(drive, fixes)
    assert gated.logs[VO_GNSS].rejected == int(jump.sum()) == 6
    assert _h(gated.T_enu[VO_GNSS], drive)[at_jump].max() < 1.0
    cfg = Config()
    cfg.gnss.gate = False
    open_gate = _run(drive, fixes, cfg)
    assert open_gate.logs[VO_GNSS].rejected == 0
    assert _h(open_gate.T_enu[VO_GNSS], drive)[at_jump].max() > 4.0


def test_gnss_only_with_vo_off_fails_loudly():
    drive = make_drive([straight(200)], VONoise(seed=1))
    off = [drive.motions[0]] + [Motion(m.index, m.t, m.dt, status=MotionStatus.FEW_FEATURES, message="VO off") for m in drive.motions[1:]]
    with pytest.raises(StereoVOError, match="needs the VO motions"):
        run_gnss_estimators(off, drive.reference.T_enu_cam0[0], drive.reference.lla0, np.zeros(3), np.zeros(3), Config(),
                            _fixes_from_truth(drive, "rtk"), np.zeros(3))  # fmt: skip


# ---- an outage on a straight: VO+NHC drifts no more than VO (property, with a mutant) ----------
OUTAGE_START = 20.0  # s of GNSS before the outage, which lasts to the end of the straight


def _exact_fixes(drive, outages) -> GNSSFixes:
    """Fixes at the true position with an RTK receiver's reported sigmas: no GNSS noise, so that the
    error at the outage's start comes from VO's noise alone and the antithetic quadruple cancels it
    exactly (GNSS noise, the same in all four runs, would not cancel)."""
    f = _fixes_from_truth(drive, "rtk", outages)
    t = np.array([m.t for m in drive.motions])
    k = np.searchsorted(t, f.t)
    return replace(f, lla=ecef_to_lla(drive.reference.T_ecef_cam0[k, :3, 3]))


OUTAGE_DRAWS = 6  # independent VO noise draws per example, each an antithetic quadruple
#: one-sided 99.9 % point of Student's t with OUTAGE_DRAWS - 1 degrees of freedom (scipy.stats.t.ppf)
T_CRIT = float(scipy.stats.t.ppf(0.999, OUTAGE_DRAWS - 1))


def outage_drifts(p: dict, filter_cls=None) -> tuple[np.ndarray, np.ndarray]:
    """Mean-square horizontal drift over the outage (the error's change since the last fix), of
    VO+GNSS and VO+NHC+GNSS, one value per noise draw (OUTAGE_DRAWS draws, each the mean over its
    antithetic quadruple: tests/test_nhc_properties.py explains it)."""
    ms = {VO_GNSS: [], VO_NHC_GNSS: []}
    for draw in range(OUTAGE_DRAWS):
        noise = VONoise(sigma_px=p["sigma_px"], rho=p["rho"], lateral_bias_sigmas=p["bias"],
                        seed=(p["seed"] + draw) % 2**32)  # fmt: skip
        quad = {name: [] for name in ms}
        for n in antithetic_quadruple(noise):
            d = make_drive([straight(p["length"], p["speed"])], n)
            t = np.array([m.t for m in d.motions])
            run = _run(d, _exact_fixes(d, [(OUTAGE_START, t[-1] + 1.0)]), filter_cls=filter_cls)
            inside = np.flatnonzero(t >= OUTAGE_START)
            k0 = inside[0] - 1  # the epoch of the last fix
            for name in ms:  # the drift: the horizontal error vector's change since the last fix
                e = run.T_enu[name][:, :2, 3] - d.reference.T_enu_cam0[:, :2, 3]
                quad[name].append(np.mean(np.sum((e[inside] - e[k0]) ** 2, axis=1)))
        for name in ms:
            ms[name].append(np.mean(quad[name]))
    return np.array(ms[VO_GNSS]), np.array(ms[VO_NHC_GNSS])


def nhc_drifts_more(p: dict, filter_cls=None) -> tuple[bool, str]:
    """Whether VO+NHC drifts more than VO, by a one-sided t-test at 99.9 % (t > T_CRIT) on the
    draws' log ratios of RMS drift, log(drift_nhc / drift_vo), and the figures. The claim is about
    what to expect: an exactly modelled extra measurement cannot raise the filter's mean-square
    error, but one sample can come out above it where NHC has little to correct (no lateral bias,
    no correlation: one example of 6 draws gave 1.004 x VO's RMS drift, its draws' ratios 0.81-1.04,
    whose drifts spread over a factor of 7). Comparing the draws' means alone fails there; the test
    weighs the ratio against the draws' own spread, and per draw, so that a draw that drifts far does
    not drown the others. The mutant (NHC's innovation flipped) drifts more where NHC has a lateral
    bias to remove through the correlation (a 2-sigma bias, rho 0.5: every draw 1.7-2.2 x, t = 16;
    with |rho| 0.3 or less its effect is within the draws' spread)."""
    vo, nhc = outage_drifts(p, filter_cls)
    r = 0.5 * np.log(nhc / vo)  # log of the RMS-drift ratio of each draw
    with np.errstate(divide="ignore", invalid="ignore"):
        t = float(np.mean(r) / (np.std(r, ddof=1) / np.sqrt(len(r))))
    if not np.isfinite(t):
        t = np.inf if np.mean(r) > 0 else -np.inf
    info = (f"RMS drift VO {np.sqrt(vo.mean()):.4f} m, VO+NHC {np.sqrt(nhc.mean()):.4f} m, draws' ratios "
            f"{np.exp(r).min():.3f}-{np.exp(r).max():.3f}, t = {t:.2f} (limit {T_CRIT:.2f})")  # fmt: skip
    return t > T_CRIT, info


OUTAGE_CASES = st.fixed_dictionaries({
    "speed": st.floats(6.0, 15.0),
    "length": st.floats(0.0, 1.0),  # mapped to 25-45 s of driving below
    "sigma_px": st.floats(0.5, 2.0),
    "rho": st.floats(-0.9, 0.9),
    "bias": st.one_of(st.just(0.0), st.floats(-4.0, 4.0)),
    "seed": st.integers(0, 2**31 - 1),
}).map(lambda p: {**p, "length": p["speed"] * (OUTAGE_START + 5.0 + 20.0 * p["length"])})  # fmt: skip


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None,
          phases=[Phase.explicit, Phase.generate])  # no shrinking: one example costs seconds
@given(OUTAGE_CASES)
def test_in_an_outage_on_a_straight_vo_nhc_drifts_no_more_than_vo(p):
    more, info = nhc_drifts_more(p)
    assert not more, info


def test_the_outage_property_catches_a_flipped_nhc(flipped_nhc_filter):
    """The mutant (the NHC innovation with the wrong sign, tests/conftest.py) breaks the property on
    some straight with a lateral bias and a correlation to reach it through (hypothesis finds one)."""
    def broken(p: dict) -> bool:
        return nhc_drifts_more(p, flipped_nhc_filter)[0]

    found = find(OUTAGE_CASES.filter(lambda p: abs(p["bias"]) > 1.0 and abs(p["rho"]) > 0.4), broken,
                 settings=settings(max_examples=10, deadline=None, database=None, phases=[Phase.generate]))  # fmt: skip
    assert found is not None


def test_outage_metrics_measure_each_window():
    drive = make_drive([straight(300), turn(np.pi / 2), straight(300)], VONoise(seed=3))
    t = np.array([m.t for m in drive.motions])
    T_ref = drive.reference.T_enu_cam0
    off = T_ref.copy()
    off[:, 0, 3] += np.clip(t - 10.0, 0, None) * 0.1  # an estimate drifting east from t = 10 s
    rows = outage_metrics(t, T_ref, {"x": off}, [(10.0, 20.0), (30.0, 52.0)])
    assert rows[0]["duration_s"] == pytest.approx(9.9) and rows[0]["distance_m"] == pytest.approx(99.0, rel=1e-3)
    assert rows[0]["estimators"]["x"]["error_end_m"] == pytest.approx(0.99) and rows[0]["mostly_straight"]
    assert rows[1]["turning_deg"] == pytest.approx(90.0, abs=1.0) and not rows[1]["mostly_straight"]


def test_the_gnss_table_leaves_the_render_fingerprint_alone(tmp_path):
    """Cached drives stay valid: a [gnss] edit re-draws the stream, it renders nothing."""
    from sim.scenario import load_scenario

    base = '[route]\nsegments = [ { straight = 50 } ]\n'
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(base)
    b.write_text(base + '[gnss]\nreceiver = "standard"\noutages = [[1, 2]]\n')
    sa, sb = load_scenario(a), load_scenario(b)
    assert sb.gnss is not None and sb.gnss.receiver == "standard" and sa.gnss is None
    sb.name = sa.name
    assert sa.fingerprint() == sb.fingerprint()


def test_a_run_with_gnss_needs_a_stream_and_says_where_to_get_one(tmp_path):
    from types import SimpleNamespace

    from stereovo.gnss import drive_fixes

    cfg = Config.from_dict({"gnss": {"enabled": True}})
    bare = SimpleNamespace(root=tmp_path, gnss=None, oxts=None, timestamps=np.arange(5) * 0.1)
    with pytest.raises(StereoVOError, match="no gnss/ folder.*from_reference"):
        drive_fixes(bare, cfg)
    odometry = Config.from_dict({"gnss": {"enabled": True, "from_reference": "dgps"}})
    with pytest.raises(StereoVOError, match="OXTS record"):
        drive_fixes(bare, odometry)
    lla = np.column_stack([49.0 + np.arange(50) * 1e-5, np.full(50, 8.4), np.full(50, 115.0)])
    raw = SimpleNamespace(root=tmp_path, gnss=None, oxts=np.column_stack([lla, np.zeros((50, 27))]), timestamps=np.arange(50) * 0.1)
    made = drive_fixes(raw, Config.from_dict({"gnss": {"enabled": True, "from_reference": "dgps", "outages": [[1.5, 3.5]]}}))
    assert made.t.tolist() == [0.0, 1.0, 4.0] and made.outages == [(1.5, 3.5)] and "reference" in made.source
