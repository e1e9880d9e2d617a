"""One typed configuration, a section per module, loadable from TOML.

Every field has a default; a TOML file overrides any subset, e.g.::

    [tracking]
    max_features = 1500
    [nhc]
    enabled = true
    yaw_rate_threshold = 0.05
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args, get_type_hints

from stereovo.errors import StereoVOError


@dataclass
class TrackingConfig:
    """Corners, bucketing, KLT and the stereo/circular checks (section 2)."""

    grid_cols: int = 12  # bucketing grid over the image
    grid_rows: int = 4
    max_per_cell: int = 15  # cap of corners per bucket
    max_features: int = 1000  # cap of tracked features
    quality_level: float = 0.01  # Shi-Tomasi
    min_distance: int = 8  # px between corners
    block_size: int = 5  # Shi-Tomasi window
    klt_window: int = 11  # pyramidal Lucas-Kanade window (px)
    klt_levels: int = 3  # pyramid levels above the image for an unguided pass (stereo of new corners: +1)
    # levels for passes that start from a prediction; fewer would be cheaper, but on the simulated
    # drives 1 level instead of 3 doubled VO's error (coarse-to-fine keeps KLT out of false minima)
    klt_levels_guided: int = 3
    klt_iterations: int = 15
    klt_epsilon: float = 0.01
    max_row_difference: float = 1.5  # px, left-right on the rectified pair
    min_disparity: float = 0.5  # px
    circular_threshold: float = 1.0  # px, prev-left -> cur-left -> cur-right -> prev-right -> prev-left
    # True: search only the runs of grid cells with room (a third of the cap or more); the cost of the
    # corner measure follows the area searched. False: the whole image every frame
    detect_in_free_cells_only: bool = True
    quality_refresh_every: int = 10  # frames; free-cells search: re-measure the image's strongest corner
    min_texture_std: float = 2.0  # grey levels: below this a frame counts as blank


@dataclass
class MotionConfig:
    """RANSAC + Gauss-Newton over both current images (eq. 1-4)."""

    ransac_iterations: int = 50  # the paper's 50
    sample_size: int = 3  # points per hypothesis
    # px, reprojection error in each image (2.0 let in biased tracks); the final fit widens it to
    # 3.03 robust sigmas of its residuals where the noise is larger, so R_pnp stays honest
    inlier_threshold: float = 1.0
    gn_iterations: int = 10  # Gauss-Newton iterations on the final inlier set
    gn_sample_iterations: int = 5  # Gauss-Newton iterations per RANSAC hypothesis
    min_inliers: int = 12
    # weight matrix P of eq. 3-4: "identity" (the paper's P = I), "triangulation" (each point's
    # current pixels weighted by the inverse of their covariance including the previous stereo
    # triangulation error propagated through the motion, every pixel independent;
    # motion.triangulation_whitening; the default until 2026-12-22), or "tracking" (default, beyond
    # the paper): the same with the pixel-error covariance the tracker's passes make
    # (motion.tracking_chain: the current right pixel shares the temporal pass's error, which the
    # real extracts' residuals show, results/kitti/pixel_noise.md). No parameter fitted; chosen on the
    # KITTI-like long routes and raw 0039 (VO+NHC 0.75-0.79 of "triangulation"'s there, NHC / VO
    # 0.57-0.68), reported on the rest: clean 1384x1032 long routes 0.35-0.55 of it, clean 1242x375
    # 0.39-0.77, raw 0005 / sequence 00 1.00 / 0.97-0.98 (README, "Tracking weighting")
    weighting: Literal["triangulation", "identity", "tracking"] = "tracking"
    # observation rows per point (motion.py's docstring): "left" (default) (uL, vL, uR), immune to a
    # rectification's residual vertical disparity; "separate" the paper's (uL, vL, uR, vR), which
    # turns that residual into rotation-rate biases (-1.9 to -2.3 mrad/s of pitch on the KITTI raw
    # extracts; results/kitti/vo_bias.md)
    stereo_rows: Literal["left", "separate"] = "left"
    max_depth: float = 80.0  # m; points farther away carry little translation
    seed: int = 0  # RANSAC random generator seed (runs are reproducible)
    # the pair's unknown disparity offset (px; stereovo/disparity_offset.py): a right camera yawed by
    # psi against its calibration shifts the right image by fx * psi. Estimated online from each
    # epoch's two stereo pairs (no reference needed); results/kitti/disparity_offset.md holds what it
    # finds on the KITTI extracts and the simulated drives and what it changes there.
    # disparity_offset: the start value, or the fixed one.
    estimate_disparity_offset: bool = True
    disparity_offset: float = 0.0  # px, added to every right-image column
    disparity_offset_prior_epochs: float = 10.0  # weight of the start value, in epochs' information
    # px: the estimate is applied only once it is farther than this from the start value. On the clean
    # rendered drives of an exactly calibrated rig it ends at -0.012 to +0.004 px (an effect of the
    # renderer and tracker, not an offset: applying it doubled VO's 0.01-0.06 % errors there), on the
    # KITTI extracts at +0.04 to -0.25 px
    disparity_offset_floor: float = 0.03
    # beyond the paper, 0 by default: the right image's columns scaled about u0 before eq. 2,
    # u_R -> u0 + (1 + s) (u_R - u0) (disparity_offset.scale_right_columns): a relative horizontal scale
    # of the rectified pair that its calibration missed (the right image magnified by -s against the
    # left). No residual shows it (the motion takes it up): during forward motion it becomes a yaw-rate
    # bias, -1.1 mrad/s per 1e-3 of s on raw 0005 (-1.3 on its twin). Set it for a rig from a drive with
    # a gyro (python -m bench.right_scale; results/kitti/right_scale.md); |s| < 0.01
    right_column_scale: float = 0.0
    # beyond the paper, off by default: each image region's own pixel noise as the weight of eq. 3-4
    # (stereovo/regional_noise.py): column bands, the horizontal and vertical rows' running mean
    # squares apart. Better on the real extracts 0039 / 0005 and the KITTI-like long routes, worse on
    # 00 and on the clean world (results/kitti/regional_noise.md; README)
    regional_noise: bool = False
    regional_noise_bands: int = 10
    regional_noise_memory: float = 100.0  # epochs
    # beyond the paper: where the rotation comes from. "joint" (default): eq. 3's one fit of all six
    # parameters. "centre": rotation from a fit weighted by libviso2's reweighting (motion.centre_sigmas:
    # points near the image's vertical centre line up to 1 / centre_weight_floor times the weight of
    # those at the borders), translation re-fit with that rotation held and the default weights, R_pnp
    # eq. 4 at the result (motion.centre_rotation says why not the two-step estimator's own)
    rotation_from: Literal["joint", "centre"] = "joint"
    centre_weight_floor: float = 0.05  # libviso2's
    # beyond the paper, off by default: a track whose final-fit residuals keep one sign over the epochs
    # weighs less (stereovo/track_residuals.py): its rows' sigmas sqrt(1 + (mean residual / scale)^2)
    track_residual_weighting: bool = False
    track_residual_scale: float = 0.1  # px
    # beyond the paper, off by default (0): the share of a pixel row's error that a smooth field over
    # the image carries (stereovo/error_field.py): eq. 3's weight then counts a cluster of nearby
    # points as the correlated measurements they are. Nodes of the field's grid: (columns, rows)
    error_field_share: float = 0.0
    error_field_nodes: tuple[int, int] = (9, 3)
    # R_pnp: "eq4" (default) sigma^2 (H^T P H)^-1, every point's pixels equally noisy; "sandwich"
    # the heteroscedasticity-consistent covariance of the same fit (motion.sandwich_covariance)
    covariance: Literal["eq4", "sandwich"] = "eq4"


@dataclass
class FilterConfig:
    """The 12-state error-state EKF (eq. 10-16); docs/filter.md explains each choice."""

    # Process noise densities of the random-walk velocity and angular-rate errors (eq. 12): "large"
    # (paper, section 3.2) so that the PnP information of each epoch dominates. Per epoch the
    # variance added is q * dt: 10 (m/s)^2/s gives (1 m/s)^2 at 10 Hz against a VO velocity sigma of
    # a few cm/s; 1 (rad/s)^2/s gives (0.32 rad/s)^2 against a VO rate sigma of a few mrad/s.
    q_velocity: float = 10.0  # (m/s)^2 / s
    q_angular_rate: float = 1.0  # (rad/s)^2 / s
    # Initial uncertainty; the paper assumes the initial position, velocity and attitude known.
    p0_position: float = 1e-6  # m^2
    p0_velocity: float = 1.0  # (m/s)^2
    p0_attitude: float = 1e-8  # rad^2
    p0_angular_rate: float = 1.0  # (rad/s)^2
    use_pnp_correlation: bool = True  # False: R_pnp's translation-rotation block dropped (ablation)
    # An epoch whose Motion is not OK (no R_pnp): True mechanises with the last corrected v_c and
    # omega_ec_c (constant velocity) and lets Q inflate P; False holds the pose, as VO alone does.
    coast_on_failure: bool = True
    # Epoch order. "update_first" (default): VO and NHC updates, feedback, THEN mechanise with the
    # corrected v_c and omega_ec_c. "mechanise_first": the literal reading of eq. 14 (mechanise with
    # the raw VO, then predict and update), with which NHC cannot reach the pose (PAPER-NOTES
    # note 6); kept for the ablation that shows it.
    order: Literal["update_first", "mechanise_first"] = "update_first"
    # Beyond the paper (stereovo/model_error.py): VO's per-epoch error beyond R_pnp, estimated from
    # the NHC innovations of the last model_error_window NHC epochs (none before
    # model_error_min_epochs): R_pnp scaled as a whole by up to model_error_scale_cap^2 (its
    # correlations kept), the rest added to its translation block as a floor. It is zero where VO
    # errs no more than R_pnp says (the clean simulated drives); False: the paper's filter.
    adaptive_model_error: bool = True
    model_error_window: int = 100  # NHC epochs
    model_error_min_epochs: int = 10
    # the factor on R_pnp's sigmas that exact truth measures on the rendered long routes with the
    # kitti profile (NEES 16.9-18.4 against 6: 1.68-1.75); 1: all of the excess in the floor
    model_error_scale_cap: float = 1.7
    # Beyond the paper, off by default (stereovo/vo_rate_bias.py): VO's angular-rate bias as more
    # error states (one per axis of vo_rate_bias_axes), a constant with a slow random walk that the
    # VO update sees beside the rate (VO measures omega + b) and nothing else does, so that only an absolute measurement (GNSS)
    # makes it observable: through the heading it builds while fixes arrive, for the outages after.
    # On the real extracts VO's yaw rate runs 0.2-0.7 mrad/s off the gyro (results/kitti/vo_motion.md).
    estimate_vo_rate_bias: bool = False
    # which of VO's rates carry a bias state: the pitch and yaw rates (camera x and y), or the yaw
    # rate alone, or all three. A fix sees a roll-rate bias only through the lever arm (a roll of
    # the antenna about camera 0): on the KITTI-like tunnel with "all" it wandered to -5 +- 1.7
    # mrad/s, which through the next turns took the 121 s outage 36 m off (5.5 m with pitch_yaw)
    vo_rate_bias_axes: Literal["pitch_yaw", "yaw", "all"] = "pitch_yaw"
    vo_rate_bias_sigma: float = 0.002  # rad/s, prior sigma per axis
    vo_rate_bias_q: float = 1e-10  # (rad/s)^2 / s: 0.08 mrad/s of random walk per minute


@dataclass
class NHCConfig:
    """The non-holonomic constraint (eq. 17-18) and its gate."""

    enabled: bool = True
    # |omega_y| (the epoch's VO yaw rate) above this switches NHC off. Default from the synthetic
    # sweep of bench/sweep_nhc_threshold.py (docs/filter.md); re-run it on simulated and KITTI drives.
    yaw_rate_threshold: float = 0.02  # rad/s
    # Beyond the paper, off by default: gate on the mean omega_y of gate_window OK epochs, and with
    # gate_previous on the epochs BEFORE this one. In a curve whose yaw rate is near the threshold,
    # the paper's gate (this epoch's own omega_y) selects the epochs whose yaw-rate error has one
    # sign, and through the v-omega correlation NHC then leaves a heading bias; a gate that does not
    # depend on this epoch's VO noise cannot select on it (docs/filter.md).
    gate_window: int = 1
    gate_previous: bool = False
    lateral_sigma: float = 0.01  # m/s, noise of the v_x = 0 pseudo-measurement (eq. 18)
    vertical: bool = False  # also constrain v_y (the two-row form of eq. 17)
    vertical_sigma: float = 0.02  # m/s
    # Beyond the paper, off by default. Express the constraint at the rear axle, where a car's lateral
    # velocity is zero: lever_arm is the vector camera -> rear-axle midpoint in the camera frame (m;
    # x right, y down, z forward, e.g. [0, 1.4, -1.1]). mid_interval evaluates the velocity in the
    # frame halfway through the epoch instead of at its end (removes the chord term of note 7).
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mid_interval: bool = False


@dataclass
class ZUPTConfig:
    """Beyond the paper, off by default: the zero-velocity update (stereovo/zupt.py), applied when the
    VO velocity is below ``speed`` and consistent with zero under its covariance (chi-square with 3
    dof below ``chi2``); NHC is then skipped for the epoch."""

    enabled: bool = False
    speed: float = 0.2  # m/s
    chi2: float = 11.34  # 99 % of chi-square(3)
    sigma: float = 0.005  # m/s (and rad/s for the angular rate)


@dataclass
class MountYawConfig:
    """Beyond the paper, off by default: the camera-to-vehicle mount yaw delta (docs/PAPER-NOTES.md note 8).

    delta > 0: the camera points LEFT of the vehicle's forward axis (a yaw about the vehicle's up
    axis; the simulator's mount_rpy_deg[2] in radians). NHC then constrains the vehicle's lateral
    velocity v_x cos(delta) - v_z sin(delta) instead of the camera's v_x. ``value`` is the prior (or,
    without estimation, the known) delta; 0 with estimation off is the paper's NHC exactly. With
    ``estimate`` the error filter carries d_delta as a 13th state (stereovo/mount_yaw.py,
    docs/filter.md "Mount yaw"), observed by NHC on gated epochs faster than ``min_speed``.
    """

    estimate: bool = False
    value: float = 0.0  # rad
    sigma: float = 0.035  # rad (2 degrees), prior sigma of delta
    q: float = 1e-12  # rad^2/s, random walk of delta (0.2 mrad = 0.01 deg in 10 h)
    min_speed: float = 2.0  # m/s, |v_c| below this: NHC does not update delta
    # The filter with delta estimated runs beside the one with delta = value fixed; the epochs
    # report the first once ln p(NHC innovations | estimated) - ln p(... | fixed) exceeds this
    # (nats; 0 = equal prior odds). Estimating delta costs NHC most of its position gain when the
    # mount is in fact aligned (docs/filter.md), so it is used only where the data ask for it.
    min_log_evidence: float = 0.0  # nats


@dataclass
class DirectionBiasConfig:
    """Beyond the paper, off by default: VO's bias in the direction of travel, learned on NHC's
    straights and turned out of every motion's velocity before the filter (stereovo/direction_bias.py).

    It rests on the camera being aligned with the vehicle as ``[mount_yaw] value`` says; it cannot be
    combined with ``[mount_yaw] estimate``, which explains the same lateral velocity the other way.
    """

    estimate: bool = False
    # prior sigma of b (rad): the size of the direction bias of VO on real KITTI frames, 2-5 mrad
    prior_sigma: float = 0.005
    max_yaw_rate: float = 0.005  # rad/s: epochs turning faster are not counted
    min_speed: float = 2.0  # m/s: slower epochs are not counted


@dataclass
class GNSSConfig:
    """Beyond the paper: GNSS position updates where the drive has a GNSS stream (issue 17, stereovo/gnss.py)."""

    enabled: bool = False
    # camera 0 -> antenna in the camera frame (m; x right, y down, z forward), used where
    # lever_arm_source = "config"; "calibration" (default) takes the OXTS unit's origin from the
    # drive's calibration (T_cam0_imu), which is the point the fixes describe (sim/gnss.py)
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lever_arm_source: Literal["calibration", "config"] = "calibration"
    # chi-square threshold on the NIS of a 3-D fix; above it the fix is rejected (99.9 % of
    # chi-square(3): a good fix is rejected once in a thousand, a multipath jump of 5 sigma is not let in)
    gate_chi2: float = 16.27
    gate: bool = True  # False: every fix applied (the gate's mutant in tests/test_gnss.py)
    # s: after this long without an applied fix (an outage, or every fix rejected), fixes are applied
    # ungated until one passes the gate again: the filter's P does not grow with VO's real drift, so
    # the first fixes after an outage would fail the gate, and a multipath jump lasts seconds
    gate_reset_s: float = 10.0  # above the 2-8 s of the simulated multipath jumps (sim/gnss.py)
    sigma_scale: float = 1.0  # the receiver's reported sigmas times this
    min_sigma: float = 0.01  # m, floor of each ENU sigma
    # Off by default: the receiver's slowly varying error (a DGPS's is most of its 0.4 m CEP, with a
    # correlation time of tens of seconds) as three first-order Gauss-Markov error states (ECEF,
    # receiver_error_sigma per axis, receiver_error_tau); each fix's R is then its reported variance
    # less receiver_error_sigma^2 (floored at min_sigma). Without them the filter takes the error's
    # slow wander as white noise and turns it into heading and, with estimate_vo_rate_bias, into b
    receiver_error: bool = False
    receiver_error_sigma: float = 0.33  # m per axis (the simulated and OXTS-made DGPS: 0.33 m, tau 30 s)
    receiver_error_tau: float = 30.0  # s
    max_time_offset: float = 0.005  # s: a fix applies at the epoch whose end time is this close to it
    # A real drive without a gnss/ folder (KITTI raw): a stream made from the reference with this
    # receiver's noise ("rtk", "dgps", "standard"; "" = none), at reference_rate_hz, with seed
    # reference_seed, and no fix inside the windows of `outages` (s from the first frame)
    from_reference: Literal["", "rtk", "dgps", "standard"] = ""
    reference_rate_hz: float = 1.0
    reference_seed: int = 0
    outages: tuple = field(default=(), metadata={"windows": True})  # [[t0, t1], ...] seconds


#: Smallest allowed value of a numeric key, and whether the bound itself is allowed; checked when a
#: configuration is read (:meth:`Config.from_dict`), so that a bad value stops the run before the
#: first frame with the key named. Every float must also be finite (TOML allows nan and inf).
LIMITS: dict[tuple[str, str], tuple[float, bool]] = {
    ("tracking", "grid_cols"): (1, True), ("tracking", "grid_rows"): (1, True),
    ("tracking", "max_per_cell"): (1, True), ("tracking", "max_features"): (1, True),
    ("tracking", "quality_level"): (0.0, False), ("tracking", "min_distance"): (0, True),
    ("tracking", "block_size"): (1, True), ("tracking", "klt_window"): (3, True),
    ("tracking", "klt_levels"): (0, True), ("tracking", "klt_levels_guided"): (0, True),
    ("tracking", "klt_iterations"): (1, True), ("tracking", "klt_epsilon"): (0.0, False),
    ("tracking", "max_row_difference"): (0.0, True), ("tracking", "min_disparity"): (0.0, True),
    ("tracking", "circular_threshold"): (0.0, False), ("tracking", "quality_refresh_every"): (1, True),
    ("tracking", "min_texture_std"): (0.0, True),
    ("motion", "ransac_iterations"): (1, True), ("motion", "sample_size"): (2, True),
    ("motion", "inlier_threshold"): (0.0, False), ("motion", "gn_iterations"): (1, True),
    ("motion", "gn_sample_iterations"): (1, True), ("motion", "min_inliers"): (1, True),
    ("motion", "max_depth"): (0.0, False), ("motion", "seed"): (0, True),
    ("motion", "disparity_offset_prior_epochs"): (0.0, True), ("motion", "disparity_offset_floor"): (0.0, True),
    ("motion", "regional_noise_bands"): (1, True), ("motion", "regional_noise_memory"): (0.0, False),
    ("motion", "centre_weight_floor"): (0.0, False),
    ("filter", "q_velocity"): (0.0, True), ("filter", "q_angular_rate"): (0.0, True),
    ("filter", "p0_position"): (0.0, True), ("filter", "p0_velocity"): (0.0, True),
    ("filter", "p0_attitude"): (0.0, True), ("filter", "p0_angular_rate"): (0.0, True),
    ("filter", "model_error_window"): (1, True), ("filter", "model_error_min_epochs"): (1, True),
    ("filter", "model_error_scale_cap"): (1.0, True), ("motion", "track_residual_scale"): (0.0, False),
    ("filter", "vo_rate_bias_sigma"): (0.0, False), ("filter", "vo_rate_bias_q"): (0.0, True),
    ("nhc", "yaw_rate_threshold"): (0.0, True), ("nhc", "gate_window"): (1, True),
    ("nhc", "lateral_sigma"): (0.0, False), ("nhc", "vertical_sigma"): (0.0, False),
    ("zupt", "speed"): (0.0, True), ("zupt", "chi2"): (0.0, False), ("zupt", "sigma"): (0.0, False),
    ("direction_bias", "prior_sigma"): (0.0, False), ("direction_bias", "max_yaw_rate"): (0.0, False), ("direction_bias", "min_speed"): (0.0, True),
    ("mount_yaw", "sigma"): (0.0, True), ("mount_yaw", "q"): (0.0, True), ("mount_yaw", "min_speed"): (0.0, True),
    ("gnss", "gate_chi2"): (0.0, False), ("gnss", "sigma_scale"): (0.0, False), ("gnss", "min_sigma"): (0.0, True),
    ("gnss", "receiver_error_sigma"): (0.0, False), ("gnss", "receiver_error_tau"): (0.0, False),
    ("gnss", "gate_reset_s"): (0.0, False), ("gnss", "max_time_offset"): (0.0, True), ("gnss", "reference_rate_hz"): (0.0, False),
    ("gnss", "reference_seed"): (0, True),
    ("motion", "error_field_share"): (0.0, True), ("motion", "right_column_scale"): (-0.01, False),
}  # fmt: skip
#: Largest allowed value of a numeric key (excluded), checked as LIMITS are.
UPPER_LIMITS: dict[tuple[str, str], float] = {("motion", "error_field_share"): 1.0, ("motion", "right_column_scale"): 0.01}
#: Keys that moved to their own section, for a clear error on an older configuration file.
MOVED: dict[tuple[str, str], tuple[str, str]] = {
    ("nhc", "zupt"): ("zupt", "enabled"), ("nhc", "zupt_speed"): ("zupt", "speed"),
    ("nhc", "zupt_chi2"): ("zupt", "chi2"), ("nhc", "zupt_sigma"): ("zupt", "sigma"),
    ("nhc", "estimate_mount_yaw"): ("mount_yaw", "estimate"), ("nhc", "mount_yaw"): ("mount_yaw", "value"),
    ("nhc", "mount_yaw_sigma"): ("mount_yaw", "sigma"), ("nhc", "mount_yaw_q"): ("mount_yaw", "q"),
    ("nhc", "mount_yaw_min_speed"): ("mount_yaw", "min_speed"),
    ("nhc", "mount_yaw_min_log_evidence"): ("mount_yaw", "min_log_evidence"),
}  # fmt: skip


def choices(section_type: type, key: str) -> tuple[str, ...] | None:
    """The allowed values of a text key: the arguments of its ``Literal`` type (None: any text)."""
    hint = get_type_hints(section_type).get(key)
    return get_args(hint) if getattr(hint, "__origin__", None) is Literal else None



def _check_value(source: str, section: str, key: str, value: Any, allowed: tuple[str, ...] | None = None,
                 infinite: bool = False) -> None:  # fmt: skip
    """Refuse a value the modules cannot use, naming the file, the section and the key (``infinite``:
    an infinite number passes, as code may set one, e.g. an NHC gate that is always open)."""
    where = f"{source}: [{section}] {key}"
    if isinstance(value, float) and not math.isfinite(value) and not (infinite and not math.isnan(value)):
        raise StereoVOError(f"{where} must be a finite number, got {value}")
    if isinstance(value, tuple) and not all(math.isfinite(v) for w in value for v in (w if isinstance(w, tuple) else (w,))):
        raise StereoVOError(f"{where} must hold finite numbers, got {list(value)}")
    if (section, key) in LIMITS:
        lo, inclusive = LIMITS[(section, key)]
        if value < lo or (value == lo and not inclusive):
            raise StereoVOError(f"{where} must be {'at least' if inclusive else 'greater than'} {lo}, got {value}")
    if (section, key) in UPPER_LIMITS and value >= UPPER_LIMITS[(section, key)]:
        raise StereoVOError(f"{where} must be less than {UPPER_LIMITS[(section, key)]}, got {value}")
    if allowed is not None and value not in allowed:
        have = " or ".join(repr(c) for c in allowed)
        raise StereoVOError(f"{where} must be {have}, got {value!r}")


def _windows(source: str, section: str, key: str, value: Any) -> tuple[tuple[float, float], ...]:
    """A list of [start, end] pairs with 0 <= start < end, sorted."""
    where = f"{source}: [{section}] {key}"
    if not isinstance(value, (list, tuple)):
        raise StereoVOError(f"{where} must be a list of [start, end] pairs")
    out = []
    for i, w in enumerate(value):
        ok = isinstance(w, (list, tuple)) and len(w) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in w)
        if not ok or not 0 <= w[0] < w[1]:
            raise StereoVOError(f"{where}[{i}] = {w!r} must be [start, end] with 0 <= start < end")
        out.append((float(w[0]), float(w[1])))
    return tuple(sorted(out))


@dataclass
class Config:
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    nhc: NHCConfig = field(default_factory=NHCConfig)
    zupt: ZUPTConfig = field(default_factory=ZUPTConfig)
    mount_yaw: MountYawConfig = field(default_factory=MountYawConfig)
    direction_bias: DirectionBiasConfig = field(default_factory=DirectionBiasConfig)
    gnss: GNSSConfig = field(default_factory=GNSSConfig)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> Config:
        cfg = cls()
        for section, values in data.items():
            if section not in {f.name for f in dataclasses.fields(cls)}:
                raise StereoVOError(f"{source}: unknown section [{section}]")
            if not isinstance(values, dict):
                raise StereoVOError(f"{source}: [{section}] must be a table")
            target = getattr(cfg, section)
            fields = {f.name: f for f in dataclasses.fields(target)}
            for key, value in values.items():
                if (section, key) in MOVED:
                    new_section, new_key = MOVED[(section, key)]
                    raise StereoVOError(f"{source}: [{section}] {key} has moved: write it as [{new_section}] {new_key}")
                if key not in fields:
                    raise StereoVOError(f"{source}: unknown key {key!r} in [{section}] (have {', '.join(fields)})")
                default = getattr(target, key)
                if isinstance(default, bool) and not isinstance(value, bool):
                    raise StereoVOError(f"{source}: [{section}] {key} must be true or false")
                if isinstance(default, (int, float)) and not isinstance(default, bool):
                    if not isinstance(value, (int, float)) or isinstance(value, bool):
                        raise StereoVOError(f"{source}: [{section}] {key} must be a number")
                    if isinstance(default, int) and not (math.isfinite(value) and float(value).is_integer()):
                        raise StereoVOError(f"{source}: [{section}] {key} must be a whole number, got {value}")
                    value = type(default)(value)
                if isinstance(default, str) and not isinstance(value, str):
                    raise StereoVOError(f"{source}: [{section}] {key} must be a string")
                if fields[key].metadata.get("windows"):  # time windows, e.g. [gnss] outages = [[t0, t1], ...]
                    setattr(target, key, _windows(source, section, key, value))
                    continue
                if isinstance(default, tuple):  # fixed-length vectors, e.g. [nhc] lever_arm
                    ok = isinstance(value, (list, tuple)) and len(value) == len(default)
                    if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                        raise StereoVOError(f"{source}: [{section}] {key} must be a list of {len(default)} numbers")
                    value = tuple(float(v) for v in value)
                _check_value(source, section, key, value, choices(type(target), key))
                setattr(target, key, value)
        return cfg

    @classmethod
    def from_toml(cls, path: Path | str) -> Config:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise StereoVOError(f"config file {path} not found") from exc
        except tomllib.TOMLDecodeError as exc:
            raise StereoVOError(f"config file {path} does not parse: {exc}") from exc
        return cls.from_dict(data, str(path))

    def check(self, source: str = "config") -> Config:
        """Every key through the checks of :meth:`from_dict` (for a configuration built in code, where
        an infinite number is allowed: a file cannot hold one)."""
        for section in dataclasses.fields(self):
            target = getattr(self, section.name)
            for f in dataclasses.fields(target):
                _check_value(source, section.name, f.name, getattr(target, f.name), choices(type(target), f.name), True)
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
