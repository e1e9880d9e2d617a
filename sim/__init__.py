"""The MuJoCo testbench of stereovo: a car with a KITTI-like stereo pair driving scripted residential
routes (or replays of real KITTI drives), rendered off-screen, written in the KITTI raw layout with
exact ground truth. It never imports the estimator: the two meet only in the files on disk.

``simulate(scenario, out, ...)`` runs one scenario (see ``sim.drive.simulate``); ``python -m sim``
is its command line.
"""

from __future__ import annotations

__version__ = "0.1.0"


def simulate(*args, **kwargs):
    """Run a scenario into a KITTI raw drive folder; see :func:`sim.drive.simulate`."""
    from sim.drive import simulate as _simulate  # imports MuJoCo (and picks its GL backend) lazily

    return _simulate(*args, **kwargs)


__all__ = ["__version__", "simulate"]
