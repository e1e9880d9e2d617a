"""Beyond the paper (``[direction_bias] estimate``): VO's bias in the direction of travel, learned on
NHC's straights and turned out of every motion's velocity before the filter uses it.

On the real KITTI extracts two unrelated VOs (ours, libviso2) agree to 1 mrad on a direction of
travel in camera 0 that points 2-5 mrad left of the optical axis on the straights, where the
testbench's VO is within 0.4 mrad of its exact truth and the recording days' ground truth over
whole sequences within 0.3-3 mrad of the axis (``results/kitti/error_sources.md``). A rotation of
camera 0's frame about its down axis (as a principal-point error would make) moves no image motion
of a rigid scene, so VO cannot see it; it turns every translation by the same angle and costs
nothing in rotation. NHC sees it as a lateral velocity on every straight, but takes it for the
noise R_pnp describes, which comes with a correlated yaw-rate error, and steers the heading by it
(0039: rotation part of the error 0.052 -> 0.137 %).

Here the bias is the angle b = atan2(v_x, v_z) of VO's velocity (eq. 6) at NHC's point (its lever
arm) over the straight epochs (|omega_y| below ``max_yaw_rate``, a quarter of NHC's gate: at the gate,
a camera 2.7 m ahead of the rear axle moves sideways at 5 cm/s; forward speed above ``min_speed``), a
constant with a zero-mean prior (:class:`DirectionBiasEstimate`); each epoch's v_c is turned by -b,
from the epochs before it only, and NHC's lateral variance grows by v_z^2 var(b): while b is still
uncertain, what is left of it is an error of v_x that no yaw-rate error comes with, which NHC must
not read through R_pnp's correlation as heading (a permanent one: NHC never sees heading again). It rests on NHC's
assumption with the mount as configured: a camera truly misaligned on the vehicle would be turned
onto the vehicle's axis too (``[mount_yaw]`` is the choice for that case; the two are exclusive).
R_pnp is not turned (milliradians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stereovo.config import DirectionBiasConfig, NHCConfig
from stereovo.nhc import constrained_velocity


def turn_velocity(v_c: np.ndarray, b: float) -> np.ndarray:
    """v_c turned about camera 0's down axis so that its direction atan2(v_x, v_z) falls by ``b`` (rad)."""
    c, s = np.cos(b), np.sin(b)
    x, y, z = np.asarray(v_c, dtype=float)
    return np.array([x * c - z * s, y, z * c + x * s])


@dataclass
class DirectionBiasEstimate:
    """b as a constant with a Gaussian prior N(0, prior_sigma^2), observed each counted epoch as
    a_k = atan2(v_x, v_z) = b + noise of variance sigma_a^2 (the sample variance of the a_k counted,
    ``prior_sigma`` until there are 3): posterior mean ``sum(a) / (n + sigma_a^2 / prior_sigma^2)``
    and variance ``1 / (1 / prior_sigma^2 + n / sigma_a^2)``."""

    cfg: DirectionBiasConfig
    nhc: NHCConfig  # where NHC's constraint holds (lever arm, mid-interval)
    total: float = 0.0  # sum of a_k over the epochs counted (rad)
    total_sq: float = 0.0
    epochs: int = 0

    def _noise_variance(self) -> float:
        n = self.epochs
        if n < 3:
            return self.cfg.prior_sigma**2
        return max((self.total_sq - self.total**2 / n) / (n - 1), 1e-12)

    @property
    def value(self) -> float:
        """b (rad): the posterior mean."""
        if self.epochs == 0:
            return 0.0
        return self.total / (self.epochs + self._noise_variance() / self.cfg.prior_sigma**2)

    @property
    def variance(self) -> float:
        """The posterior variance of b (rad^2)."""
        return 1.0 / (1.0 / self.cfg.prior_sigma**2 + self.epochs / self._noise_variance())

    def add(self, v_vo: np.ndarray, omega_vo: np.ndarray, dt: float) -> bool:
        """Count one OK epoch's VO motion if it is straight (|omega_y| below ``max_yaw_rate``) and fast
        enough; its direction is that of the velocity at NHC's point (``[nhc] lever_arm``). True if counted."""
        h = constrained_velocity(v_vo, omega_vo, dt, self.nhc)[0]
        if abs(float(omega_vo[1])) >= self.cfg.max_yaw_rate or float(h[2]) < self.cfg.min_speed:
            return False
        a = float(np.arctan2(h[0], h[2]))
        self.total += a
        self.total_sq += a * a
        self.epochs += 1
        return True

    def state(self) -> tuple[float, float, int]:
        return self.total, self.total_sq, self.epochs

    def restore(self, state: tuple[float, float, int]) -> None:
        self.total, self.total_sq, self.epochs = state
