"""Geodetic <-> ECEF <-> local ENU, on pymap3d (WGS84)."""

from __future__ import annotations

import numpy as np
import pymap3d

from stereovo.geometry import make_T


def lla_to_ecef(lat_deg, lon_deg, alt_m) -> np.ndarray:
    """Geodetic (degrees, metres) to ECEF metres; broadcasts, last axis is xyz."""
    x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(float)


def ecef_to_lla(xyz: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=float)
    lat, lon, alt = pymap3d.ecef2geodetic(xyz[..., 0], xyz[..., 1], xyz[..., 2])
    return np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1).astype(float)


def R_ecef_enu(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation taking local east-north-up vectors at (lat, lon) to ECEF; its columns are e, n, u.

    pymap3d rotates vectors (enu2uvw) but offers no matrix; the columns are its images of the unit
    vectors (tests check this against pymap3d.enu2uvw).
    """
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, -sl * co, cl * co], [co, -sl * so, cl * so], [0.0, cl, sl]])


def T_ecef_enu(lla0: np.ndarray) -> np.ndarray:
    """4x4 pose of the local ENU frame at geodetic ``lla0`` in ECEF."""
    lat, lon, alt = lla0
    return make_T(R_ecef_enu(lat, lon), lla_to_ecef(lat, lon, alt))
