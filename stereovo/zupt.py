"""Beyond the paper (``[zupt] enabled``, off by default): the zero-velocity update.

When the VO velocity is below ``speed`` and consistent with standing still under its covariance
(chi-square with 3 dof below ``chi2``), the epoch observes z = 0 - (v_c, omega_ec_c) with H of
eq. 16 and R = sigma^2 I; NHC is then skipped for the epoch (a car at rest has no lateral velocity
to constrain beyond that).
"""

from __future__ import annotations

import numpy as np

from stereovo.config import ZUPTConfig
from stereovo.ekf import H_VO, Measurement, UpdateResult
from stereovo.measurement import UpdateContext
from stereovo.vo_update import VOUpdate


def zupt_gate(v_c: np.ndarray, R_v: np.ndarray, cfg: ZUPTConfig) -> bool:
    """True when the VO velocity is consistent with standing still: below ``cfg.speed`` and
    within the chi-square(3) gate ``cfg.chi2`` of its covariance R_v."""
    v_c = np.asarray(v_c, dtype=float)
    if not cfg.enabled or float(np.linalg.norm(v_c)) >= cfg.speed:
        return False
    return float(v_c @ np.linalg.solve(R_v, v_c)) < cfg.chi2


def zupt_measurement(v_c: np.ndarray, omega_ec_c: np.ndarray, cfg: ZUPTConfig) -> Measurement:
    """Zero velocity and zero angular rate: z = 0 - (v_c, omega_ec_c), H of eq. 16."""
    z = -np.concatenate([v_c, omega_ec_c]).reshape(-1, 1)
    return Measurement(z, H_VO, np.eye(6) * cfg.sigma**2, "zupt")


class ZUPTUpdate:
    """The zero-velocity update, gated on this epoch's VO velocity and its covariance (VO's R)."""

    name = "zupt"
    stage = "rates"

    def __init__(self, cfg: ZUPTConfig, vo: VOUpdate):
        self.cfg, self.vo = cfg, vo

    def measurement(self, ctx: UpdateContext) -> Measurement | None:
        if self.vo.R is None or not zupt_gate(ctx.v_vo, self.vo.R[:3, :3], self.cfg):
            return None
        return zupt_measurement(ctx.v_vo, ctx.omega_vo, self.cfg)

    def after_update(self, ctx: UpdateContext, result: UpdateResult) -> None:
        pass
