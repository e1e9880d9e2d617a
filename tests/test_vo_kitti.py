"""The VO front end on real KITTI frames (../shared/kitti or $STEREOVO_KITTI)."""

from __future__ import annotations

import numpy as np
import pytest

from stereovo.config import Config
from stereovo.datasets import open_dataset
from stereovo.datasets.base import stream
from stereovo.evaluation import horizontal_distance
from stereovo.odometry import StereoOdometry, accumulate
from stereovo.types import MotionStatus

pytestmark = pytest.mark.kitti


RAW = ("raw", "2011_09_26", "2011_09_26_drive_0005_sync")
EXTRACTS = {  # name -> (drive under the KITTI root, libviso2's poses on the same frames)
    "raw": (RAW, "2011_09_26_drive_0005.txt"),
    "raw_0039": (("raw", "2011_09_26", "2011_09_26_drive_0039_sync"), "2011_09_26_drive_0039.txt"),
    "odometry": (("odometry", "sequences", "00"), "odometry_00.txt"),
}
_RUNS: dict = {}


def front_end(ds, config: Config) -> list:
    vo = StereoOdometry(ds.rig, config)
    return [vo.step(f) for f in stream(ds)]


def run_vo(path):
    """The front end over a whole extract (once per extract and session)."""
    if path not in _RUNS:
        ds = open_dataset(path)
        _RUNS[path] = ds, front_end(ds, Config())
    return _RUNS[path]


def extract(kitti, name):
    path = kitti.joinpath(*EXTRACTS[name][0])
    if not path.is_dir():
        pytest.skip(f"{path} not found")
    return path


@pytest.fixture(scope="module", params=["raw", "odometry"])
def vo_run(request, kitti):
    return request.param, *run_vo(extract(kitti, request.param))


def test_no_epoch_fails(vo_run):
    _, _, motions = vo_run
    assert motions[0].status is MotionStatus.FIRST
    bad = [m.message for m in motions[1:] if m.status is not MotionStatus.OK]
    assert not bad
    assert min(m.inliers for m in motions[1:]) >= 100


# -- our VO against libviso2 on the same frames, by the same evaluator ---------------------------
# The first bar was 2 % final error on each extract; neither extract's reference can judge
# that (tests below: the raw drive's OXTS positions disagree with OXTS's own velocities by 2.7 %, the
# odometry pose file's first frames move sideways as no car does). So the bar is the classic
# baseline on exactly these frames instead: libviso2's poses (../shared/kitti/anchors/libviso2),
# scored by `stereovo eval`'s code against the same reference, where their errors share whatever
# the reference gets wrong.
#
# MARGIN: ours may end at most 2 % (relative) above libviso2's final error. Both sides are
# deterministic: libviso2's poses are a file, and our VO's RANSAC is seeded (MotionConfig.seed), so
# two runs on one machine give the same figure to 1e-6 (checked when this test was written). The
# margin covers only what can still move it without a change of method: floating-point differences
# between machines and OpenCV / numpy builds, which can flip a corner or an inlier. It is NOT a
# tolerance for being behind: a final error is one draw of a drift on a 70-160 m extract, and a
# margin the size of that spread (10-20 %) would call a VO a quarter behind libviso2 "tied".
MARGIN = 1.02
#: where ours is above libviso2 * MARGIN now, with the figures measured (strict: flip when fixed).
#: Empty since the disparity offset is estimated (stereovo/disparity_offset.py): raw 0005 was
#: 4.88 % final / 2.73 % RMS against libviso2's 4.58 / 2.54 %, now 4.06 / 2.27 %.
BEHIND_LIBVISO2: dict[str, str] = {}


def ours_and_libviso2(kitti, name, ds, motions):
    """Our VO's metrics and libviso2's on the same frames, by the same evaluator (skips without its poses)."""
    from stereovo.evaluation import drive_metrics
    from stereovo.scoring import eval_pose_file

    anchor = kitti / "anchors" / "libviso2" / EXTRACTS[name][1]
    if not anchor.is_file():
        pytest.skip(f"{anchor} not found")
    ref = ds.reference.T_enu_cam0
    return drive_metrics(accumulate(ref[0], motions[1:]), ref), eval_pose_file(anchor, extract(kitti, name))["estimate"]


@pytest.mark.parametrize("name", list(EXTRACTS))
def test_final_and_rms_error_at_most_libviso2s_on_the_same_frames(name, kitti, request):
    if name in BEHIND_LIBVISO2:
        request.applymarker(pytest.mark.xfail(strict=True, reason=BEHIND_LIBVISO2[name]))
    ours, theirs = ours_and_libviso2(kitti, name, *run_vo(extract(kitti, name)))
    for what in ("final_horizontal_error_pct", "relative_horizontal_error_pct"):
        a, b = getattr(ours, what), getattr(theirs, what)
        assert a <= MARGIN * b, f"{name}: {what} ours {a:.3f} %, libviso2 {b:.3f} % (x {MARGIN})"


