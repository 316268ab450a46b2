"""A study's files: its table (CSV + JSON), its figures and every run's CSV + JSON sidecar.

Layout of the output folder (``pa10-servo study SPEC.json --out DIR``)::

    DIR/study.json        spec, status, progress, the files
    DIR/table.csv         one row per run (units in the header), as GET …/table?format=csv
    DIR/table.json        the same with the columns' names, units and kinds
    DIR/<figure>.png      the spec's figures (default: heat map and lines over the swept fields)
    DIR/runs/<index>-<id8>.csv + .json   each run's samples and metadata
    DIR/study.sqlite3     the store the runs were kept in (``pa10-servo serve --data DIR``
                          does not read it: it is the CLI's own)
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from server.export import run_meta, write_run_files
from server.studies.plots import PlotError, PlotRequest, render_plot
from server.studies.service import StudyService
from server.studies.spec import FigureSpec, StudySpec
from server.studies.table import StudyTable, latest_by_index

__all__ = ["default_figures", "safe_name", "write_study_files"]


def safe_name(name: str) -> str:
    """A file-name-safe form of a study's name."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")
    return cleaned[:80] or "study"


def default_figures(spec: StudySpec) -> list[FigureSpec]:
    """The spec's figures, else a heat map over the first two swept fields and lines."""
    if spec.figures:
        return list(spec.figures)
    swept = spec.swept()
    out: list[FigureSpec] = []
    if len(swept) >= 2:
        out.append(FigureSpec(name="heatmap", x=swept[0], y=swept[1]))
    if swept:
        out.append(FigureSpec(name="lines", x=swept[0], y=swept[1] if len(swept) > 1 else None))
    return out


def _figure_name(i: int, fig: FigureSpec, req: PlotRequest) -> str:
    base = f"{fig.name}-{req.metric}-{req.x}" + (f"-{req.y}" if req.y else "")
    return f"{i:02d}-{safe_name(base)}.png"


def write_figures(
    spec: StudySpec, table: StudyTable, out_dir: Path, title: str
) -> tuple[list[str], list[str]]:
    """Draw the spec's figures into ``out_dir``; (file names, problems)."""
    names: list[str] = []
    problems: list[str] = []
    swept = spec.swept()
    for i, fig in enumerate(default_figures(spec)):
        x = fig.x or (swept[0] if swept else "")
        y = fig.y
        if y is None and fig.name == "heatmap":
            y = next((p for p in swept if p != x), None)
        req = PlotRequest(
            name=fig.name, metric=fig.metric, x=x, y=y, agg=fig.agg, title=f"{title}: {fig.metric}"
        )
        try:
            png = render_plot(table, req)
        except PlotError as exc:
            problems.append(f"figure {i} ({fig.name}): {exc}")
            continue
        name = _figure_name(i, fig, req)
        (out_dir / name).write_bytes(png)
        names.append(name)
    return names, problems


def write_study_files(service: StudyService, study_id: str, out_dir: Path) -> dict[str, Any]:
    """Write the study's table, figures and runs into ``out_dir``; returns study.json's data."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    store = service.store
    record = service.get(study_id)
    spec = StudySpec.model_validate(record.spec)
    table = service.table(study_id)
    (out_dir / "table.csv").write_text(table.to_csv(), encoding="utf-8")
    (out_dir / "table.json").write_text(
        json.dumps(table.to_json(), allow_nan=False, indent=1), encoding="utf-8"
    )
    figures, problems = write_figures(spec, table, out_dir, record.name)
    runs_dir = out_dir / "runs"
    run_files: list[str] = []
    for index, run in sorted(latest_by_index(store.study_runs(study_id)).items()):
        if run.columns is None:
            continue
        columns, rows = store.samples(run.id)
        meta = run_meta(
            id=run.id,
            preset=run.preset,
            study_id=study_id,
            study_point=run.study_point,
            created_at=run.created_at,
            started_at=run.started_at,
            ended_at=run.ended_at,
            config=run.config,
            status=run.status,
            reason=run.reason,
            summary=run.summary,
            events=store.events(run.id),
        )
        csv_path = runs_dir / f"{index:05d}-{run.id[:8]}.csv"
        write_run_files(csv_path, columns, rows, meta)
        run_files.append(f"runs/{csv_path.name}")
    doc = {
        "format": "pa10-servo.study.v1",
        "id": study_id,
        "name": record.name,
        "status": record.status.value,
        "reason": record.reason,
        "backend": record.backend,
        "n_runs": record.n_runs,
        "created_at": record.created_at,
        "started_at": record.started_at,
        "ended_at": record.ended_at,
        "progress": service.progress(study_id),
        "spec": record.spec,
        "table": ["table.csv", "table.json"],
        "figures": figures,
        "figure_problems": problems,
        "runs": run_files,
    }
    (out_dir / "study.json").write_text(
        json.dumps(doc, allow_nan=False, indent=1), encoding="utf-8"
    )
    return doc
