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
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    klt_window: int = 13  # pyramidal Lucas-Kanade window (px)
    klt_levels: int = 3  # pyramid levels above the image for an unguided pass (stereo of new corners: +1)
    klt_levels_guided: int = 1  # for passes that start from a prediction (KLT cost grows with levels)
    klt_iterations: int = 15
    klt_epsilon: float = 0.01
    max_row_difference: float = 1.5  # px, left-right on the rectified pair
    min_disparity: float = 0.5  # px
    circular_threshold: float = 1.0  # px, prev-left -> cur-left -> cur-right -> prev-right -> prev-left
    min_texture_std: float = 2.0  # grey levels: below this a frame counts as blank


@dataclass
class MotionConfig:
    """RANSAC + Gauss-Newton over both current images (eq. 1-4)."""

    ransac_iterations: int = 50  # the paper's 50
    sample_size: int = 3  # points per hypothesis
    inlier_threshold: float = 2.0  # px, reprojection error in both images
    gn_iterations: int = 10  # Gauss-Newton iterations on the final inlier set
    gn_sample_iterations: int = 5  # Gauss-Newton iterations per RANSAC hypothesis
    min_inliers: int = 12
    # weight matrix P of eq. 3-4: "identity" (the paper), or "triangulation": each point's current
    # pixels weighted by the inverse of their covariance including the previous stereo
    # triangulation error propagated through the motion (motion.triangulation_whitening)
    weighting: str = "identity"
    max_depth: float = 80.0  # m; points farther away carry little translation
    seed: int = 0  # RANSAC random generator seed (runs are reproducible)


@dataclass
class FilterConfig:
    """The 12-state error-state EKF (eq. 10-16)."""

    # process noise densities of the random-walk velocity and angular-rate errors (eq. 12);
    # "large" so that the PnP information dominates (paper, section 3.2)
    q_velocity: float = 10.0  # (m/s)^2 / s
    q_angular_rate: float = 1.0  # (rad/s)^2 / s
    # initial uncertainty (the paper assumes the initial state known)
    p0_position: float = 1e-6  # m^2
    p0_velocity: float = 1.0  # (m/s)^2
    p0_attitude: float = 1e-8  # rad^2
    p0_angular_rate: float = 1.0  # (rad/s)^2
    use_pnp_correlation: bool = True  # False: block-diagonal R (ablation)


@dataclass
class NHCConfig:
    """The non-holonomic constraint (eq. 17-18) and its gate."""

    enabled: bool = True
    yaw_rate_threshold: float = 0.05  # rad/s: |omega_y| above this switches NHC off
    lateral_sigma: float = 0.05  # m/s, noise of the v_x = 0 pseudo-measurement
    vertical: bool = False  # also constrain v_y (the two-row form of eq. 17)
    vertical_sigma: float = 0.05  # m/s


@dataclass
class Config:
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    nhc: NHCConfig = field(default_factory=NHCConfig)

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
                if key not in fields:
                    raise StereoVOError(f"{source}: unknown key {key!r} in [{section}] (have {', '.join(fields)})")
                default = getattr(target, key)
                if isinstance(default, bool) and not isinstance(value, bool):
                    raise StereoVOError(f"{source}: [{section}] {key} must be true or false")
                if isinstance(default, (int, float)) and not isinstance(default, bool):
                    if not isinstance(value, (int, float)) or isinstance(value, bool):
                        raise StereoVOError(f"{source}: [{section}] {key} must be a number")
                    value = type(default)(value) if isinstance(default, float) or float(value).is_integer() else value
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

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
