"""Run a study through the REST API (httpx only): start it, follow it, fetch its results.

Start the server first (``make serve`` or ``pa10-servo serve``), then, with the project's
Python (``.venv/bin/python``, which has httpx)::

    .venv/bin/python examples/studies/drive_study.py examples/studies/noise_x_rho.json --out r
    .venv/bin/python examples/studies/drive_study.py SPEC.json --backend ray --token "$TOKEN"

Writes ``table.csv``, ``table.json`` and one PNG per figure of the spec (default: a heat
map over the first two swept fields) into ``--out``; prints the study's final record as
one JSON line. Ctrl-C cancels the study.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import httpx

ACTIVE = {"queued", "running"}


def start(client: httpx.Client, spec: dict[str, Any], backend: str) -> dict[str, Any]:
    """POST the spec; on 422 print each refused field and exit."""
    r = client.post("/api/studies", json={**spec, "backend": backend})
    if r.status_code == 422:
        for issue in r.json()["detail"]:
            print(f"refused: {'.'.join(map(str, issue['loc']))}: {issue['msg']}", file=sys.stderr)
        raise SystemExit(2)
    r.raise_for_status()
    created: dict[str, Any] = r.json()
    return created


def follow(client: httpx.Client, study_id: str) -> dict[str, Any]:
    """Poll the study until it ends, printing its progress; the final record."""
    while True:
        study: dict[str, Any] = client.get(f"/api/studies/{study_id}", params={"limit": 1}).json()
        p = study["progress"]
        eta = f", ETA {p['eta_s']:.0f} s" if p["eta_s"] is not None else ""
        print(
            f"\r{study['status']}: {p['done']}/{p['total']} runs done, {p['failed']} failed{eta}",
            end="",
            file=sys.stderr,
        )
        if study["status"] not in ACTIVE:
            print(file=sys.stderr)
            return study
        time.sleep(1.0)


def fetch(client: httpx.Client, study_id: str, spec: dict[str, Any], out: Path) -> list[str]:
    """Download the table and the spec's figures into ``out``; the file names."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for fmt in ("csv", "json"):
        r = client.get(f"/api/studies/{study_id}/table", params={"format": fmt})
        r.raise_for_status()
        (out / f"table.{fmt}").write_bytes(r.content)
        files.append(f"table.{fmt}")
    figures = spec.get("figures") or [{"name": "heatmap"}]
    for i, fig in enumerate(figures):
        query = {k: v for k, v in fig.items() if k != "name" and v is not None}
        r = client.get(f"/api/studies/{study_id}/figures/{fig['name']}.png", params=query)
        if r.status_code == 422:
            print(f"figure {i}: {r.json()['detail'][0]['msg']}", file=sys.stderr)
            continue
        r.raise_for_status()
        name = f"{i:02d}-{fig['name']}-{fig.get('metric', 'final_error_px')}.png"
        (out / name).write_bytes(r.content)
        files.append(name)
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path, help="a study spec (examples/studies/*.json)")
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the server")
    parser.add_argument("--backend", default="local", choices=["local", "ray"])
    parser.add_argument("--token", help="API token, if the server has one")
    parser.add_argument("--out", type=Path, default=Path("results/study"), help="output folder")
    args = parser.parse_args()
    spec = json.loads(args.spec.read_text(encoding="utf-8"))
    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    with httpx.Client(base_url=args.url, headers=headers, timeout=60.0) as client:
        created = start(client, spec, args.backend)
        study_id = created["id"]
        print(f"study {study_id}: {created['n_runs']} runs", file=sys.stderr)
        try:
            study = follow(client, study_id)
        except KeyboardInterrupt:
            client.post(f"/api/studies/{study_id}/cancel")
            study = follow(client, study_id)
        files = fetch(client, study_id, spec, args.out)
    line = {k: study[k] for k in ("id", "name", "status", "reason", "n_runs", "progress")}
    print(json.dumps({**line, "files": files, "out": str(args.out)}))
    return 0 if study["status"] == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
