"""Beyond the paper (``[mount_yaw] estimate``): the camera-to-vehicle mount yaw as a 13th error state,
and the choice between "estimated" and "fixed at the configured value" as a two-filter bank.

:class:`MountYawEKF` carries d_delta (index MOUNT = 12) beside the paper's 12 error states; NHC
observes it (:func:`stereovo.nhc.nhc_measurement` with ``estimated``), the VO update does not.
:class:`MountYawBank` runs the filter with the estimated mount and its twin with the configured
(fixed) mount over the same motions, sums the evidence of their NHC innovations, and reports each
epoch the one the evidence favours (docs/filter.md, "Mount yaw"): estimating delta costs NHC part of
its gain where the mount is in fact aligned, so it is used only where the data ask for it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np

from stereovo.config import Config, FilterConfig, MountYawConfig
from stereovo.ekf import AugmentedErrorStateEKF, ExtraStates, UpdateResult
from stereovo.errors import StereoVOError
from stereovo.measurement import find
from stereovo.nhc import MOUNT
from stereovo.types import Motion


def check_mount_yaw_config(config: Config) -> None:
    """Refuse mount-yaw settings the bank cannot use, naming the key: every key's own check
    (:meth:`Config.check`), and a prior that leaves delta free to be estimated."""
    cfg = config.check().mount_yaw
    if cfg.estimate and cfg.sigma <= 0.0:
        raise StereoVOError(f"[mount_yaw] sigma must be positive to estimate the mount yaw, got {cfg.sigma}")


class MountYawEKF(AugmentedErrorStateEKF):
    """The 12-state error filter augmented with the mount-yaw error d_delta (index MOUNT = 12).

    delta is a constant with a tiny random walk (``q``): Phi is the identity on it, the VO update
    does not see it, NHC does. The nominal delta lives here, beside its error, since only the
    feedback changes it.
    """

    def __init__(self, cfg: FilterConfig, mount: MountYawConfig):
        delta = ExtraStates([mount.sigma**2], [mount.q])
        delta.value = np.array([float(mount.value)])  # the nominal delta, which each feedback moves by d_delta
        super().__init__(cfg, [delta])
        self.mount = mount

    @property
    def mount_yaw(self) -> float:
        return float(self.blocks[0].value[0])

    @property
    def mount_yaw_sigma(self) -> float:
        return float(np.sqrt(self.kf.P[MOUNT, MOUNT]))


@dataclass
class EvidenceSums:
    """Running sums for the log evidence of "mount yaw estimated" (model 1) against "fixed" (model 0)
    over the epochs where both applied NHC (the same epochs: both gate on the VO's omega_y).

    ln p(y | model) = -1/2 sum(y^T (c S)^-1 y + ln det(c S)) + const; with a common scale c the
    ln c and constant terms cancel, leaving ``(nis0 - nis1) / (2 c) - (logdet1 - logdet0) / 2``.
    c is model 1's mean NIS per row (its residuals hold no mount bias), floored at 1: R_pnp is often
    too small (3x in sigma on the simulated drives) and would otherwise make every systematic VO
    lateral error decisive evidence for a mount yaw.
    """

    d_nis: float = 0.0  # sum of nis0 - nis1
    d_logdet: float = 0.0  # sum of logdet1 - logdet0
    nis1: float = 0.0
    rows: int = 0

    def add(self, nhc1: UpdateResult, nhc0: UpdateResult) -> None:
        self.d_nis += nhc0.nis - nhc1.nis
        self.d_logdet += float(np.linalg.slogdet(np.atleast_2d(nhc1.S))[1] - np.linalg.slogdet(np.atleast_2d(nhc0.S))[1])
        self.nis1 += nhc1.nis
        self.rows += len(nhc1.y)

    def log_evidence(self) -> float:
        if self.rows == 0:
            return 0.0
        c = max(1.0, self.nis1 / self.rows)
        return self.d_nis / (2.0 * c) - 0.5 * self.d_logdet


class MountYawBank:
    """Two filters over one motion stream: delta estimated, and delta fixed at ``[mount_yaw] value``.

    Both weigh VO alike: the fixed twin's model-error estimate (its NHC innovations are the
    paper's) serves both, so the evidence compares the mounts alone. Each epoch is that of the
    estimated model once the log evidence for it exceeds ``min_log_evidence``, else the fixed one's,
    carrying the estimate's fields all the same.
    """

    evidence_cls = EvidenceSums

    def __init__(self, T_ecef_cam0: np.ndarray, config: Config, v_c0, omega0, extra_measurements, filter_cls: type):
        """``filter_cls``: stereovo.filter.VONHCFilter or a subclass (this module builds on that one,
        which builds the bank in ``make_filter``: it is passed in, not imported)."""
        check_mount_yaw_config(config)
        self.config = config
        fixed_cfg = copy.deepcopy(config)
        fixed_cfg.mount_yaw.estimate = False
        self.fixed = filter_cls(T_ecef_cam0, fixed_cfg, v_c0, omega0, extra_measurements)
        self.estimated = filter_cls(T_ecef_cam0, config, v_c0, omega0, extra_measurements,
                                    ekf=MountYawEKF(config.filter, config.mount_yaw),
                                    model_error=self.fixed.model_error, feeds_model_error=False)  # fmt: skip
        self.evidence = self.evidence_cls()
        self.selected = False

    @property
    def T_ecef_cam0(self) -> np.ndarray:
        return (self.estimated if self.selected else self.fixed).T_ecef_cam0

    @property
    def mount_yaw(self) -> float:
        return self.estimated.mount_yaw

    @property
    def mount_yaw_sigma(self) -> float:
        return self.estimated.mount_yaw_sigma

    @property
    def mount_yaw_log_evidence(self) -> float:
        """ln p(NHC innovations | delta estimated) - ln p(same | delta = configured value) (nats), with
        the innovation covariances scaled by the estimated model's own mean NIS (at least 1)."""
        return self.evidence.log_evidence()

    def step(self, motion: Motion):
        """Both filters' epoch; the FilterEpoch of the model selected, with the estimate's fields."""
        ep1, ep0 = self.estimated.step(motion), self.fixed.step(motion)
        nhc1, nhc0 = find(ep1.updates, "nhc"), find(ep0.updates, "nhc")
        if nhc1 is not None and nhc0 is not None:
            self.evidence.add(nhc1, nhc0)
        evidence = self.evidence.log_evidence()
        self.selected = evidence > self.config.mount_yaw.min_log_evidence
        chosen = ep1 if self.selected else ep0
        return replace(chosen, mount_yaw=ep1.mount_yaw, mount_yaw_sigma=ep1.mount_yaw_sigma,
                       mount_yaw_log_evidence=evidence, mount_yaw_selected=self.selected)  # fmt: skip
