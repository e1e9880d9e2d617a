"""Property tests of NHC over generated drives (hypothesis), with mutation tests beside them.

The comparison statistic. On one noise realisation, "NHC never increases horizontal RMS" is not
a property of ANY estimator, the optimal one included: NHC removes the part of the VO error it can
observe (lateral-velocity error and the yaw-rate error correlated with it) and keeps the rest, and
in a given realisation the two parts may happen to cancel, so removing one shows the other (on a
300 m straight, 15-35 % of single runs come out worse). What is true is the mean-square statement,
and each example measures it with antithetic variates: the four runs of one noise draw with the
observable part and the rest each negated (``stereovo.synthetic.antithetic_quadruple``; the
distribution is unchanged). Their cross terms cancel exactly, so within the linear regime the
inequality holds for every example, and only a real fault can break it.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from stereovo.config import Config
from stereovo.filter import VONHCFilter, run_filter
from stereovo.geometry import inv_T
from stereovo.synthetic import VONoise, antithetic_quadruple, horizontal_errors, make_drive, rms, straight, turn

SETTINGS = settings(max_examples=24, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
SEARCH = settings(max_examples=40, deadline=None, database=None, phases=[Phase.generate])


def signed(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.tuples(st.floats(lo, hi), st.sampled_from([-1.0, 1.0])).map(lambda t: t[0] * t[1])


def segments(bias: st.SearchStrategy[float]) -> st.SearchStrategy[dict]:
    """A straight segment and how the VO errs on it."""
    return st.fixed_dictionaries({
        "length": st.floats(150.0, 450.0),  # m
        "speed": st.floats(5.0, 20.0),  # m/s
        "sigma_px": st.floats(0.5, 2.0),  # noise level of the fit (scales R_pnp)
        "rho": st.floats(-0.95, 0.95),  # corr(v_x, omega_y) of the VO errors
        "bias": bias,  # lateral-velocity bias in units of the VO's v_x sigma (along its error structure)
        "seed": st.integers(0, 2**31 - 1),
    })  # fmt: skip


ANY_SEGMENT = segments(st.one_of(st.just(0.0), signed(0.5, 6.0)))
BIASED_SEGMENT = segments(signed(3.0, 6.0))  # a bias that dominates the VO's noise-driven drift


def quadruple_rms(p: dict, cfg: Config | None = None, filter_cls: type[VONHCFilter] = VONHCFilter) -> tuple[float, float]:
    """Horizontal RMS (m) of VO alone and of VO+NHC over the antithetic quadruple of one segment."""
    noise = VONoise(sigma_px=p["sigma_px"], rho=p["rho"], lateral_bias_sigmas=p["bias"], seed=p["seed"])
    vo, nhc = [], []
    for n in antithetic_quadruple(noise):
        d = make_drive([straight(p["length"], p["speed"])], n)
        run = run_filter(d.T_ecef_cam0[0], d.motions, cfg, filter_cls)
        vo.append(rms(horizontal_errors(run.T_ecef_cam0_vo, d.reference)) ** 2)
        nhc.append(rms(horizontal_errors(run.T_ecef_cam0_vo_nhc, d.reference)) ** 2)
    return float(np.sqrt(np.mean(vo))), float(np.sqrt(np.mean(nhc)))


def never_increases(p: dict, filter_cls: type[VONHCFilter] = VONHCFilter, cfg: Config | None = None) -> bool:
    vo, nhc = quadruple_rms(p, cfg, filter_cls)
    return nhc <= vo


def cuts_by_a_third(p: dict, cfg: Config | None = None) -> bool:
    vo, nhc = quadruple_rms(p, cfg)
    return nhc <= (2.0 / 3.0) * vo


# ------------------------------------------------------------------ the properties
@SETTINGS
@given(ANY_SEGMENT)
def test_nhc_never_increases_horizontal_rms(p):
    vo, nhc = quadruple_rms(p)
    assert nhc <= vo, f"VO {vo:.4f} m, VO+NHC {nhc:.4f} m"


@SETTINGS
@given(BIASED_SEGMENT)
def test_nhc_cuts_horizontal_rms_by_a_third_under_a_lateral_bias(p):
    """A lateral-velocity bias of 3-6 sigma of the VO's v_x noise (any rho; with rho != 0 it comes
    with the correlated yaw-rate bias, which only a correction through R_pnp's correlation removes)
    is cut by at least a third. (A bias of about one sigma on a short segment is not: there the
    noise-driven drift, which NHC keeps where rho ~ 0, is as large as the bias-driven one.)

    The correlation-only case (no bias) is a mean-square effect whose per-example spread is too wide
    for a cheap property; tests/test_ekf.py checks it on a fixed 20-seed ensemble (note 6)."""
    vo, nhc = quadruple_rms(p)
    assert nhc <= (2.0 / 3.0) * vo, f"VO {vo:.4f} m, VO+NHC {nhc:.4f} m"


# ------------------------------------------------------------------ mutants: the properties can fail
def test_mutation_flipped_innovation_breaks_never_increases(flipped_nhc_filter):
    counterexample = find(ANY_SEGMENT, lambda p: not never_increases(p, flipped_nhc_filter), settings=SEARCH)
    assert not never_increases(counterexample, flipped_nhc_filter)
    assert never_increases(counterexample)  # the real filter passes on the same example


def test_mutation_mechanise_first_breaks_the_cut():
    """With the literal order of eq. 14 (note 6), NHC's corrections no longer reach the pose."""
    literal = Config()
    literal.filter.order = "mechanise_first"
    counterexample = find(BIASED_SEGMENT, lambda p: not cuts_by_a_third(p, literal), settings=SEARCH)
    assert cuts_by_a_third(counterexample)


