"""The filter's measurement interface: each update is a small object that carries its own model.

An epoch of :class:`stereovo.filter.VONHCFilter` asks each of its measurement models, in order, for
this epoch's :class:`~stereovo.ekf.Measurement` (z, H, R, a name and an optional chi-square gate),
applies it, and tells the model what came of it. The models and their modules:

=========  ==========================  =======  ==================================================
name       class                       stage    equation
=========  ==========================  =======  ==================================================
``vo``     stereovo.vo_update.VOUpdate  rates    eq. 15-16: Z = 0, H_VO, R = A R_pnp A^T
``zupt``   stereovo.zupt.ZUPTUpdate     rates    beyond the paper: v_c = 0, omega_ec_c = 0
``nhc``    stereovo.nhc.NHCUpdate       rates    eq. 17-18: 0 - v_x (, 0 - v_y), behind its gate
``gnss``   stereovo.gnss                pose     beyond the paper: the antenna position
=========  ==========================  =======  ==================================================

``stage`` decides where in the epoch a model acts (PAPER-NOTES note 6): a ``"rates"`` update
corrects v_c and omega_ec_c BEFORE they move the pose (the paper's VO and NHC: applied after
mechanising, they could no longer reach the pose); a ``"pose"`` update observes the pose at the
epoch's end, after mechanisation and propagation (a position fix at t_k).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from stereovo.ekf import Measurement, UpdateResult
from stereovo.types import Motion

__all__ = ["Measurement", "MeasurementModel", "Stage", "UpdateContext", "UpdateResult", "find"]

Stage = Literal["rates", "pose"]


@dataclass(frozen=True)
class UpdateContext:
    """What a measurement model may read when the epoch asks it for its measurement."""

    motion: Motion  # this epoch's motion (any status for a "pose" model; OK for a "rates" one)
    t: float  # time of the pose the filter holds now: t_k - dt for "rates" (update first), t_k for "pose"
    dt: float
    v_vo: np.ndarray  # eq. 6 (zeros on a failed epoch)
    omega_vo: np.ndarray  # eq. 9
    r_e: np.ndarray  # nominal camera-0 position, ECEF (m)
    R_c_e: np.ndarray  # nominal rotation camera -> ECEF
    v_c: np.ndarray  # nominal rates of the interval
    omega_ec_c: np.ndarray
    P: np.ndarray  # error covariance now (12x12; 13x13 with the mount yaw)
    mount_yaw: float  # the mount yaw NHC uses (configured or estimated), rad
    applied: tuple[str, ...]  # names of the updates applied so far this epoch


class MeasurementModel(Protocol):
    """A source of measurements of the error state (stereovo.ekf's state, true minus estimated)."""

    name: str
    stage: Stage

    def measurement(self, ctx: UpdateContext) -> Measurement | None:
        """This epoch's measurement, or None where the model has none (gate closed, no fix)."""

    def after_update(self, ctx: UpdateContext, result: UpdateResult) -> None:
        """Told what came of the update (state kept across epochs: gates, estimates)."""


def find(results: tuple[UpdateResult, ...] | list[UpdateResult], name: str) -> UpdateResult | None:
    """The accepted update named ``name`` among an epoch's results, or None."""
    return next((r for r in results if r.name == name and r.accepted), None)
