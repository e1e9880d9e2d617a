"""Does NHC help? A verdict on paired drives that carries its uncertainty.

Each drive of a campaign gives one pair: VO alone and VO+NHC on the same motions, so the effect of
NHC on that drive is the ratio r = e_VO+NHC / e_VO of their relative horizontal errors (the paper's
Table 4 metric). Ratios multiply, so they are summarised on the log scale: the geometric mean
exp(mean(log r)), with a bootstrap confidence interval of that mean (``scipy.stats.bootstrap``, BCa)
and a Wilcoxon signed-rank test of median(log r) = 0 (``scipy.stats.wilcoxon``, exact for small n).

The verdict needs both at the stated confidence: *helps* where the whole interval lies below 1 and
the signed-rank test rejects "no effect", *hurts* where the interval lies above 1 and the test
rejects, otherwise *no detectable effect*. Either alone misleads on few drives: the bootstrap
interval of 5 values is too narrow (it only resamples what was seen), and the rank test ignores by
how much (one drive 3x worse counts as one rank). With n pairs the exact two-sided signed-rank test
cannot go below 2 / 2**n: 0.0625 with 5 pairs, so at 95 % a verdict needs at least 6 drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
#: fewer pairs than this give no verdict at all (the signed-rank test's smallest p at n = 5 is 0.0625)
MIN_PAIRS = 6
HELPS, HURTS, NO_EFFECT, TOO_FEW = "helps", "hurts", "no detectable effect", "too few drives"


@dataclass(frozen=True)
class PairedRatio:
    """VO+NHC / VO over n paired drives."""

    n: int
    geometric_mean: float
    ci_low: float  # bootstrap interval of the geometric mean, at ``confidence``
    ci_high: float
    p_value: float  # Wilcoxon signed-rank, two-sided, on log r
    confidence: float = CONFIDENCE

    @property
    def verdict(self) -> str:
        return verdict(self)


def smallest_signed_rank_p(n: int) -> float:
    """The smallest two-sided p the exact signed-rank test can give on n pairs (every sign alike)."""
    return min(1.0, 2.0 / 2.0**n)


def paired_ratio(e_vo: np.ndarray, e_nhc: np.ndarray, confidence: float = CONFIDENCE, seed: int = 0,
                 n_resamples: int = 9999) -> PairedRatio:
    """The geometric mean of e_nhc / e_vo over the pairs where both are finite and positive."""
    e_vo, e_nhc = np.asarray(e_vo, float), np.asarray(e_nhc, float)
    ok = np.isfinite(e_vo) & np.isfinite(e_nhc) & (e_vo > 0) & (e_nhc > 0)
    log_r = np.log(e_nhc[ok] / e_vo[ok])
    n = int(log_r.size)
    if n == 0:
        return PairedRatio(0, math.nan, math.nan, math.nan, math.nan, confidence)
    gm = float(np.exp(log_r.mean()))
    if n < 3 or np.ptp(log_r) == 0.0:  # the bootstrap needs spread to resample
        lo = hi = gm if n >= 3 else math.nan
    else:
        res = stats.bootstrap((log_r,), np.mean, confidence_level=confidence, n_resamples=n_resamples, method="BCa",
                              rng=np.random.default_rng(seed))  # fmt: skip
        lo, hi = float(np.exp(res.confidence_interval.low)), float(np.exp(res.confidence_interval.high))
        if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa degenerates on a few tied values
            res = stats.bootstrap((log_r,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                                  method="percentile", rng=np.random.default_rng(seed))  # fmt: skip
            lo, hi = float(np.exp(res.confidence_interval.low)), float(np.exp(res.confidence_interval.high))
    p = float(stats.wilcoxon(log_r).pvalue) if np.any(log_r != 0.0) else 1.0
    return PairedRatio(n, gm, lo, hi, p, confidence)


def verdict(r: PairedRatio) -> str:
    """helps / hurts / no detectable effect at r.confidence (both the interval and the rank test)."""
    if r.n < MIN_PAIRS:
        return TOO_FEW
    alpha = 1.0 - r.confidence
    if r.ci_high < 1.0 and r.p_value < alpha:
        return HELPS
    if r.ci_low > 1.0 and r.p_value < alpha:
        return HURTS
    return NO_EFFECT


def verdict_line(r: PairedRatio) -> str:
    """One line: the verdict with the numbers it rests on."""
    if r.n == 0:
        return "no pair with both errors finite"
    head = verdict(r)
    if head == TOO_FEW:
        return (f"{TOO_FEW} ({r.n} < {MIN_PAIRS}: the signed-rank test cannot reach p < {1 - r.confidence:g} "
                f"with {r.n}, its floor is {smallest_signed_rank_p(r.n):.3g}); geometric mean {r.geometric_mean:.3f}")
    line = (f"{head} at {100 * r.confidence:g} %: VO+NHC / VO = {r.geometric_mean:.3f} "
            f"[{r.ci_low:.3f}, {r.ci_high:.3f}], Wilcoxon p = {r.p_value:.3g}, n = {r.n}")
    alpha = 1.0 - r.confidence
    if head == NO_EFFECT and (r.ci_high < 1.0 or r.ci_low > 1.0):
        line += f" (the interval excludes 1, the signed-rank test does not confirm it: p >= {alpha:g}; more drives decide)"
    elif head == NO_EFFECT and r.p_value < alpha:
        line += " (the signed-rank test rejects no effect, the interval of the geometric mean does not exclude 1)"
    return line
