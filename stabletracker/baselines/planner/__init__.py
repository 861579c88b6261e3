"""Elastic-Tracker-style planning baseline: constant-velocity prediction, minimum-jerk MINCO,
batched L-BFGS, SO(3) control with a CTBR output."""

from stabletracker.baselines.planner.cost import CostConfig
from stabletracker.baselines.planner.optimizer import LbfgsConfig
from stabletracker.baselines.planner.policy import ELASTIC_GAINS, PlannerConfig, PlannerPolicy

__all__ = ["CostConfig", "ELASTIC_GAINS", "LbfgsConfig", "PlannerConfig", "PlannerPolicy"]
