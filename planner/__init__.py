"""planner: model-based point-to-point motion planning for robot arms.

A genetic algorithm searches a polynomial joint-space trajectory through via
points; torques come from Pinocchio's RNEA, collisions from Coal; results
replay in meshcat.  The first scenario is the seed paper's 3R planar arm.

Example:
    >>> import planner
    >>> scenario = planner.load_scenario()
    >>> result = planner.plan(scenario, seed=0)
    >>> result.evaluation.penalty  # doctest: +SKIP
"""

from .chromosome import Chromosome
from .exceptions import (
    FrameNotFound,
    GeneError,
    ModelError,
    PlannerError,
    ResultError,
    ScenarioError,
    UnreachableError,
    ViewerError,
)
from .objective import BatchEvaluation, Evaluation, evaluate, evaluate_batch
from .optimizer import GenerationStats, PaperGA
from .planning import Plan, plan
from .problem import Problem, build_problem
from .robot import Robot
from .scenario import Obstacle, Scenario, load_scenario
from .trajectory import Trajectory
from .verification import Verification, verify

__version__ = "0.1.0"

__all__ = [
    "BatchEvaluation",
    "Chromosome",
    "Evaluation",
    "FrameNotFound",
    "GeneError",
    "GenerationStats",
    "ModelError",
    "Obstacle",
    "PaperGA",
    "Plan",
    "PlannerError",
    "Problem",
    "ResultError",
    "Robot",
    "Scenario",
    "ScenarioError",
    "Trajectory",
    "UnreachableError",
    "Verification",
    "ViewerError",
    "build_problem",
    "evaluate",
    "evaluate_batch",
    "load_scenario",
    "plan",
    "verify",
]
