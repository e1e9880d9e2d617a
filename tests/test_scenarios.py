"""The scenario suite: every scenario in scenarios/ with an [expectations] table, simulated once per
session at full size (cached), estimated with VO alone and with VO+NHC, judged against exact truth.

A new scenario is a new file: its [expectations] say what the estimators must reach there, e.g.

    [expectations]
    vo_max_rel_error_pct = 0.5      # relative horizontal error of VO alone at most this
    vo_nhc_max_rel_error_pct = 0.3  # ... and of VO+NHC
    nhc_gain_min = 1.2              # VO hRMS / VO+NHC hRMS at least this (NHC must help)
    nhc_gain_max = 0.9              # ... at most this (NHC must hurt: a broken assumption)
    nhc_valid = true                # NHC's assumption holds (checked on every straight segment)
    straight_segments_known_issue = "..."  # a known failure of the straight-segment property (strict xfail)
    suite = "default"               # or "slow": the long routes, run with -m slow / the benchmark

    [expectations.nhc_verdict]      # where one drive cannot decide: a campaign's verdict per realism
    campaign = "nhc_gain"           # profile (tests/test_campaign_verdicts.py checks it)
    clean = "no detectable effect"  # helps / hurts / no detectable effect

Long scenarios are marked slow (``pytest -m slow``); the default run holds the short ones.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereovo import simulated

pytestmark = pytest.mark.render

SHORT = simulated.suite_scenarios(slow=False)
LONG = simulated.suite_scenarios(slow=True)

def scenario_group(stem: str):
    """The tests of one scenario run on one pytest-xdist worker, the scenarios spread over the
    workers (tests/conftest.py: every other test is grouped by its file)."""
    return pytest.mark.xdist_group(f"scenario-{stem}")


PARAMS = [pytest.param(p, id=p.stem, marks=scenario_group(p.stem)) for p in SHORT] + [
    pytest.param(p, id=p.stem, marks=[pytest.mark.slow, scenario_group(p.stem)]) for p in LONG
]

#: shortest straight segment the property is checked on (frames; 3 s at 10 Hz)
MIN_SEGMENT = 30


@pytest.fixture(params=PARAMS)
def scenario_run(request, scenario_run_of) -> simulated.ScenarioRun:
    return scenario_run_of(request.param)


def test_no_epoch_is_flagged(scenario_run):
    assert not scenario_run.result.flagged, [m.message for m in scenario_run.result.flagged[:3]]


def test_accuracy_expectations(scenario_run):
    sr, exp = scenario_run, scenario_run.expectations
    vo, nhc = sr.metrics["vo"], sr.metrics["vo_nhc"]
    gain = vo.horizontal_rms_m / nhc.horizontal_rms_m
    checked = 0
    if "vo_max_rel_error_pct" in exp:
        assert vo.relative_horizontal_error_pct <= exp["vo_max_rel_error_pct"], vo
        checked += 1
    if "vo_nhc_max_rel_error_pct" in exp:
        assert nhc.relative_horizontal_error_pct <= exp["vo_nhc_max_rel_error_pct"], nhc
        checked += 1
    if "nhc_gain_min" in exp:
        assert gain >= exp["nhc_gain_min"], f"NHC gain {gain:.2f} < {exp['nhc_gain_min']}"
        checked += 1
    if "nhc_gain_max" in exp:
        assert gain <= exp["nhc_gain_max"], f"NHC gain {gain:.2f} > {exp['nhc_gain_max']}: it should hurt here"
        checked += 1
    assert checked, f"{sr.name}: [expectations] names no accuracy bound"


#: How much worse than VO alone a straight segment may come out with NHC. On one realisation of the
#: VO noise the strict "never worse" is no property of any estimator (docs/filter.md: it fails for
#: 15-35 % of single synthetic runs even for the optimal correction); it is tested strictly, in
#: expectation, on synthetic drives (tests/test_nhc_properties.py). On rendered drives the mechanism
#: is checked strictly per segment (next test) and the horizontal RMS to this margin, which a filter
#: with a broken NHC exceeds many times over (test_mutation_flipped_nhc_breaks_the_straight_property).
STRAIGHT_MARGIN = 0.25


def straight_segments(sr: simulated.ScenarioRun) -> list[simulated.Segment]:
    return [s for s in sr.segments() if s.label == "straight" and s.last - s.first >= MIN_SEGMENT]


def straight_violations(sr: simulated.ScenarioRun, filter_cls=None) -> list[str]:
    out = []
    for seg in straight_segments(sr):
        rms_vo, rms_nhc = simulated.segment_rms(sr, seg, filter_cls)
        if rms_nhc > (1 + STRAIGHT_MARGIN) * rms_vo:
            out.append(f"frames {seg.first}-{seg.last}: VO+NHC {rms_nhc:.4f} m > {1 + STRAIGHT_MARGIN:.2f} x VO {rms_vo:.4f} m")
    return out


def test_nhc_does_not_make_straight_segments_worse(scenario_run, request):
    sr = scenario_run
    known = sr.expectations.get("straight_segments_known_issue")
    if known:
        request.applymarker(pytest.mark.xfail(strict=True, reason=f"{sr.name}: {known}"))
    if not sr.expectations.get("nhc_valid", True):
        pytest.skip(f"{sr.name}: NHC's assumption is broken on purpose (see test_accuracy_expectations)")
    assert straight_segments(sr), f"{sr.name} has no straight segment of {MIN_SEGMENT} frames"
    assert not straight_violations(sr)


@scenario_group("straight_200m")
def test_mutation_flipped_nhc_breaks_the_straight_property(scenario_run_of, flipped_nhc_filter):
    """The property above can fail: with the NHC innovation's sign flipped it does, on a plain straight."""

    path = next((p for p in SHORT if p.stem == "straight_200m"), None)
    if path is None:
        pytest.skip("scenarios/straight_200m.toml has no [expectations]")
    assert straight_violations(scenario_run_of(path), flipped_nhc_filter)