def test_without_the_disparity_offset_raw_0005_falls_behind_libviso2(kitti):
    """The comparison above can fail: with the offset not estimated (the mutant, the previous default)
    raw 0005 ends above libviso2's final error and RMS."""
    ds = open_dataset(extract(kitti, "raw"))
    cfg = Config()
    cfg.motion.estimate_disparity_offset = False
    ours, theirs = ours_and_libviso2(kitti, "raw", ds, front_end(ds, cfg))
    assert ours.final_horizontal_error_pct > MARGIN * theirs.final_horizontal_error_pct
    assert ours.relative_horizontal_error_pct > MARGIN * theirs.relative_horizontal_error_pct


# -- where the 2% bar met the references' own limits ---------------------------------------------
# On both extracts the VO-only 2 % final-error bar fails against the given reference, and the tests
# below show why: in each, the reference itself is inconsistent at that level, while the VO agrees
# with the independent measurements (OXTS velocities and gyros; the consistent part of the pose file).


def test_raw_reference_positions_disagree_with_their_own_velocities(kitti_raw_drive):
    """The OXTS position path is ~2.7% shorter than the OXTS velocity integral: a 2% bar on
    final position is below what this reference can judge."""
    ds = open_dataset(kitti_raw_drive)
    o, t = ds.oxts, ds.timestamps
    speed = np.hypot(o[:, 6], o[:, 7])
    integral = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))
    path = horizontal_distance(ds.reference.T_enu_cam0)
    assert integral / path - 1 > 0.02


def test_raw_vo_scale_and_heading_agree_with_oxts_velocity_and_gyro(vo_run):
    name, ds, motions = vo_run
    if name != "raw":
        pytest.skip("OXTS rates exist only on the raw extract")
    from scipy.spatial.transform import Rotation

    o, t = ds.oxts, ds.timestamps
    ms = motions[1:]
    vo_dist = sum(float(np.linalg.norm(m.T)) for m in ms)
    oxts_dist = float(np.sum(0.5 * (o[1:, 8] + o[:-1, 8]) * np.diff(t)))  # forward velocity vf
    assert abs(vo_dist / oxts_dist - 1) < 0.015
    # heading change: VO rotation about camera -y against the integrated OXTS yaw rate (wu, up)
    vo_yaw = float(np.degrees(sum(-Rotation.from_matrix(m.R_p_c.T).as_rotvec()[1] for m in ms)))
    gyro_yaw = float(np.degrees(np.sum(0.5 * (o[1:, 22] + o[:-1, 22]) * np.diff(t))))
    assert abs(vo_yaw - gyro_yaw) < 0.75, (vo_yaw, gyro_yaw)


def test_odometry_reference_start_is_not_a_car_motion(kitti_odometry_seq):
    """The pose file's first frames move camera 0 sideways at 0.3-0.45 m/s on a straight street
    (a 3 degree slip angle no car drives), decaying to the ~0.1 m/s of a slightly yawed mount
    from frame 15 on."""
    from stereovo.geometry import inv_T

    ds = open_dataset(kitti_odometry_seq)
    ref, t = ds.reference.T_enu_cam0, ds.timestamps
    lateral = np.array([(inv_T(ref[k + 1]) @ ref[k])[0, 3] / (t[k + 1] - t[k]) for k in range(len(ref) - 1)])
    assert np.abs(lateral[:8]).mean() > 0.3
    assert np.abs(lateral[:8]).mean() > 3 * np.median(np.abs(lateral[15:]))


def test_odometry_vo_within_two_percent_where_the_reference_is_consistent(kitti_odometry_seq):
    ds = open_dataset(kitti_odometry_seq).limit(15)
    motions = front_end(ds, Config())
    ref = ds.reference.T_enu_cam0
    T = accumulate(ref[0], motions[1:])
    err = float(np.linalg.norm(T[-1, :2, 3] - ref[-1, :2, 3]))
    assert err / horizontal_distance(ref) < 0.02


# -- NHC on real drives (the NHC issue): the filter's own model-error estimate ------------------------
#: VO+NHC horizontal RMS over VO's at most: 0.8 on the straight residential drive 0039, where NHC's
#: gate is open on 89 % of the epochs (the paper's filter made it 1.24x worse); no worse than VO where
#: the gate hardly opens (0005: 2 % of the epochs; sequence 00), to the 0.5 % a changed inlier moves it
NHC_BOUND = {"raw_0039": 0.8, "raw": 1.005, "odometry": 1.005}


@pytest.mark.parametrize("name", list(NHC_BOUND))
def test_nhc_helps_or_keeps_on_real_drives(name, kitti):
    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run

    ds, motions = run_vo(extract(kitti, name))
    r = run(ds, Config(), progress=False, motions=motions)
    ref = ds.reference.T_enu_cam0
    vo = drive_metrics(r.T_enu_vo, ref).horizontal_rms_m
    nhc = drive_metrics(r.T_enu_vo_nhc, ref).horizontal_rms_m
    assert nhc <= NHC_BOUND[name] * vo, f"{name}: VO+NHC {nhc:.3f} m RMS, VO {vo:.3f} m ({nhc / vo:.2f}x)"


