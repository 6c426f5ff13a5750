"""Figures of a plan (placeholder until the figures module lands)."""

from __future__ import annotations

from pathlib import Path

from .planning import Plan


def write_figures(plan: Plan, out_dir: Path) -> list[Path]:
    """Write the paper's Figures 6-13 as PNG files into ``out_dir``."""
    raise NotImplementedError