def test_nhc_corrects_lateral_velocity_and_yaw_rate_on_straight_segments(scenario_run):
    """The mechanism, epoch by epoch: where NHC was applied on a straight, the filter's v_x and
    omega_y are closer to the truth than VO's (RMS over the segment). This holds per segment with
    certainty where the horizontal RMS above is a single noisy realisation."""
    sr = scenario_run
    if not sr.expectations.get("nhc_valid", True):
        pytest.skip(f"{sr.name}: NHC's assumption is broken on purpose")
    err = sr.rate_errors()
    for seg in (s for s in sr.segments() if s.label == "straight" and s.last - s.first >= MIN_SEGMENT):
        sel = np.zeros(len(err["vx_vo"]), bool)
        sel[seg.first + 1 : seg.last + 1] = True
        sel &= sr.result.nhc_applied & np.isfinite(err["vx_vo"])
        if sel.sum() < MIN_SEGMENT // 2:
            continue

        def rms(x):
            return float(np.sqrt(np.mean(x[sel] ** 2)))

        assert rms(err["vx_nhc"]) < rms(err["vx_vo"]), f"frames {seg.first}-{seg.last}: v_x error not reduced"
        assert rms(err["wy_nhc"]) < rms(err["wy_vo"]), f"frames {seg.first}-{seg.last}: omega_y error not reduced"


def test_gate_switches_nhc_off_in_turns(scenario_run):
    """Wherever the true yaw rate is clearly above the gate's threshold, NHC was not applied; and on
    straights with a clearly small yaw rate it was (so the gate is not simply always shut)."""
    sr = scenario_run
    thr = sr.config.nhc.yaw_rate_threshold
    yaw_rate = np.abs(sr.vehicle["yaw_rate"])
    applied = sr.result.nhc_applied
    turning = yaw_rate > 1.5 * thr
    turning[0] = False
    if turning.any():
        assert not applied[turning].any(), f"NHC applied at {np.flatnonzero(applied & turning)[:5]} while turning"
    calm = (yaw_rate < 0.5 * thr) & (sr.vehicle["v_forward"] > 1.0)
    calm[0] = False
    if sr.config.nhc.enabled and calm.any():
        assert applied[calm].mean() > 0.9
