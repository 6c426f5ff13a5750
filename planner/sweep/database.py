"""The results database of sweeps: SQLite, one row per task, that loses nothing.

Table ``runs``, one row per task (:class:`planner.sweep.spec.SweepTask`),
keyed by ``task`` (variant hash, seed, optimizer):

============== ======================================================================
column         what
============== ======================================================================
task           the task's key, ``VARIANT16:SEED:OPTIMIZER`` (primary key)
spec_hash      SHA-256 of the spec that ran it
variant_hash   SHA-256 of the scenario variant
label          the variant in words (scenario, variant name, grid values)
key_values     JSON: ``scenario``, ``variant`` and each grid key's value
seed           the plan's seed
optimizer      the plan's optimizer
status         ``ok`` (planned; feasible or not) or ``failed`` (the task raised)
error          the exception, for a failed task
feasible       the plan passed the dense verification (0/1)
verified       ``verification.passed`` of result.json (0/1)
t_total ...    the plan's indices [s, rad, m, N·m]: t_total, f_theta, f_traj,
               f_torque, penalty (F_penalty), fitness (F_fit)
evaluations    chromosome evaluations the search used
search_seconds the plan's own time (``planner.plan``: search, verification, retiming) [s]
task_seconds   the task's time on the worker, problem building included [s]
host           the worker's host name
planner_version the planner's version on the worker
finished_at    when the row was written (UTC, ISO 8601)
result_json    result.json, byte for byte as ``planner plan`` writes it
============== ======================================================================

The sweep's client writes each row in its own transaction as its result
arrives (:meth:`ResultsDB.write`), so an interrupted sweep keeps every row it
had received; a rerun skips the tasks whose row is ``ok`` and runs the
others again (a failed task's row is replaced).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["COLUMNS", "INDEX_COLUMNS", "ResultsDB"]

#: The plan's indices, as result.json's ``indices`` names them.
INDEX_COLUMNS = ("t_total", "f_theta", "f_traj", "f_torque", "penalty", "fitness")

#: Every column of ``runs`` with its SQL type, in order.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("task", "TEXT PRIMARY KEY"),
    ("spec_hash", "TEXT NOT NULL"),
    ("variant_hash", "TEXT NOT NULL"),
    ("label", "TEXT NOT NULL"),
    ("key_values", "TEXT NOT NULL"),
    ("seed", "INTEGER NOT NULL"),
    ("optimizer", "TEXT NOT NULL"),
    ("status", "TEXT NOT NULL CHECK (status IN ('ok', 'failed'))"),
    ("error", "TEXT"),
    ("feasible", "INTEGER"),
    ("verified", "INTEGER"),
    *((name, "REAL") for name in INDEX_COLUMNS),
    ("evaluations", "INTEGER"),
    ("search_seconds", "REAL"),
    ("task_seconds", "REAL"),
    ("host", "TEXT"),
    ("planner_version", "TEXT"),
    ("finished_at", "TEXT NOT NULL"),
    ("result_json", "TEXT"),
)
_NAMES = tuple(name for name, _ in COLUMNS)


class ResultsDB:
    """The ``runs`` table of one SQLite file (created if new).

    Args:
        path: The database file.

    Raises:
        sqlite3.DatabaseError: The file exists and is not a results database
            this version can use (its ``runs`` table lacks a column).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._db = sqlite3.connect(self.path, isolation_level=None)  # explicit transactions
        self._db.execute("PRAGMA journal_mode = WAL")
        self._db.execute("PRAGMA synchronous = FULL")
        columns = ", ".join(f"{name} {kind}" for name, kind in COLUMNS)
        self._db.execute(f"CREATE TABLE IF NOT EXISTS runs ({columns})")
        have = {row[1] for row in self._db.execute("PRAGMA table_info(runs)")}
        missing = [n for n in _NAMES if n not in have]
        if missing:
            self._db.close()
            raise sqlite3.DatabaseError(
                f"{self.path}: table 'runs' has no column {missing[0]}: not a sweep database"
            )

    def close(self) -> None:
        """Close the connection (every written row is already committed)."""
        self._db.close()

    def __enter__(self) -> ResultsDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def done(self, tasks: Iterable[str] | None = None) -> set[str]:
        """Keys of the tasks whose row is ``ok`` (of ``tasks``, or all)."""
        rows = self._db.execute("SELECT task FROM runs WHERE status = 'ok'")
        done = {r[0] for r in rows}
        return done if tasks is None else done & set(tasks)

    def write(self, row: Mapping[str, Any]) -> None:
        """Write one row in its own transaction (replacing a failed row of the task).

        Raises:
            ValueError: The row names a column ``runs`` does not have.
        """
        unknown = set(row) - set(_NAMES)
        if unknown:
            raise ValueError(f"no column {sorted(unknown)[0]} in runs")
        names = [n for n in _NAMES if n in row]
        marks = ", ".join("?" for _ in names)
        sql = f"INSERT OR REPLACE INTO runs ({', '.join(names)}) VALUES ({marks})"
        with self._db:  # BEGIN ... COMMIT, or ROLLBACK on error
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(sql, [row[n] for n in names])

    def rows(self, where: str = "", params: Sequence[Any] = ()) -> list[dict[str, Any]]:
        """Every row (optionally filtered by an SQL ``where`` clause), as dicts.

        In the order of label (the variant), optimizer and seed.

        ``key_values`` is decoded from JSON; ``result_json`` stays text.
        """
        order = "ORDER BY label, optimizer, seed"
        cur = self._db.execute(f"SELECT * FROM runs {where} {order}", tuple(params))
        names = [d[0] for d in cur.description]
        out = []
        for values in cur:
            row = dict(zip(names, values, strict=True))
            row["key_values"] = json.loads(row["key_values"])
            out.append(row)
        return out

    def count(self) -> int:
        """Rows in ``runs``."""
        return int(self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
