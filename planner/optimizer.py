"""Compatibility module: the optimizers live in :mod:`planner.optimizers`.

``from planner.optimizer import PaperGA, GenerationStats, OptimizerResult``
keeps working; the paper's GA is :mod:`planner.optimizers.paper`.
"""

from __future__ import annotations

from .optimizers import (
    FeasibilityFirstDE,
    GenerationStats,
    OptimizerResult,
    PaperGA,
    make_optimizer,
)

__all__ = [
    "FeasibilityFirstDE",
    "GenerationStats",
    "OptimizerResult",
    "PaperGA",
    "make_optimizer",
]