def test_mutation_block_diagonal_breaks_the_cut_where_rho_is_strong():
    """Without R_pnp's v-omega correlation the yaw-rate part of a correlated bias stays."""
    blockdiag = Config()
    blockdiag.filter.use_pnp_correlation = False
    strong = BIASED_SEGMENT.filter(lambda p: abs(p["rho"]) >= 0.8)
    counterexample = find(strong, lambda p: not cuts_by_a_third(p, blockdiag), settings=SEARCH)
    assert cuts_by_a_third(counterexample)


# ------------------------------------------------------------------ the gate in turns
TURNS = st.fixed_dictionaries({
    "angle": signed(0.3, 2.0),  # rad
    "yaw_rate": st.floats(0.03, 0.5),  # rad/s
    "speed": st.floats(3.0, 15.0),
    "threshold": st.floats(0.01, 0.2),  # rad/s
    "seed": st.integers(0, 2**31 - 1),
})  # fmt: skip


def check_gate(p: dict) -> None:
    """The gate property on one generated turn; raises AssertionError where it does not hold."""
    d = make_drive(
        [straight(30.0, p["speed"]), turn(p["angle"], p["yaw_rate"], p["speed"]), straight(30.0, p["speed"])],
        VONoise(seed=p["seed"]),
    )
    cfg = Config()
    cfg.nhc.yaw_rate_threshold = p["threshold"]
    run = run_filter(d.T_ecef_cam0[0], d.motions, cfg)
    ok = np.array([e.status.value == "ok" for e in run.epochs])
    w_y = np.array([e.omega_vo[1] for e in run.epochs])
    expected = ok & (np.abs(w_y) < p["threshold"])
    assert np.array_equal(run.nhc_applied, expected)
    # where the gate is off, the epoch moves the filter's pose exactly as the VO motion does
    for k in np.flatnonzero(ok & ~expected):
        e, prev = run.epochs[k], run.epochs[k - 1]
        step_nhc = inv_T(prev.T_ecef_cam0) @ e.T_ecef_cam0
        step_vo = inv_T(run.T_ecef_cam0_vo[k - 1]) @ run.T_ecef_cam0_vo[k]
        assert step_nhc == pytest.approx(step_vo, abs=1e-6)
        assert np.array_equal(e.v_c, e.v_c_vo)
    # a turn well above the threshold is driven with NHC off throughout
    if p["yaw_rate"] > 2 * p["threshold"]:
        inside = np.abs(d.true_yaw_rate) > 0.99 * p["yaw_rate"]
        assert inside.any() and not run.nhc_applied[inside].any()


def gate_holds(p: dict) -> bool:
    try:
        check_gate(p)
    except AssertionError:
        return False
    return True


@SETTINGS
@given(TURNS)
def test_gate_keeps_nhc_off_while_yaw_rate_exceeds_threshold(p):
    check_gate(p)


def test_mutation_gate_on_the_wrong_axis_breaks_the_gate_property(monkeypatch):
    """Mutant: the gate reads omega_z (camera roll axis) instead of omega_y (yaw)."""
    import stereovo.nhc

    def wrong_axis_gate(omega_ec_c, cfg, recent=None):
        return bool(cfg.enabled) and abs(float(omega_ec_c[2])) < cfg.yaw_rate_threshold

    monkeypatch.setattr(stereovo.nhc, "nhc_gate", wrong_axis_gate)
    counterexample = find(TURNS, lambda p: not gate_holds(p), settings=SEARCH)
    monkeypatch.undo()
    assert gate_holds(counterexample)
