"""Scenarios: every parameter of a run in one place, and the stack each method runs.

The registry lives in ``base``; each family module registers its scenarios when imported here:
``paper`` (the paper's figures and lwr-moving), ``dmp`` (dmp-sphere, dual-lwr-ball), ``human`` (lwr-human,
dual-lwr-plate).
"""

from . import dmp, human, paper  # noqa: F401  (each registers its scenarios)
from .base import ALL_METHODS, SCENARIOS, ObstacleSpec, Scenario, ScenarioBase, get_scenario, register

__all__ = ["ALL_METHODS", "SCENARIOS", "ObstacleSpec", "Scenario", "ScenarioBase", "get_scenario", "register"]
