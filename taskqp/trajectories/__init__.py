"""Trajectories: straight lines with the paper's trapezoidal profile, Cartesian paths, and DMPs (eq. 44–54)."""

from .dmp import DMP, DMPRollout, DMPState, NotFittedError, ObstacleCoupling

__all__ = ["DMP", "DMPRollout", "DMPState", "NotFittedError", "ObstacleCoupling"]
