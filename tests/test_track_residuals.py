"""A track whose residuals keep one sign weighs less (stereovo/track_residuals.py).

The history must hold each track's mean residual and forget a track that left the inliers; in the
estimator, it must take most of a persistently biased group of tracks' pull off the motion (a slowly
moving object among a static street, whose points the inlier test keeps). The mutant weighs those
tracks up instead of down.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereovo.camera import StereoRig
from stereovo.config import MotionConfig
from stereovo.motion import MotionEstimator, predict
from stereovo.track_residuals import TrackResiduals

RIG = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, width=1241, height=376)


def observe(X_p: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact current (uL, vL, uR, vR) of X_p after the motion p (eq. 1-2)."""
    return predict(p, X_p, RIG, jacobian=False)[0]


def test_the_history_holds_each_tracks_mean_and_forgets_a_track_that_left():
    h = TrackResiduals(0.1, 3)
    assert np.array_equal(h.row_sigmas(np.array([1, 2])), np.ones((2, 3)))  # nothing seen: weight 1
    h.update(np.array([5, 1]), np.array([[0.3, 0.0, 0.1], [0.0, 0.0, 0.0]]))
    h.update(np.array([1, 5, 9]), np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.1], [1.0, 1.0, 1.0]]))
    s = h.row_sigmas(np.array([5, 1, 9, 7]))
    np.testing.assert_allclose(s[0], np.sqrt(1.0 + (np.array([0.2, 0.0, 0.1]) / 0.1) ** 2))  # mean of two epochs
    np.testing.assert_allclose(s[1], 1.0)
    np.testing.assert_allclose(s[2], np.sqrt(1.0 + 100.0))
    np.testing.assert_allclose(s[3], 1.0)  # a new track
    h.update(np.array([9]), np.array([[0.0, 0.0, 0.0]]))  # 5 left the inliers: its history ends
    np.testing.assert_allclose(h.row_sigmas(np.array([5]))[0], 1.0)
    np.testing.assert_allclose(h.row_sigmas(np.array([9]))[0], np.sqrt(1.0 + 25.0))
    h.reset()
    np.testing.assert_allclose(h.row_sigmas(np.array([9]))[0], 1.0)


def street(rng, n=400):
    X = np.column_stack([rng.uniform(-8, 8, n), rng.uniform(-3, 1.5, n), rng.uniform(6, 50, n)])
    return X[np.abs(X[:, 0]) / X[:, 2] < 0.75]  # inside the view


def pull(weights: str) -> float:
    """Mean yaw (rad per epoch) a group of tracks drifting 0.3 px a frame to the right adds to each
    epoch's fit (each epoch fitted with and without the drift on the same noise; the history learns
    from the drifting data): a tenth of the points, the same tracks in every epoch."""
    rng = np.random.default_rng(11)
    X0 = street(rng)
    movers = np.zeros(len(X0), bool)
    movers[: len(X0) // 10] = True
    ids = np.arange(len(X0))
    est = MotionEstimator(RIG, MotionConfig(inlier_threshold=3.0))
    history = TrackResiduals(0.1, 3)
    p = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    out = []
    for k in range(40):
        prev = observe(X0, np.zeros(6))[:, :3] + rng.normal(0, 0.15, (len(X0), 3))
        cur = observe(X0, p) + rng.normal(0, 0.15, (len(X0), 4))
        cur[:, 3] = cur[:, 1]
        X_p = RIG.triangulate(prev[:, :2], prev[:, 2])
        drift = np.zeros_like(cur)
        drift[movers, 0] = drift[movers, 2] = 0.3
        sigmas = history.row_sigmas(ids) if weights != "none" else None
        if sigmas is not None and weights == "inverted":
            sigmas = 1.0 / sigmas
        drifted, plain = (est.estimate(X_p, o, None, prev, sigmas) for o in (cur + drift, cur))
        inl = drifted.inliers
        obs = (cur + drift)[inl][:, :3]
        history.update(ids[inl], obs - predict(drifted.params, X_p[inl], RIG, jacobian=False, rows=[0, 1, 2])[0])
        if k >= 5:
            out.append(drifted.params[1] - plain.params[1])
    return float(np.mean(out))


def test_weighting_by_track_history_takes_most_of_a_drifting_groups_pull_off_the_yaw():
    plain, weighted = pull("none"), pull("history")
    assert abs(plain) > 2e-5  # the drifting tenth does pull the yaw (0.2 mrad/s at 10 Hz)
    assert abs(weighted) < 0.5 * abs(plain), (plain, weighted)


def test_mutation_weighing_persistent_tracks_up_pulls_harder():
    assert abs(pull("inverted")) > abs(pull("none"))


def test_a_bad_scale_names_its_key():
    from stereovo.config import Config
    from stereovo.errors import StereoVOError

    with pytest.raises(StereoVOError, match=r"\[motion\] track_residual_scale"):
        Config.from_dict({"motion": {"track_residual_scale": 0.0}})


def test_every_shipped_configuration_file_loads():
    from pathlib import Path

    from stereovo.config import Config

    configs = Path(__file__).resolve().parents[1] / "configs"
    for f in sorted(configs.glob("*.toml")):
        Config.from_toml(f).check(str(f))
    assert Config.from_toml(configs / "track_residuals.toml").motion.track_residual_weighting
