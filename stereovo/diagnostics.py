"""The estimator's diagnostics against a reference: per-epoch motions and rates, not trajectories.

Where :mod:`stereovo.evaluation` scores trajectories (the paper's and the KITTI devkit's metrics),
this module looks inside: VO's motions of eq. 1 against the reference's own relative poses (their
NEES under R_pnp), the rates of eq. 6 and 9 they give (v_c, omega_ec_c) against the reference's, and
the filter's corrected rates. Epoch k is the interval k-1 -> k throughout.
"""

from __future__ import annotations

import numpy as np

from stereovo.geometry import R_to_euler, relative_motion
from stereovo.mechanisation import omega_from_euler, rates_of_relative_pose, velocity_from_translation, vo_rate_covariance


def rate_errors(motions: list, v_c_nhc: np.ndarray, omega_nhc: np.ndarray, T_ref: np.ndarray,
                timestamps: np.ndarray) -> dict[str, np.ndarray]:
    """Per-epoch errors of the lateral velocity v_x and the yaw rate omega_y (camera frame), of VO
    alone and as corrected by the filter, against the reference's own eq. 6/9 rates.

    Epoch k is the interval k-1 -> k; NaN at epoch 0 and where VO failed. Keys: vx_vo, vx_nhc,
    wy_vo, wy_nhc (m/s, rad/s).
    """
    n = len(T_ref)
    out = {k: np.full(n, np.nan) for k in ("vx_vo", "vx_nhc", "wy_vo", "wy_nhc")}
    for k in range(1, n):
        m = motions[k]
        if not m.ok:
            continue
        dt = timestamps[k] - timestamps[k - 1]
        v_true, w_true = rates_of_relative_pose(relative_motion(T_ref[k - 1], T_ref[k]), dt)
        out["vx_vo"][k] = velocity_from_translation(m.T, m.dt)[0] - v_true[0]
        out["wy_vo"][k] = omega_from_euler(m.angles, m.dt)[1] - w_true[1]
        out["vx_nhc"][k] = v_c_nhc[k, 0] - v_true[0]
        out["wy_nhc"][k] = omega_nhc[k, 1] - w_true[1]
    return out


def motion_errors(motions: list, T_ref: np.ndarray) -> dict[str, np.ndarray]:
    """Each OK epoch's motion error against the reference and its NEES under R_pnp.

    The true parameters of epoch k are those of T_c_p = inv(T_ref[k]) @ T_ref[k-1] in eq. 1's
    order (alpha, beta, gamma, tx, ty, tz). Returns ``errors`` (m, 6), ``sigmas`` (m, 6) (square
    roots of R_pnp's diagonal), ``nees`` (m,) = e^T R_pnp^-1 e (chi-square with 6 degrees of
    freedom, mean 6, if R_pnp is the motion's covariance), and ``index`` (m,) the epochs used.
    """
    errors, sigmas, nees, index = [], [], [], []
    for k in range(1, min(len(motions), len(T_ref))):
        m = motions[k]
        if not m.ok or m.R_pnp is None:
            continue
        rel = relative_motion(T_ref[k - 1], T_ref[k])
        e = np.concatenate([m.angles, m.T]) - np.concatenate([R_to_euler(rel[:3, :3]), rel[:3, 3]])
        errors.append(e)
        sigmas.append(np.sqrt(np.diag(m.R_pnp)))
        nees.append(float(e @ np.linalg.solve(m.R_pnp, e)))
        index.append(k)
    return {"errors": np.reshape(errors, (-1, 6)), "sigmas": np.reshape(sigmas, (-1, 6)), "nees": np.asarray(nees),
            "index": np.asarray(index, int)}  # fmt: skip


# --- per-epoch motions: rates against a reference's, and their statistics --------------------------

#: The six motion quantities reported per epoch, each an entry of the (v_c, omega_ec_c) vector of
#: eq. 6 and 9 (camera 0 at the current epoch: x right, y down, z forward; the order in which A of
#: eq. 15 maps R_pnp): lateral = v_x, vertical = v_y (down positive), forward = v_z, pitch rate =
#: omega_x, yaw rate = omega_y (about the down axis: positive turning right), roll rate = omega_z.
MOTION_QUANTITIES: dict[str, int] = {
    "forward_speed": 2, "yaw_rate": 4, "pitch_rate": 3, "roll_rate": 5, "lateral_velocity": 0, "vertical_velocity": 1,
}  # fmt: skip
#: The chi-square 95 % band of a 6-dof NEES (scipy.stats.chi2.ppf(0.025 / 0.975, 6)).
NEES_BAND_6DOF: tuple[float, float] = (1.2373442457912027, 14.44937533544792)


