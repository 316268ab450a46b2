"""The table of a study: one row per run, its swept values, then its summary metrics.

Columns carry their unit (``header`` is ``"name [unit]"``). Metrics are read from each
run's stored :class:`server.sim.summary.RunSummary` by dotted name, e.g.
``final_error_px``, ``motion_share.s2``, ``joint_ranges.w1.max_excursion_deg``; their
units come from the summary's field descriptions.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from server.sim.config import JOINT_NAMES
from server.sim.summary import JointRangeUse, RunSummary
from server.store import RunRecord
from server.studies.spec import StudySpec, path_unit

__all__ = [
    "SCALAR_METRICS",
    "Column",
    "StudyTable",
    "metric_unit",
    "metric_value",
    "study_table",
]

SCALAR_METRICS: tuple[str, ...] = (
    "final_error_px",
    "settle_time_s",
    "sim_time_s",
    "rms_track_err_px",
    "n_samples",
    "dropped_cycles",
    "occluded_cycles",
    "lost_cycles",
    "wall_time_s",
    "cycles_per_wall_s",
)
"""The summary's numbers that are one value per run, in table order."""

PER_JOINT_METRICS: tuple[str, ...] = (
    "motion_share",
    "measured_motion_share",
    "total_motion_deg",
    "rms_tau_Nm",
)
"""The summary's per-active-joint maps, one column per joint."""

RANGE_METRICS: tuple[str, ...] = (
    "max_excursion_deg",
    "samples_outside",
    "min_reached_deg",
    "max_reached_deg",
)
"""How each ranged joint used its range (``joint_ranges.<joint>.<name>``)."""

_UNIT = re.compile(r"\[([^\[\]]*)\]")


def _unit(description: str | None) -> str:
    found = _UNIT.findall(description or "")
    return found[-1] if found else "-"


def metric_unit(name: str) -> str:
    """The unit of a metric name (``final_error_px`` → ``px``, ``motion_share.s2`` → ``-``)."""
    parts = name.split(".")
    if parts[0] == "joint_ranges" and len(parts) == 3:
        info = JointRangeUse.model_fields.get(parts[2])
        return _unit(info.description if info else None)
    info = RunSummary.model_fields.get(parts[0])
    return _unit(info.description if info else None)


def metric_value(summary: Mapping[str, Any] | None, name: str) -> float | None:
    """The metric ``name`` of a stored summary, None when absent or not a finite number.

    A count (``n_samples``, ``samples_outside``, ``dropped_cycles`` …) stays an int, so
    that the table says ``40``, not ``40.0``."""
    node: Any = summary
    for part in name.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, int | float):
        return None
    if isinstance(node, int):
        return node
    value = float(node)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class Column:
    """One column of the table."""

    name: str  #: e.g. ``gain``, ``motion_share.s2``
    unit: str  #: e.g. ``-``, ``deg``; empty for text columns
    kind: Literal["id", "parameter", "metric", "text"]

    @property
    def header(self) -> str:
        """``"name [unit]"`` (just the name for text columns)."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name


@dataclass(frozen=True)
class StudyTable:
    """Columns and one row per run of a study (in run order)."""

    columns: list[Column]
    rows: list[list[Any]]

    def column(self, name: str) -> list[Any]:
        """The values of the column ``name``."""
        i = [c.name for c in self.columns].index(name)
        return [row[i] for row in self.rows]

    @property
    def parameters(self) -> list[str]:
        """The swept field paths."""
        return [c.name for c in self.columns if c.kind == "parameter"]

    @property
    def metrics(self) -> list[str]:
        """The metric names."""
        return [c.name for c in self.columns if c.kind == "metric"]

    def to_csv(self) -> str:
        """CSV text: the header (``name [unit]``), then the rows; lists as JSON."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow([c.header for c in self.columns])
        for row in self.rows:
            writer.writerow([_csv_cell(v) for v in row])
        return out.getvalue()

    def to_json(self) -> dict[str, Any]:
        """``{"columns": [{"name", "unit", "kind", "header"}], "rows": [[...]]}``."""
        return {
            "columns": [
                {"name": c.name, "unit": c.unit, "kind": c.kind, "header": c.header}
                for c in self.columns
            ],
            "rows": self.rows,
        }


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | dict):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def _joints_of(runs: Sequence[RunRecord | None]) -> tuple[list[str], list[str], list[str]]:
    """Active joints, ranged joints and features over all runs, in a stable order."""
    active: set[str] = set()
    ranged: set[str] = set()
    features: list[str] = []
    for run in runs:
        if run is None:
            continue
        summary = run.summary or {}
        active.update(summary.get("joints") or [])
        ranged.update((summary.get("joint_ranges") or {}).keys())
        for f in summary.get("features") or []:
            if f not in features:
                features.append(f)
    order = [j for j in JOINT_NAMES if j in active]
    return order, [j for j in JOINT_NAMES if j in ranged], features


def metric_names(runs: Sequence[RunRecord | None]) -> list[str]:
    """The table's metric columns for these runs."""
    active, ranged, features = _joints_of(runs)
    names = [SCALAR_METRICS[0]]
    names += [f"final_abs_error_px.{f}" for f in features] if len(features) > 1 else []
    names += list(SCALAR_METRICS[1:4])
    names += [f"{m}.{j}" for m in PER_JOINT_METRICS for j in active]
    names += [f"joint_ranges.{j}.{m}" for j in ranged for m in RANGE_METRICS]
    names += list(SCALAR_METRICS[4:])
    return names


def latest_by_index(runs: Sequence[RunRecord]) -> dict[int, RunRecord]:
    """Each point index's newest run (a resume may have re-run a point)."""
    out: dict[int, RunRecord] = {}
    for run in runs:  # oldest first within a point
        point = run.study_point or {}
        index = point.get("index")
        if isinstance(index, int):
            out[index] = run
    return out


def study_table(
    spec: StudySpec,
    points: Sequence[Mapping[str, Any]],
    runs: Sequence[RunRecord],
    *,
    statuses: Mapping[str, str] | None = None,
) -> StudyTable:
    """The table of a study.

    Args:
        spec: the study's spec (its swept paths name the parameter columns).
        points: each run's stored point (``StudyPoint.stored()``), in run order.
        runs: the study's stored runs (:meth:`RunStore.study_runs`).
        statuses: run id → status to show instead of the stored one (e.g. an end not
            yet stored); a point without a run shows ``pending``.
    """
    swept = spec.swept()
    by_index = latest_by_index(runs)
    ordered = [by_index.get(int(p["index"])) for p in points]
    metrics = metric_names(ordered)
    columns = [Column("index", "-", "id"), Column("point", "-", "id"), Column("repeat", "-", "id")]
    columns += [Column(p, path_unit(p), "parameter") for p in swept]
    columns += [Column("seed", "-", "id"), Column("status", "", "text")]
    columns += [Column("run_id", "", "text")]
    columns += [Column(m, metric_unit(m), "metric") for m in metrics]
    columns += [Column("reason", "", "text")]
    rows: list[list[Any]] = []
    for p, run in zip(points, ordered, strict=True):
        params = p.get("params") or {}
        status = "pending" if run is None else run.status.value
        if run is not None and statuses and run.id in statuses:
            status = statuses[run.id]
        row: list[Any] = [p["index"], p["point"], p["repeat"]]
        row += [params.get(s) for s in swept]
        row += [p.get("seed"), status, run.id if run is not None else None]
        summary = run.summary if run is not None else None
        row += [metric_value(summary, m) for m in metrics]
        row += [run.reason if run is not None else None]
        rows.append(row)
    return StudyTable(columns, rows)
