"""stereovo: stereo visual odometry with a non-holonomic velocity constraint (NHC).

The method follows Liu, Balazadegan Sarvrood, Liu and Gao, "Stereo visual odometry with velocity
constraint for ground vehicle applications", Journal of Navigation (2021). Equation numbers in the
code refer to that paper.
"""

__version__ = "0.1.0"
