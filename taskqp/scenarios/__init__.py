"""Scenarios: every parameter of a run in one place, and the stack each method runs.

The registry lives in ``base``; each family module registers its scenarios when imported here:
``paper`` (the paper's figures and lwr-moving), ``dmp`` (dmp-sphere, dual-lwr-ball), ``human`` (lwr-human,
dual-lwr-plate), ``real`` (panda-shelf, on example-robot-data's Panda).
"""

from . import dmp, human, paper, real  # noqa: F401  (each registers its scenarios)
from .base import ALL_METHODS, SCENARIOS, ObstacleSpec, Scenario, ScenarioBase, get_scenario, register

__all__ = ["ALL_METHODS", "SCENARIOS", "ObstacleSpec", "Scenario", "ScenarioBase", "get_scenario", "register"]
