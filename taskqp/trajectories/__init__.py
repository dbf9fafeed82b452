"""Trajectories: straight lines with the paper's trapezoidal profile, Cartesian paths, and DMPs (eq. 44–54)."""

from .dmp import DMP, DMPRollout, DMPState, NotFittedError, ObstacleCoupling
from .line import CartesianPath, CircleTrajectory, LineTrajectory, TrapezoidalProfile

__all__ = ["DMP", "CartesianPath", "CircleTrajectory", "DMPRollout", "DMPState", "LineTrajectory", "NotFittedError",
           "ObstacleCoupling", "TrapezoidalProfile"]
