"""Sweeps: thousands of plans on Dask distributed, every result in an SQLite database.

* :mod:`planner.sweep.spec`: the sweep spec (TOML), validated and expanded
  into tasks (scenario variant x seed x optimizer);
* :mod:`planner.sweep.database`: the results database, one row per task;
* :mod:`planner.sweep.engine`: the run on a Dask cluster.

The report of a database is :mod:`planner.output.sweep_report`.  The command
line: ``planner sweep SPEC --db FILE`` and ``planner sweep-report FILE``.
"""

from planner.sweep.database import ResultsDB
from planner.sweep.engine import SweepOutcome, run_sweep
from planner.sweep.spec import (
    SweepSpec,
    SweepSpecError,
    SweepTask,
    combine,
    load_spec,
    spec_from_dict,
)

__all__ = [
    "ResultsDB",
    "SweepOutcome",
    "SweepSpec",
    "SweepSpecError",
    "SweepTask",
    "combine",
    "load_spec",
    "run_sweep",
    "spec_from_dict",
]
