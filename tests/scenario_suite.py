"""Deprecated: the scenario suite's machinery is stereovo/simulated.py (the bridge between the simulator
and the estimator) and tests/conftest.py's ``scenario_run_of`` fixture. Kept only for
tests/test_mount_yaw.py (``suite.simulated_drive``, ``suite.SCENARIOS``) until it imports
stereovo.simulated; delete it then."""

from stereovo.simulated import SCENARIOS, simulated_drive  # noqa: F401
