"""The long-route targets table and its reading (stereovo.bench.targets_markdown) on made-up numbers."""

from types import SimpleNamespace as NS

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
