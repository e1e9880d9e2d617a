"""The frame clock (stereovo.clock): exposure instants from a drive's arrival stamps.

Synthetic drives: exposures evenly spaced with a slow change of rate (a scanner's spin), stamped on
arrival with a random delay; the clock must be nearer the exposures than the stamps, with a mutant
(a window too short to smooth) beside the property. Real drive: on raw 0039 VO's speed error
follows the recorded intervals' deviation at -v / T (the translation per frame does not) and not
the clock's.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereovo.clock import CLOCK_WINDOW, clock_jitter, frame_clock
from stereovo.datasets import open_dataset


def exposures(n: int, period: float, drift: float, phase: float) -> np.ndarray:
    """Evenly spaced exposures whose rate wanders slowly (``drift``: relative amplitude over 20 s)."""
    k = np.arange(n)
    return k * period + drift * period * 20 / (2 * np.pi) * np.sin(2 * np.pi * k * period / 20.0 + phase)


def interval_error(clock: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.diff(clock) - np.diff(truth)) ** 2)))


@settings(max_examples=40, deadline=None)
@given(sigma_ms=st.floats(0.2, 3.0), drift=st.floats(0.0, 2e-3), phase=st.floats(0.0, 6.3), seed=st.integers(0, 2**31 - 1),
       n=st.integers(60, 400))  # fmt: skip
def test_the_clock_is_nearer_the_exposures_than_the_arrival_stamps(sigma_ms, drift, phase, seed, n):
    truth = exposures(n, 0.1033, drift, phase)
    stamps = truth + np.random.default_rng(seed).exponential(sigma_ms * 1e-3, n)  # arrival: always later
    clock = frame_clock(stamps)
    assert np.all(np.diff(clock) > 0) and clock[0] == stamps[0]
    assert interval_error(clock, truth) < 0.2 * interval_error(stamps, truth)
    # the mutant: a three-frame window hardly smooths, and does not pass the same bar
    assert interval_error(frame_clock(stamps, 3), truth) > 0.2 * interval_error(stamps, truth)


def test_a_dropped_frame_splits_the_clock():
    truth = np.delete(exposures(200, 0.1, 1e-3, 0.3), 120)  # frame 120 never arrived: one interval of 0.2 s
    stamps = truth + np.random.default_rng(4).normal(0.0, 1e-3, len(truth))
    clock = frame_clock(stamps)
    assert np.abs(clock - truth - np.mean(clock - truth)).max() < 1.5e-3
    assert np.diff(clock)[119] == pytest.approx(0.2, abs=2e-3)
    # the mutant: one fit across the gap spreads the missing interval over its neighbours
    from scipy.signal import savgol_filter

    across = savgol_filter(stamps, CLOCK_WINDOW, 1, mode="interp")
    assert np.abs(across - truth - np.mean(across - truth)).max() > 10e-3


def test_an_exact_clock_is_kept_bit_for_bit():
    t = np.arange(300) * 0.1
    assert frame_clock(t) is t or np.array_equal(frame_clock(t), t)
    assert np.array_equal(frame_clock(t[:2]), t[:2])  # too short to fit
    j = clock_jitter(t, frame_clock(t))
    assert j["offset_max"] == 0.0 and j["interval_max"] == 0.0


def test_bad_stamps_and_windows_are_refused():
    with pytest.raises(ValueError, match="odd"):
        frame_clock(np.arange(50) * 0.1, 20)
    with pytest.raises(ValueError, match="frame 3"):
        frame_clock(np.array([0.0, 0.1, 0.2, 0.2, 0.4]))


def test_stamps_no_clock_fits_are_a_clear_error_naming_the_drive(tmp_path, monkeypatch):
    """The fit refuses stamps it cannot keep in order (a guard: increasing stamps, which the readers
    check, always fit); a dataset turns that into an error naming the drive and the way out."""
    import stereovo.datasets.base as base
    from stereovo.camera import StereoRig
    from stereovo.errors import DatasetError

    rig = StereoRig(fx=700.0, fy=700.0, u0=600.0, v0=180.0, baseline=0.54, width=1200, height=360)
    t = np.arange(40) * 0.1 + np.random.default_rng(1).normal(0.0, 1e-3, 40)

    def refuse(_):
        raise ValueError("the recorded frame times scatter by more than their own interval; no frame clock fits them")

    monkeypatch.setattr(base, "frame_clock", refuse)
    with pytest.raises(DatasetError, match="no frame clock fits them.*--clock recorded"):
        base.StereoDataset(tmp_path, rig, [tmp_path / "l.png"] * 40, [tmp_path / "r.png"] * 40, t)
    ds = object.__new__(base.StereoDataset)  # the recorded clock needs no fit
    ds.root, ds.recorded_timestamps = tmp_path, t
    assert np.array_equal(ds.use_clock("recorded").timestamps, t)


def test_a_real_drive_is_timed_by_its_clock_and_its_reference_by_its_packets(kitti_raw_drive):
    ds = open_dataset(kitti_raw_drive)
    j = clock_jitter(ds.recorded_timestamps, ds.timestamps)
    assert 0.3e-3 < j["offset_std"] < 3e-3  # KITTI's arrival jitter
    ref_t = ds.reference_timestamps  # the OXTS packets' own instants: the nearest of 100 Hz to each image stamp
    assert np.abs(ref_t - ds.recorded_timestamps).max() < 10e-3 and 1.5e-3 < np.std(ref_t - ds.recorded_timestamps) < 4e-3
    sub = ds.limit(20, 30)  # a cut keeps the whole drive's clock, and the packets' offsets from it
    assert np.allclose(sub.timestamps, ds.timestamps[20:50] - ds.timestamps[20])
    assert np.allclose(sub.reference_timestamps - sub.recorded_timestamps, (ref_t - ds.recorded_timestamps)[20:50])
    assert np.array_equal(ds.use_clock("recorded").timestamps, ds.recorded_timestamps)
    with pytest.raises(Exception, match="unknown clock"):
        ds.use_clock("gps")


def test_on_raw_0039_the_speed_follows_the_clock_not_the_stamps(kitti):
    """The images say the exposures came evenly: VO's translation per frame does not follow the stamps'
    intervals, so its speed over the recorded intervals errs by -v / T per second of their deviation."""
    from bench.vo_real import oxts_rates
    from stereovo.config import Config
    from stereovo.pipeline import run_vo

    drive = kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0039_sync"
    if not drive.is_dir():
        pytest.skip(f"{drive} not found")
    ds = open_dataset(drive)
    motions, _ = run_vo(ds, Config(), progress=False)
    ok = np.array([m.ok for m in motions]) & (np.arange(len(motions)) > 0)
    forward = np.array([-m.T[2] if m.ok else np.nan for m in motions])  # eq. 6: v_c = -T / dt
    v_ref = oxts_rates(ds)[:, 2]
    deviation = np.diff(ds.recorded_timestamps, prepend=np.nan) - np.diff(ds.timestamps, prepend=np.nan)
    T = float(np.median(np.diff(ds.timestamps)))

    def slope_and_spread(t):
        e = forward / np.diff(t, prepend=np.nan) - v_ref
        slope = np.polyfit(deviation[ok], e[ok], 1)[0]
        return slope, float(np.std(e[ok]))

    v = float(np.mean(v_ref[ok]))
    s_rec, sd_rec = slope_and_spread(ds.recorded_timestamps)
    s_clk, sd_clk = slope_and_spread(ds.timestamps)
    assert s_rec == pytest.approx(-v / T, rel=0.25)  # what the stamps' jitter does
    assert abs(s_clk) < 0.2 * v / T  # what is left on the clock
    assert sd_clk < 0.7 * sd_rec