@pytest.mark.parametrize("adaptive, holds", [(True, True), (False, False)])
def test_nhc_helps_on_0039_judged_by_its_oxts_rates(adaptive, holds, kitti):
    """The same bound on 0039 judged by its OXTS record's rates dead-reckoned (the sounder reference,
    results/kitti/reference_error.md: 0.64 measured), and its mutant, the paper's filter (1.44)."""
    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run

    ds, motions = run_vo(extract(kitti, "raw_0039"))
    ds = open_dataset(ds.root).use_reference("rates")  # the cached dataset keeps its recorded reference
    cfg = Config()
    cfg.filter.adaptive_model_error = adaptive
    r = run(ds, cfg, progress=False, motions=motions)
    ref = ds.reference.T_enu_cam0
    ratio = drive_metrics(r.T_enu_vo_nhc, ref).horizontal_rms_m / drive_metrics(r.T_enu_vo, ref).horizontal_rms_m
    assert (ratio <= NHC_BOUND["raw_0039"]) == holds, ratio


def test_papers_filter_is_the_mutant_on_0039(kitti):
    """Without the model-error estimate (the paper's filter) NHC makes 0039 worse than VO alone: the
    test above must be able to fail."""
    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run

    ds, motions = run_vo(extract(kitti, "raw_0039"))
    cfg = Config()
    cfg.filter.adaptive_model_error = False
    r = run(ds, cfg, progress=False, motions=motions)
    ref = ds.reference.T_enu_cam0
    assert drive_metrics(r.T_enu_vo_nhc, ref).horizontal_rms_m > drive_metrics(r.T_enu_vo, ref).horizontal_rms_m


@pytest.mark.parametrize("reference", ["poses", "rates"])
def test_turning_out_vos_direction_bias_lets_nhc_cut_more_on_0039(reference, kitti):
    """``[direction_bias] estimate`` (stereovo/direction_bias.py): on 0039's straights both VOs travel
    4.5-5.3 mrad left of camera 0's axis where the references put it at -0.4 / +3.2
    (results/kitti/error_sources.md); turned out, NHC no longer reads it as heading. Against both
    references the option's VO+NHC beats the default's (measured 0.58 / 0.36 of VO against 0.78 /
    0.64), and on the sounder one it is at most half of VO's; the wrong-way mutant is in
    tests/test_direction_bias.py."""
    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run

    ds, motions = run_vo(extract(kitti, "raw_0039"))
    ds = open_dataset(ds.root).use_reference(reference)
    ref = ds.reference.T_enu_cam0
    option = Config()
    option.direction_bias.estimate = True
    default, turned = (run(ds, cfg, progress=False, motions=motions) for cfg in (Config(), option))
    vo = drive_metrics(default.T_enu_vo, ref).horizontal_rms_m
    nhc, nhc_turned = (drive_metrics(r.T_enu_vo_nhc, ref).horizontal_rms_m for r in (default, turned))
    assert nhc_turned < nhc, f"{reference}: {nhc_turned / vo:.2f} of VO with the option, {nhc / vo:.2f} without"
    if reference == "rates":
        assert nhc_turned <= 0.5 * vo, nhc_turned / vo


@pytest.mark.parametrize("sign, helps", [(1.0, True), (-1.0, False)])
def test_the_column_scale_set_on_0005_helps_on_0039(sign, helps, kitti):
    """configs/kitti_2011_09_26.toml: the right image's column scale where VO's yaw-rate bias against
    raw 0005's gyros crosses zero (stereovo calibrate). Held out on 0039, the other drive of that
    calibration day, VO's RMS against its OXTS rates dead-reckoned is 0.58 of the default's
    (results/kitti/right_scale.md); at most 0.8 here. The mutant, the scale with its sign turned,
    makes 0039 worse (1.17 at +3e-4)."""
    from pathlib import Path

    from stereovo.evaluation import drive_metrics
    from stereovo.pipeline import run

    cfg = Config.from_toml(Path(__file__).resolve().parents[1] / "configs" / "kitti_2011_09_26.toml")
    cfg.motion.right_column_scale *= sign
    ds, default = run_vo(extract(kitti, "raw_0039"))
    ds = open_dataset(ds.root).use_reference("rates")
    scaled = front_end(ds, cfg)
    ref = ds.reference.T_enu_cam0
    rms = [drive_metrics(run(ds, c, progress=False, motions=m).T_enu_vo, ref).horizontal_rms_m
           for c, m in ((Config(), default), (cfg, scaled))]  # fmt: skip
    assert (rms[1] <= 0.8 * rms[0]) == helps, rms
