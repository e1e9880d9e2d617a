"""Bench reports on made-up numbers: the long-route targets table and its reading (stereovo.bench.targets_markdown), the KITTI odometry overall figure."""

from types import SimpleNamespace as NS

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stereovo.bench import targets_markdown


def _run(vo: float, nhc: float) -> dict:
    return {"vo": NS(relative_horizontal_error_pct=vo), "vo_nhc": NS(relative_horizontal_error_pct=nhc)}


def _diag(bias_cut: float) -> dict:
    # VO: yaw-rate bias -0.1 mrad/s that builds all of its -2 degree end heading error; NHC halves the
    # noise and removes ``bias_cut`` of the bias, and what is left builds all of its heading error
    left = 1 - bias_cut
    return {
        "nhc_applied": 0.8, "vx_rms_vo": 0.012, "vx_rms_nhc": 0.006,
        "wy_mean_vo": -1e-4, "wy_mean_nhc": -1e-4 * left, "wy_std_vo": 4e-4, "wy_std_nhc": 2e-4,
        "yaw_from_bias_vo_deg": -2.0, "heading_error_end_vo_deg": -2.0, "heading_error_end_nhc_deg": -2.0 * left,
    }  # fmt: skip


def test_targets_table_and_reading():
    runs = {"residential_1": _run(0.4, 0.16), "residential_2": _run(0.3, 0.25), "replay_x": _run(0.1, 0.09)}
    diags = {"residential_1": _diag(0.6), "residential_2": _diag(0.2), "replay_x": _diag(0.1)}
    md = targets_markdown(runs, diags)
    assert "| residential_1 | 0.400 | 0.160 | 0.40 | yes | yes |" in md
    assert "| residential_2 | 0.300 | 0.250 | 0.83 | no | no |" in md
    assert "| replay_x | 0.100" not in md  # the targets are the long routes' only
    assert "noise (std) by 50-50 %" in md and "bias (mean) by 20-60 %" in md
    assert "builds 100-100 % of VO's heading error" in md
    assert md.rstrip().endswith("That remaining bias is what keeps residential_2 above half of VO's error.")


def test_reading_names_no_route_when_every_ratio_is_met():
    runs = {"residential_1": _run(0.4, 0.16)}
    md = targets_markdown(runs, {"residential_1": _diag(0.6)})
    assert "above half of VO's error" not in md


# -- the KITTI odometry benchmark's overall figure --------------------------------------------------


def _segments(t_errs, r_errs):
    return np.array([(10 * i, 100.0, t, r) for i, (t, r) in enumerate(zip(t_errs, r_errs))])


def test_overall_kitti_error_is_the_mean_over_all_segments_not_over_sequences():
    from stereovo.evaluation import kitti_overall_error

    a = _segments([0.01, 0.01, 0.01], [1e-4, 1e-4, 1e-4])  # three segments at 1 %
    b = _segments([0.05], [5e-4])  # one segment at 5 %
    overall = kitti_overall_error([a, b])
    assert overall.t_err == pytest.approx(0.02)  # (3 * 1 % + 5 %) / 4, the devkit's getStats(total_err)
    assert overall.t_err != pytest.approx((0.01 + 0.05) / 2)  # not the mean of the sequences' figures
    assert overall.r_err == pytest.approx(2e-4)
    assert overall.t_err_pct == pytest.approx(2.0) and len(overall.segments) == 4
    # a sequence without segments (shorter than 100 m) adds nothing; none at all is None
    assert kitti_overall_error([a, np.empty((0, 4)), b]).t_err == pytest.approx(0.02)
    assert kitti_overall_error([np.empty((0, 4))]) is None and kitti_overall_error([]) is None


def test_overall_kitti_error_of_one_sequence_is_its_own():
    from stereovo.evaluation import kitti_odometry_error, kitti_overall_error, kitti_segment_errors
    from stereovo.geometry import make_T

    # 300 m straight at 1 m a frame, the estimate 1 % long and turning 0.1 mrad a frame
    ref = np.stack([make_T(np.eye(3), np.array([0.0, 0.0, float(k)])) for k in range(300)])
    est = np.stack([make_T(Rotation.from_rotvec([0.0, 1e-4 * k, 0.0]).as_matrix(), np.array([0.0, 0.0, 1.01 * k])) for k in range(300)])
    one = kitti_odometry_error(ref, est)
    overall = kitti_overall_error([kitti_segment_errors(ref, est)])
    assert overall.t_err == pytest.approx(one.t_err) and overall.r_err == pytest.approx(one.r_err)
