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

# first: its import keeps OpenMP's idle workers from spinning (planner.parallel)
import planner.parallel  # noqa: F401

# isort: split
from planner.exceptions import (
    FrameNotFound,
    GeneError,
    ModelError,
    PlannerError,
    ResultError,
    ScenarioError,
    UnreachableError,
    ViewerError,
)
from planner.model.robot import Robot
from planner.planning import Plan, plan
from planner.search import GenerationStats, PaperGA
from planner.task.chromosome import Chromosome
from planner.task.feasibility import Feasibility, check
from planner.task.objective import BatchEvaluation, Evaluation, evaluate, evaluate_batch
from planner.task.problem import Problem, build_problem
from planner.task.scenario import Obstacle, Scenario, load_scenario
from planner.task.trajectory import Trajectory
from planner.task.verification import Verification, verify

__version__ = "0.1.0"

__all__ = [
    "BatchEvaluation",
    "Chromosome",
    "Evaluation",
    "Feasibility",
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
    "check",
    "evaluate",
    "evaluate_batch",
    "load_scenario",
    "plan",
    "verify",
]
