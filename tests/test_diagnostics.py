"""The three-cornered hat (stereovo.diagnostics.three_cornered_hat) and the NEES it implies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereovo.diagnostics import expected_nees, neighbour_correlation, three_cornered_hat

N = 20000


def _errors(rng, sigmas, n=N):
    """Independent errors of three estimates of one truth: (truth + e_i), each with its own 2x2
    covariance (a correlation of 0.5 between its two components)."""
    truth = rng.normal(size=(n, 2)) * 5.0
    out, covs = [], []
    for s in sigmas:
        C = np.array([[s[0] ** 2, 0.5 * s[0] * s[1]], [0.5 * s[0] * s[1], s[1] ** 2]])
        out.append(truth + rng.multivariate_normal(np.zeros(2), C, size=n))
        covs.append(C)
    return out, covs


sigma = st.floats(0.1, 3.0)
pair = st.tuples(sigma, sigma)


@settings(max_examples=25, deadline=None)
@given(st.tuples(pair, pair, pair), st.integers(0, 2**31 - 1))
def test_hat_recovers_each_estimates_own_covariance(sigmas, seed):
    (a, b, c), covs = _errors(np.random.default_rng(seed), sigmas)
    hat = three_cornered_hat(a, b, c)
    scale = sum(np.trace(C) for C in covs)  # the sampling error of each difference's covariance
    for key, C in zip("abc", covs):
        assert np.allclose(hat[key], C, atol=0.05 * scale), (key, hat[key], C)
    assert hat["n"] == N


def test_the_naive_spread_against_a_noisy_reference_fails_the_same_check():
    """The mutant: a's spread taken as cov(a - c), as a table against one noisy reference does, is
    off by the reference's own covariance, which the check above catches."""
    (a, b, c), covs = _errors(np.random.default_rng(1), ((0.5, 0.5), (0.6, 0.4), (1.5, 1.2)))
    naive = np.cov(a - c, rowvar=False)
    assert not np.allclose(naive, covs[0], atol=0.05 * sum(np.trace(C) for C in covs))
    assert np.allclose(three_cornered_hat(a, b, c)["a"], covs[0], atol=0.05 * sum(np.trace(C) for C in covs))


def test_a_shared_error_lowers_the_two_that_share_it_and_raises_the_third():
    """Two estimates with a common error E (two VOs on the same images): the documented bias."""
    rng = np.random.default_rng(2)
    (a, b, c), covs = _errors(rng, ((0.5, 0.5), (0.5, 0.5), (0.5, 0.5)))
    E = rng.normal(size=(N, 2)) * 0.4
    hat = three_cornered_hat(a + E, b + E, c)
    var_E = 0.16
    for key in "ab":  # truly S + var(E), estimated near S: var(E) short
        assert np.allclose(np.diag(hat[key]), np.diag(covs[0]), atol=0.03)
    assert np.allclose(np.diag(hat["c"]), np.diag(covs[2]) + var_E, atol=0.03)


def test_rows_not_finite_in_any_estimate_are_left_out():
    (a, b, c), covs = _errors(np.random.default_rng(3), ((1.0, 1.0),) * 3, n=2000)
    a[::7] = np.nan
    hat = three_cornered_hat(a, b, c)
    assert hat["n"] == 2000 - len(range(0, 2000, 7))
    assert np.all(np.isfinite(hat["a"]))
    assert np.isnan(three_cornered_hat(a[:2], b[:2], c[:2])["a"]).all()


def test_expected_nees_is_the_dimension_where_the_claim_is_right():
    rng = np.random.default_rng(4)
    d = 3
    A = rng.normal(size=(500, d, d))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d)
    Sigma = np.diag([0.5, 1.0, 2.0])
    # where every epoch's claimed covariance is Sigma, NEES is d; twice the error variance, 2 d
    same = np.broadcast_to(Sigma, (500, d, d))
    assert np.isclose(expected_nees(Sigma, same), d)
    assert np.isclose(expected_nees(2 * Sigma, same), 2 * d)
    # against sampled errors under varying claims: E[e^T C^-1 e] for e ~ N(0, Sigma)
    e = rng.multivariate_normal(np.zeros(d), Sigma, size=(200, 500))
    sampled = np.sum(e * np.linalg.solve(cov[None], e[..., None])[..., 0], axis=-1).mean()
    assert np.isclose(expected_nees(Sigma, cov), sampled, rtol=0.05)
    nan_cov = cov.copy()
    nan_cov[0] = np.nan
    assert np.isfinite(expected_nees(Sigma, nan_cov))


