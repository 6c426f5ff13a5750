"""The report of a sweep database: a table per scenario variant and optimizer, and plots.

:func:`sweep_report` reads the rows of :class:`planner.sweep.database.ResultsDB`
and :class:`SweepReport` gives, per cell (scenario variant x optimizer):

* runs, failed tasks, and the share of runs whose plan passed the dense,
  certified verification;
* the median and interquartile range of F_penalty, a run without a verified
  plan (or a failed task) counting as +inf, so a cell that verifies less
  than half its runs has an infinite median;
* the best verified F_penalty, and the median time per run (the task's
  time on its worker) [s].

:meth:`SweepReport.write` puts report.md, report.json and three plots in a
folder: ``box.png`` (F_penalty of the verified runs per cell),
``grid_KEY.png`` (F_penalty against each grid key's value, per optimizer)
and ``convergence.png`` (the median over a cell's runs of the best
F_penalty found so far against chromosome evaluations, from result.json's
history).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.files import write_text_atomic

__all__ = ["Cell", "SweepReport", "quantile", "sweep_report"]


def quantile(values: Sequence[float], q: float) -> float:
    """Linear-interpolated quantile that keeps +inf (runs without a plan) in order."""
    v = sorted(values)
    if not v:
        return math.nan
    pos = q * (len(v) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    if lo == hi or v[lo] == v[hi]:
        return v[lo]
    if math.isinf(v[hi]):
        return math.inf
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def _score(row: Mapping[str, Any]) -> float:
    """F_penalty of a verified plan, else +inf."""
    if row["status"] != "ok" or not row["verified"] or row["penalty"] is None:
        return math.inf
    return float(row["penalty"])


@dataclass(frozen=True)
class Cell:
    """One scenario variant and optimizer of a sweep.

    Attributes:
        label: The variant (scenario, variant name, grid values).
        optimizer: The optimizer.
        runs: Its rows.
        failed: Rows whose task raised.
        verified_share: Share of the runs with a verified plan.
        median, q1, q3: Quantiles of F_penalty (+inf for a run without a verified plan).
        best: The least verified F_penalty (+inf if none).
        seconds: Median time per run on the worker [s].
    """

    label: str
    optimizer: str
    runs: int
    failed: int
    verified_share: float
    median: float
    q1: float
    q3: float
    best: float
    seconds: float


def _fmt(x: float, digits: int = 3) -> str:
    return "inf" if math.isinf(x) else "-" if math.isnan(x) else f"{x:.{digits}f}"


@dataclass(frozen=True)
class SweepReport:
    """The summary of a sweep's rows (:func:`sweep_report`).

    Attributes:
        cells: One per scenario variant and optimizer, in the rows' order.
        rows: The database rows it was made from.
        grid_keys: The grid keys the variants differ in.
    """

    cells: tuple[Cell, ...]
    rows: tuple[Mapping[str, Any], ...]
    grid_keys: tuple[str, ...]

    def _table(self, sep: str) -> list[list[str]]:
        head = ["variant", "optimizer", "runs", "failed", "verified", "median F_penalty"]
        head += ["IQR", "best", "time per run [s]"]
        body = [
            [
                c.label,
                c.optimizer,
                str(c.runs),
                str(c.failed),
                f"{100 * c.verified_share:.0f} %",
                _fmt(c.median),
                f"{_fmt(c.q1)}{sep}{_fmt(c.q3)}",
                _fmt(c.best),
                f"{c.seconds:.2f}",
            ]
            for c in self.cells
        ]
        return [head, *body]

    def text(self) -> str:
        """The table in fixed-width columns."""
        table = self._table(" - ")
        widths = [max(len(r[k]) for r in table) for k in range(len(table[0]))]
        lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in table]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)

    def markdown(self) -> str:
        """The table in Markdown, with how to read it."""
        head, *body = self._table(" – ")
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        lines += [
            "",
            "A run without a verified plan (dense torque check, certified collision "
            "check), or whose task failed, counts as +inf in the median and IQR.",
        ]
        return "\n".join(lines) + "\n"

    def write(self, folder: str | Path) -> list[Path]:
        """Write report.md, report.json, box.png, grid_KEY.png and convergence.png."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        cells = [
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(c).items()
            }
            for c in self.cells
        ]
        written = [
            write_text_atomic(out / "report.md", "# Sweep report\n\n" + self.markdown()),
            write_text_atomic(out / "report.json", json.dumps({"cells": cells}, indent=2) + "\n"),
        ]
        written.append(self._box(out / "box.png"))
        for key in self.grid_keys:
            written.append(self._grid(key, out / f"grid_{key.replace('.', '_')}.png"))
        written.append(self._convergence(out / "convergence.png"))
        return written

    # -- plots ------------------------------------------------------------------------

    def _cell_rows(self, c: Cell) -> list[Mapping[str, Any]]:
        return [r for r in self.rows if r["label"] == c.label and r["optimizer"] == c.optimizer]

    @staticmethod
    def _figure(width: float, height: float) -> Any:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(width, height), layout="constrained")
        FigureCanvasAgg(fig)
        return fig

    def _box(self, path: Path) -> Path:
        fig = self._figure(max(4.0, 0.9 * len(self.cells) + 1.5), 4.5)
        ax = fig.subplots()
        data, labels = [], []
        for c in self.cells:
            scores = [_score(r) for r in self._cell_rows(c)]
            data.append([s for s in scores if math.isfinite(s)] or [math.nan])
            labels.append(f"{c.label}\n{c.optimizer}\n{100 * c.verified_share:.0f} % verified")
        ax.boxplot(data, tick_labels=labels, whis=(0, 100))
        ax.set_ylabel("F_penalty of the verified plans")
        ax.tick_params(axis="x", labelsize=7)
        fig.suptitle("Sweep: F_penalty per scenario variant and optimizer", fontsize=10)
        fig.savefig(path, dpi=110)
        return path

    def _grid(self, key: str, path: Path) -> Path:
        fig = self._figure(5.5, 4.0)
        ax = fig.subplots()
        values = list(dict.fromkeys(r["key_values"].get(key) for r in self.rows))
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        if numeric:
            values.sort()
        pos = {v: (float(v) if numeric else float(i)) for i, v in enumerate(values)}
        for opt in dict.fromkeys(r["optimizer"] for r in self.rows):
            xs, medians = [], []
            for v in values:
                rs = [
                    r for r in self.rows if r["optimizer"] == opt and r["key_values"].get(key) == v
                ]
                scores = [_score(r) for r in rs]
                ok = [s for s in scores if math.isfinite(s)]
                ax.plot([pos[v]] * len(ok), ok, ".", alpha=0.35, color="0.4")
                if scores:
                    xs.append(pos[v])
                    medians.append(quantile(scores, 0.5))
            finite = [(x, m) for x, m in zip(xs, medians, strict=True) if math.isfinite(m)]
            if finite:
                ax.plot(*zip(*finite, strict=True), "o-", label=f"{opt} (median)")
        if not numeric:
            ax.set_xticks([pos[v] for v in values], [str(v) for v in values])
        ax.set_xlabel(key)
        ax.set_ylabel("F_penalty (verified plans)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        fig.savefig(path, dpi=110)
        return path

    def _convergence(self, path: Path) -> Path:
        fig = self._figure(6.0, 4.0)
        ax = fig.subplots()
        for c in self.cells:
            curves = []
            for r in self._cell_rows(c):
                if r["status"] != "ok" or not r["result_json"]:
                    continue
                history = json.loads(r["result_json"]).get("history")
                if history is None:  # proven infeasible before any search
                    continue
                curves.append({h["evaluations"]: h["best_penalty"] for h in history})
            if not curves:
                continue
            grid = sorted(set().union(*curves))
            best = np.array([[_best_so_far(cv, e) for e in grid] for cv in curves], dtype=float)
            with np.errstate(invalid="ignore"):
                median = np.array([quantile(list(col), 0.5) for col in best.T])
            ok = np.isfinite(median)
            if ok.any():
                ax.plot(np.array(grid)[ok], median[ok], label=f"{c.label} {c.optimizer}")
        ax.set_xlabel("chromosome evaluations")
        ax.set_ylabel("median best F_penalty so far")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        fig.savefig(path, dpi=110)
        return path


def _best_so_far(curve: Mapping[int, float | None], evaluations: int) -> float:
    """The best F_penalty a run had found by ``evaluations`` (+inf before any)."""
    seen = [v for e, v in curve.items() if e <= evaluations and v is not None]
    return min(seen) if seen else math.inf


def sweep_report(rows: Sequence[Mapping[str, Any]]) -> SweepReport:
    """Summarize database rows (:meth:`planner.sweep.database.ResultsDB.rows`) per cell."""
    keys = list(dict.fromkeys((r["label"], r["optimizer"]) for r in rows))
    cells = []
    for label, opt in keys:
        rs = [r for r in rows if r["label"] == label and r["optimizer"] == opt]
        scores = [_score(r) for r in rs]
        times = [float(r["task_seconds"]) for r in rs if r["task_seconds"] is not None]
        cells.append(
            Cell(
                label=label,
                optimizer=opt,
                runs=len(rs),
                failed=sum(r["status"] != "ok" for r in rs),
                verified_share=sum(math.isfinite(s) for s in scores) / len(rs),
                median=quantile(scores, 0.5),
                q1=quantile(scores, 0.25),
                q3=quantile(scores, 0.75),
                best=min(scores),
                seconds=statistics.median(times) if times else math.nan,
            )
        )
    fixed = {"scenario", "variant"}
    keys_seen = dict.fromkeys(k for r in rows for k in r["key_values"] if k not in fixed)
    grid = [  # the grid keys whose value differs between rows
        k for k in keys_seen if len({json.dumps(r["key_values"].get(k)) for r in rows}) > 1
    ]
    return SweepReport(cells=tuple(cells), rows=tuple(rows), grid_keys=tuple(grid))