def relative_pose_rates(T_c_p: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """(N, 6) (v_c, omega_ec_c) of relative poses T_c_p (previous -> current camera) over ``dt``,
    by eq. 6 (note 1's sign) and eq. 9 applied to their Euler angles: exactly what VO's motions give."""
    out = np.empty((len(T_c_p), 6))
    for k, (M, h) in enumerate(zip(np.asarray(T_c_p, float), np.broadcast_to(dt, (len(T_c_p),)))):
        out[k] = np.concatenate(rates_of_relative_pose(M, h))
    return out


def pose_increment_rates(T_w_c: np.ndarray, timestamps: np.ndarray) -> np.ndarray:
    """(N, 6) rates of each interval k-1 -> k of a pose sequence (any world frame), NaN at epoch 0."""
    T_w_c, t = np.asarray(T_w_c, float), np.asarray(timestamps, float)
    out = np.full((len(T_w_c), 6), np.nan)
    if len(T_w_c) > 1:
        rel = np.stack([relative_motion(T_w_c[k - 1], T_w_c[k]) for k in range(1, len(T_w_c))])
        out[1:] = relative_pose_rates(rel, np.diff(t))
    return out


def motion_rates(motions: list) -> tuple[np.ndarray, np.ndarray]:
    """VO's (N, 6) rates and their (N, 6, 6) covariances A R_pnp A^T (eq. 15); NaN where not OK."""
    rates, cov = np.full((len(motions), 6), np.nan), np.full((len(motions), 6, 6), np.nan)
    for k, m in enumerate(motions):
        if not m.ok:
            continue
        rates[k] = relative_pose_rates(m.T_c_p[None], m.dt)[0]
        if m.R_pnp is not None:
            cov[k] = vo_rate_covariance(m.angles, m.dt, m.R_pnp)
    return rates, cov


def motion_error_statistics(rates: np.ndarray, ref_rates: np.ndarray, cov: np.ndarray | None = None) -> dict:
    """Per-epoch errors ``rates - ref_rates`` (N, 6) and their statistics, over the epochs where both are finite.

    Per quantity of MOTION_QUANTITIES: ``mean`` (the bias), ``std`` (ddof 1), ``sem`` = std / sqrt(n)
    (the standard error of the mean if the epochs' errors are independent), ``rms``, and with
    ``cov`` ``claimed_sigma``, the mean over epochs of the quantity's sigma in ``cov``. Then
    ``corr_lateral_yaw``, the correlation coefficient of the lateral-velocity and yaw-rate errors
    over the epochs; and with ``cov`` (N, 6, 6, the claimed covariance of each epoch's rates):
    ``claimed_corr_lateral_yaw``, the mean over epochs of the same coefficient in ``cov``, and the
    NEES e^T cov^-1 e of each epoch's 6-dof error: its mean (6 if ``cov`` is right) and the fraction
    inside the chi-square 95 % band (0.95 if right). ``errors`` and ``index`` are the epochs used.
    """
    rates, ref_rates = np.asarray(rates, float), np.asarray(ref_rates, float)
    ok = np.all(np.isfinite(rates), axis=1) & np.all(np.isfinite(ref_rates), axis=1)
    if cov is not None:
        ok &= np.all(np.isfinite(cov), axis=(1, 2))
    e = rates[ok] - ref_rates[ok]
    n = len(e)
    out: dict = {"n": n, "index": np.flatnonzero(ok), "errors": e}
    for name, i in MOTION_QUANTITIES.items():
        std = float(np.std(e[:, i], ddof=1)) if n > 1 else float("nan")
        out[name] = {"mean": float(np.mean(e[:, i])) if n else float("nan"), "std": std, "sem": std / np.sqrt(n) if n else float("nan"),
                     "rms": float(np.sqrt(np.mean(e[:, i] ** 2))) if n else float("nan")}  # fmt: skip
    lat, yaw = MOTION_QUANTITIES["lateral_velocity"], MOTION_QUANTITIES["yaw_rate"]
    out["corr_lateral_yaw"] = float(np.corrcoef(e[:, lat], e[:, yaw])[0, 1]) if n > 2 else float("nan")
    if cov is not None:
        C = np.asarray(cov, float)[ok]
        for name, i in MOTION_QUANTITIES.items():
            out[name]["claimed_sigma"] = float(np.mean(np.sqrt(C[:, i, i]))) if n else float("nan")
        out["claimed_corr_lateral_yaw"] = float(np.mean(C[:, lat, yaw] / np.sqrt(C[:, lat, lat] * C[:, yaw, yaw]))) if n else float("nan")
        nees = np.einsum("ni,ni->n", e, np.linalg.solve(C, e[:, :, None])[:, :, 0])
        lo, hi = NEES_BAND_6DOF
        out["nees"] = nees
        out["nees_mean"] = float(nees.mean()) if n else float("nan")
        out["nees_in_band"] = float(np.mean((nees >= lo) & (nees <= hi))) if n else float("nan")
    return out


def _rows_finite_in_all(*arrays: np.ndarray) -> list[np.ndarray]:
    """The rows (epochs) where every one of the (N, d) arrays is finite, of each."""
    arrays = [np.asarray(x, float) for x in arrays]
    ok = np.logical_and.reduce([np.all(np.isfinite(x), axis=1) for x in arrays])
    return [x[ok] for x in arrays]


def three_cornered_hat(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> dict:
    """Each of three estimates' own error covariance from their pairwise differences alone.

    With the three estimates' errors independent of one another (Gray & Allan 1974, the
    "three-cornered hat" of clock comparisons), cov(a - b) = S_a + S_b, and so on, which gives

        S_a = (C_ab + C_ac - C_bc) / 2,  S_b = (C_ab + C_bc - C_ac) / 2,  S_c = (C_ac + C_bc - C_ab) / 2,

    C_xy the sample covariance of x - y over the epochs where all three are finite. It is how a
    reference that is itself noisy (OXTS's gyros beside two VOs) is kept out of a VO's spread.
    Where two of them err alike (two VOs on the same images: a shared error E), the pair's difference
    cancels E, and the formula gives each of the two E less and the third E more: for those two it is
    a lower bound, for the third an upper one. ``a, b, c`` (N, d); returns ``{"a", "b", "c"}`` (d, d)
    covariances and ``n``; a diagonal entry below zero says that the data cannot resolve that
    variance (the errors are not independent, or too few epochs).
    """
    a, b, c = _rows_finite_in_all(a, b, c)
    n = len(a)
    if n < 3:
        nan = np.full((a.shape[1],) * 2, np.nan)
        return {"a": nan, "b": nan, "c": nan, "n": n}
    C_ab, C_ac, C_bc = (np.atleast_2d(np.cov(x - y, rowvar=False)) for x, y in ((a, b), (a, c), (b, c)))
    return {"a": (C_ab + C_ac - C_bc) / 2, "b": (C_ab + C_bc - C_ac) / 2, "c": (C_ac + C_bc - C_ab) / 2, "n": n}


def expected_nees(Sigma: np.ndarray, cov: np.ndarray) -> float:
    """The NEES mean that errors of covariance ``Sigma`` (d, d; e.g. :func:`three_cornered_hat`'s)
    would have under the claimed per-epoch covariances ``cov`` (N, d, d): mean_k tr(cov_k^-1 Sigma)
    (E[e^T C^-1 e] = tr(C^-1 E[e e^T])); d where the claims are right. Epochs whose ``cov`` is not
    finite are left out."""
    C = np.asarray(cov, float)
    C = C[np.all(np.isfinite(C), axis=(1, 2))]
    if len(C) == 0:
        return float("nan")
    return float(np.mean(np.trace(np.linalg.solve(C, np.broadcast_to(Sigma, C.shape)), axis1=1, axis2=2)))


def hat_intervals(a: np.ndarray, b: np.ndarray, c: np.ndarray, block: int = 10, draws: int = 1000, seed: int = 0,
                  level: float = 0.95) -> dict:  # fmt: skip
    """Percentile intervals of the three standard deviations :func:`three_cornered_hat` gives, per
    component, by a moving-block bootstrap over the epochs (blocks of ``block`` consecutive epochs,
    since a reference's and a VO's errors are correlated from one epoch to the next; Kuensch 1989).
    A variance below zero counts as zero. Returns ``{"a", "b", "c"}`` (d, 2) intervals (lower, upper)
    of each component's standard deviation. Hand-written: scipy.stats.bootstrap resamples single
    observations, not blocks."""
    a, b, c = _rows_finite_in_all(a, b, c)
    n, d = a.shape
    if n < 2 * block:
        return {k: np.full((d, 2), np.nan) for k in "abc"}
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n - block + 1, size=(draws, -(-n // block)))
    idx = (starts[:, :, None] + np.arange(block)).reshape(draws, -1)[:, :n]  # (draws, n)
    sds = {k: np.empty((draws, d)) for k in "abc"}
    for j, rows in enumerate(idx):
        hat = three_cornered_hat(a[rows], b[rows], c[rows])
        for k in "abc":
            sds[k][j] = np.sqrt(np.maximum(np.diag(hat[k]), 0.0))
    q = 100 * np.array([(1 - level) / 2, (1 + level) / 2])
    return {k: np.percentile(v, q, axis=0).T for k, v in sds.items()}


def neighbour_correlation(epochs: list[tuple[np.ndarray, np.ndarray]], radius: float) -> float:
    """Correlation of the residuals of two points less than ``radius`` px apart in the same epoch.

    ``epochs``: per epoch the points' pixel positions (n, 2) and one residual row of theirs (n,),
    each epoch's residuals taken about their own mean; pooled over the epochs as
    sum(r_a r_b) / sum((r_a^2 + r_b^2) / 2) over the pairs. 0 for independent errors; the share of
    the variance that a field smoother than ``radius`` carries (stereovo/error_field.py) otherwise.
    NaN where no pair is that close.
    """
    from scipy.spatial import cKDTree

    num = den = 0.0
    for xy, r in epochs:
        if len(r) < 2:
            continue
        r = np.asarray(r, float) - np.mean(r)
        pairs = cKDTree(np.asarray(xy, float)).query_pairs(radius, output_type="ndarray")
        if len(pairs):
            a, b = r[pairs[:, 0]], r[pairs[:, 1]]
            num += float(a @ b)
            den += float(0.5 * (a @ a + b @ b))
    return num / den if den > 0 else float("nan")
