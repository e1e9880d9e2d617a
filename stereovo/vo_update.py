"""The VO measurement of eq. 15-16 as a measurement model, with the model error on R_pnp.

The nominal v_c and omega_ec_c of an epoch ARE the VO values (eq. 6, 9), so Z = 0: the update
only shapes P, coupling dv_c and domega_ec_c through R_pnp's translation-rotation block (eq. 15).
Beyond the paper (``[filter] adaptive_model_error``): R_pnp plus the VO error eq. 4 cannot see,
estimated from the NHC innovations (stereovo/model_error.py).
"""

from __future__ import annotations

import numpy as np

from stereovo.config import FilterConfig
from stereovo.ekf import Measurement, UpdateResult, vo_measurement
from stereovo.errors import StereoVOError
from stereovo.measurement import UpdateContext
from stereovo.model_error import ModelErrorEstimate
from stereovo.types import Motion


def check_motion(m: Motion) -> None:
    """Reject a motion the filter cannot use, naming its frame."""
    where = f"frame {m.index} (t={m.t})"
    angles, T = np.asarray(m.angles, dtype=float), np.asarray(m.T, dtype=float)
    if angles.shape != (3,) or T.shape != (3,) or not (np.isfinite(angles).all() and np.isfinite(T).all()):
        raise StereoVOError(f"{where}: motion angles {angles} / T {T} must be 3 finite numbers each")
    if m.R_pnp is None:
        raise StereoVOError(f"{where}: an OK motion must carry R_pnp (6x6)")
    R = np.asarray(m.R_pnp, dtype=float)
    if R.shape != (6, 6) or not np.isfinite(R).all():
        raise StereoVOError(f"{where}: R_pnp must be a finite 6x6 matrix, got shape {R.shape}")
    if float(np.abs(R - R.T).max()) > 1e-9 * float(np.abs(R).max()) or float(np.diag(R).min()) <= 0.0:
        raise StereoVOError(f"{where}: R_pnp must be symmetric with a positive diagonal")


class VOUpdate:
    """Eq. 15-16 each OK epoch; ``R_pnp_rates`` keeps R = A R_pnp A^T without the model error (NHC's S_0)."""

    name = "vo"
    stage = "rates"

    def __init__(self, cfg: FilterConfig, model_error: ModelErrorEstimate | None = None):
        self.cfg = cfg
        self.model_error = model_error
        self.R_pnp_rates: np.ndarray | None = None  # this epoch's A R_pnp A^T (eq. 15)
        self.R: np.ndarray | None = None  # this epoch's R as applied (model error included)

    def measurement(self, ctx: UpdateContext) -> Measurement:
        m = ctx.motion
        check_motion(m)
        angles = np.asarray(m.angles, dtype=float)
        vo = vo_measurement(angles, ctx.dt, m.R_pnp, self.cfg.use_pnp_correlation)
        self.R_pnp_rates = vo.R
        me = self.model_error
        if me is not None and me.acts:  # else R_pnp as it is: no second measurement to build
            vo = vo_measurement(angles, ctx.dt, me.covariance(m.R_pnp, ctx.dt), self.cfg.use_pnp_correlation)
        self.R = vo.R
        return vo

    def after_update(self, ctx: UpdateContext, result: UpdateResult) -> None:
        pass