def test_block_bootstrap_intervals_cover_the_truth_and_shrink_with_more_epochs():
    from stereovo.diagnostics import hat_intervals

    sigmas = ((0.5, 0.3), (0.8, 0.6), (1.2, 1.0))
    true_sd = {k: np.sqrt(np.diag(C)) for k, C in zip("abc", _errors(np.random.default_rng(0), sigmas, n=10)[1])}
    covered, widths = [], []
    for seed in range(40):  # a 95 % interval: its coverage over repeated drives, not one drive's luck
        (a, b, c), _ = _errors(np.random.default_rng(100 + seed), sigmas, n=300)
        iv = hat_intervals(a, b, c, draws=200, seed=seed)
        covered += [(iv[k][:, 0] <= true_sd[k]) & (true_sd[k] <= iv[k][:, 1]) for k in "abc"]
        widths.append(np.mean(iv["a"][:, 1] - iv["a"][:, 0]))
    assert 0.85 <= np.mean(covered) <= 1.0
    (a, b, c), _ = _errors(np.random.default_rng(9), sigmas, n=3000)
    wide = hat_intervals(a, b, c, draws=200)["a"]
    assert np.mean(wide[:, 1] - wide[:, 0]) < 0.5 * np.mean(widths)  # ten times the epochs: about a third of the width
    # a reference much noisier than the estimate leaves its spread unresolved: the interval reaches zero
    (a, b, c), _ = _errors(np.random.default_rng(7), ((0.05, 0.05), (0.8, 0.6), (3.0, 3.0)), n=150)
    assert hat_intervals(a, b, c, draws=300)["a"][0, 0] == 0.0


def test_vo_real_table_says_unresolved_where_the_hat_gives_a_negative_variance():
    from bench.vo_real import HAT_BLOCK, hat_table

    rng = np.random.default_rng(8)
    truth = rng.normal(size=(200, 6))
    ours = truth + 0.01 * rng.normal(size=(200, 6))
    lib = truth + 0.5 * rng.normal(size=(200, 6))
    ref = truth + 2.0 * rng.normal(size=(200, 6))  # far noisier than ours: some of ours' variances come out negative
    from stereovo.diagnostics import hat_intervals

    hat = three_cornered_hat(ours, lib, ref)
    negative = np.diag(hat["a"]) < 0
    assert negative.any()
    entry = {"reference": "OXTS rates", "n": hat["n"], "ours": hat["a"], "libviso2": hat["b"], "reference_cov": hat["c"],
             "claimed": np.eye(6) * 1e-4, "nees_implied": float("nan"), "psd": False,
             "intervals": hat_intervals(ours, lib, ref, block=HAT_BLOCK, draws=100)}
    text = "\n".join(hat_table(entry))
    assert text.count("< 0") >= int(negative.sum())
    assert "not resolved" in text and "NEES mean our errors" not in text


@settings(max_examples=15, deadline=None)
@given(share=st.floats(0.1, 0.8), seed=st.integers(0, 2**31 - 1))
def test_neighbour_correlation_recovers_the_share_of_a_smooth_field(share, seed):
    """Residuals = a field with a 400 px wavelength plus independent noise: close pairs correlate
    by the field's share of the variance; the same residuals shuffled among the points (the mutant:
    the pairing lost) by nothing."""
    rng = np.random.default_rng(seed)
    epochs, shuffled = [], []
    for _ in range(30):
        xy = rng.uniform(0, 1200, (600, 2))
        k = rng.normal(size=2)
        k /= 400.0 * np.linalg.norm(k)
        field = np.sqrt(2 * share) * np.cos(xy @ k * 2 * np.pi + rng.uniform(0, 2 * np.pi))  # variance share
        r = field + rng.normal(0.0, np.sqrt(1 - share), 600)
        epochs.append((xy, r))
        shuffled.append((xy, rng.permutation(r)))
    assert abs(neighbour_correlation(epochs, 20.0) - share) < 0.1
    assert abs(neighbour_correlation(shuffled, 20.0)) < 0.08
    assert np.isnan(neighbour_correlation([(np.zeros((1, 2)), np.zeros(1))], 20.0))


def test_yaw_error_by_turn_tells_an_offset_from_a_scale_error():
    """An offset shows alike in both turn directions, a rotation scale error with opposite signs (with
    the turns swapped, or split by the estimate's own rate, the scale case fails)."""
    from bench.vo_real import yaw_error_by_turn

    rng = np.random.default_rng(3)
    ref = np.zeros((400, 6))
    ref[:, 4] = np.concatenate([rng.uniform(-0.2, -0.08, 150), rng.uniform(-0.02, 0.02, 100), rng.uniform(0.08, 0.2, 150)])
    offset, scaled = ref.copy(), ref.copy()
    offset[:, 4] += 1e-3
    scaled[:, 4] *= 1.01
    off, sc = yaw_error_by_turn(offset, ref), yaw_error_by_turn(scaled, ref)
    assert [off[k][2] for k in ("left", "straight", "right")] == [150, 100, 150]
    for k in ("left", "straight", "right"):
        assert off[k][0] == pytest.approx(1e-3, abs=1e-12)
    assert sc["left"][0] < -8e-4 and sc["right"][0] > 8e-4 and abs(sc["straight"][0]) < 2e-4
    ref[:5, 4] = np.nan  # epochs without a reference are left out
    assert yaw_error_by_turn(offset, ref)["left"][2] == 145
    none = yaw_error_by_turn(offset[:1], ref[:1])
    assert none["left"] == (None, None, 0)
