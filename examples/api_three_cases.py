"""Run the paper's three cases through the REST API and download their CSVs (httpx only).

Start the server first (``make serve`` or ``pa10-servo serve``), then, with the project's
Python (``.venv/bin/python``, which has httpx)::

    .venv/bin/python examples/api_three_cases.py --out results/api
    .venv/bin/python examples/api_three_cases.py --set feature_source=projection --set duration_s=5

A refused override (422) is printed with the field the server names, and the script exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import httpx


def parse_sets(texts: list[str]) -> dict[str, object]:
    """``key=value`` options as overrides (value as JSON when possible, else a string)."""
    overrides: dict[str, object] = {}
    for text in texts:
        key, _, raw = text.partition("=")
        try:
            overrides[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            overrides[key.strip()] = raw
    return overrides


def ended_statuses(client: httpx.Client) -> set[str]:
    """The statuses of an ended run, as the server names them (GET /api/health)."""
    health = client.get("/api/health")
    health.raise_for_status()
    return set(health.json()["statuses"]["terminal"])


def run_case(
    client: httpx.Client, case: str, overrides: dict[str, object], out: Path, ended: set[str]
) -> dict:
    """Start one preset, wait for its end, download its CSV; return the run's final record."""
    created = client.post("/api/runs", json={"preset": case, "overrides": overrides})
    if created.status_code == 422:
        for issue in created.json()["detail"]:
            print(f"refused: {'.'.join(map(str, issue['loc']))}: {issue['msg']}", file=sys.stderr)
        raise SystemExit(2)
    created.raise_for_status()
    run_id = created.json()["id"]
    print(f"{case}: run {run_id} {created.json()['status']}", file=sys.stderr)
    while (run := client.get(f"/api/runs/{run_id}").json())["status"] not in ended:
        time.sleep(0.5)
    path = out / f"{case}.csv"
    with client.stream("GET", f"/api/runs/{run_id}/export", params={"format": "csv"}) as resp:
        resp.raise_for_status()
        with path.open("wb") as f:
            for chunk in resp.iter_bytes():
                f.write(chunk)
    print(f"{case}: {run['status']}, {run['n_samples']} samples -> {path}", file=sys.stderr)
    return run


def main() -> int:
    """Run case1, case2 and case3 one after another; print one JSON line per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="server base URL")
    parser.add_argument("--out", default="results/api", help="directory for the CSVs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON")
    parser.add_argument("--token", help="API token, if the server requires one")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    overrides = {"pace": "fast", **parse_sets(args.set)}
    ok = True
    with httpx.Client(base_url=args.url, headers=headers, timeout=30.0) as client:
        ended = ended_statuses(client)
        for case in ("case1", "case2", "case3"):
            run = run_case(client, case, overrides, out, ended)
            summary = run["summary"] or {}
            line = {"case": case, "id": run["id"], "status": run["status"]}
            line |= {k: summary.get(k) for k in ("final_error_px", "settle_time_s", "motion_share")}
            print(json.dumps(line))
            ok = ok and run["status"] == "finished"
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
