"""Shared fixtures: where the KITTI extracts are, and skips with a reason where they are not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def kitti_root() -> Path | None:
    """``$STEREOVO_KITTI`` or ``../shared/kitti`` beside the project, whichever exists."""
    env = os.environ.get("STEREOVO_KITTI")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared" / "kitti"]:
        if cand.is_dir():
            return cand
    return None


@pytest.fixture(scope="session")
def kitti() -> Path:
    root = kitti_root()
    if root is None:
        pytest.skip("KITTI extracts not found: set $STEREOVO_KITTI or place them at ../shared/kitti")
    return root


@pytest.fixture(scope="session")
def kitti_raw_drive(kitti) -> Path:
    d = kitti / "raw" / "2011_09_26" / "2011_09_26_drive_0005_sync"
    if not d.is_dir():
        pytest.skip(f"KITTI raw extract {d} not found")
    return d


@pytest.fixture(scope="session")
def kitti_odometry_seq(kitti) -> Path:
    d = kitti / "odometry" / "sequences" / "00"
    if not d.is_dir():
        pytest.skip(f"KITTI odometry extract {d} not found")
    return d


@pytest.fixture(scope="session")
def flipped_nhc_filter():
    """A mutant of the filter: the NHC innovation with the wrong sign (z = +v_x instead of 0 - v_x).
    The properties that NHC helps must fail with it (tests/test_nhc_properties.py, test_scenarios.py)."""
    from stereovo.ekf import Measurement
    from stereovo.filter import VONHCFilter
    from stereovo.nhc import NHCUpdate

    class FlippedNHC(NHCUpdate):
        def measurement(self, ctx):
            m = super().measurement(ctx)
            return None if m is None else Measurement(-m.z, m.H, m.R, m.name)

    class FlippedNHCFilter(VONHCFilter):
        nhc_model = FlippedNHC

    return FlippedNHCFilter


#: The scenario suite's rows (stereovo.simulated.run_summary), one per scenario run in this session,
#: printed and written by the terminal summary below.
SCENARIO_SUMMARY: dict[str, dict] = {}


@pytest.fixture(scope="session")
def scenario_run_of():
    """``scenario_run_of(path)``: the scenario simulated (cached on disk) and run through both
    estimators, once per session (stereovo.simulated.run_scenario); each run is a row of the summary."""
    runs = {}

    def get(path: Path):
        if path.stem not in runs:
            pytest.importorskip("sim.gl", reason="the scenario suite simulates its drives with MuJoCo")
            from stereovo.simulated import run_scenario, run_summary

            runs[path.stem] = run_scenario(path)
            SCENARIO_SUMMARY[path.stem] = run_summary(runs[path.stem])
        return runs[path.stem]

    return get


def pytest_collection_modifyitems(config, items):
    """pytest-xdist (``--dist loadgroup``, pyproject.toml): a test without an ``xdist_group`` of its
    own is grouped by its file, so a file's module fixtures are built once, on one worker; the
    scenario suite groups its tests by scenario (tests/test_scenarios.py), so the drives, the
    suite's costliest setups, are spread over the workers."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


def pytest_sessionfinish(session):
    """On a pytest-xdist worker: hand this worker's scenario rows to the controller (next hook)."""
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:
        import json

        workeroutput["scenario_summary"] = json.dumps(SCENARIO_SUMMARY, default=float)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """On the controller of a pytest-xdist run: gather the workers' scenario rows."""
    import json

    SCENARIO_SUMMARY.update(json.loads(getattr(node, "workeroutput", {}).get("scenario_summary", "{}")))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The scenario suite's table (scenario x estimator x metric), and results/suite/summary.json."""
    if not SCENARIO_SUMMARY:
        return
    import datetime
    import json

    rows = SCENARIO_SUMMARY
    tr = terminalreporter
    tr.section("scenario suite")
    head = f"{'scenario':20s} {'frames':>6s} {'dist m':>7s} {'VO hRMS':>8s} {'NHC hRMS':>8s} {'VO %':>7s} {'NHC %':>7s} {'gain':>5s} {'NHC on':>6s}"
    tr.write_line(head)
    for name, r in rows.items():
        tr.write_line(
            f"{name:20s} {r['frames']:6d} {r['distance_m']:7.1f} {r['vo_horizontal_rms_m']:8.3f} {r['vo_nhc_horizontal_rms_m']:8.3f} "
            f"{r['vo_relative_horizontal_error_pct']:7.3f} {r['vo_nhc_relative_horizontal_error_pct']:7.3f} {r['nhc_gain']:5.2f} "
            f"{100 * r['nhc_applied_fraction']:5.0f}%"
        )
    target = os.environ.get("STEREOVO_SUITE_SUMMARY")
    if not target:  # a default pytest writes nothing into the tracked tree
        tr.write_line("(STEREOVO_SUITE_SUMMARY=results/suite/summary.json pytest writes this table as JSON)")
        return
    from stereovo.io import write_text_atomic

    out = Path(target)
    payload = {"written": datetime.datetime.now().isoformat(timespec="seconds"), "exit_status": int(exitstatus), "scenarios": rows}
    write_text_atomic(out, json.dumps(payload, indent=2, default=float) + "\n")
    tr.write_line(f"written to {out}")
