"""How much free disk a delete needs (a benchmark, not a test): the WAL a run's delete writes.

Makes a fresh store (as the server's), stores one run of ``--rows`` rows of the CASE 3
columns, empties the WAL (checkpoint), deletes the run and reports how much the WAL grew:
what the delete needs on a full disk. The store deletes samples in chunks with a
checkpoint between them, so this stays near one chunk (~1 MB) whatever the run's size; a
single ``DELETE`` would write every page of the run to the WAL. The disk reserve
(``PA10_SERVO_STORE_RESERVE_MB``, 8 MB) must exceed it. (Freed pages go back to the file
system only when the disk was full: on a healthy disk new runs reuse them.)

Usage: ``python bench/delete_space.py [--rows 200000]``.
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
from pathlib import Path

import numpy as np
from live_timing import emit, machine

from server.sim.columns import sample_columns
from server.sim.config import preset
from server.store import RunStore


def _sizes(db: Path) -> tuple[int, int]:
    wal = db.with_name(db.name + "-wal")
    return db.stat().st_size, wal.stat().st_size if wal.exists() else 0


def bench(rows: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="pa10-delete-") as tmp:
        db = Path(tmp) / "runs.sqlite3"
        store = RunStore(db)
        config = preset("case3", {"duration_s": 3600.0, "feature_source": "projection"})
        columns = sample_columns(config)
        data = np.random.default_rng(1).standard_normal((rows, len(columns)))
        run_id = store.create_run(config.model_dump(mode="json"), "case3", status="running")
        store.set_columns(run_id, columns)
        for k in range(0, rows, 5000):
            store.append_samples(run_id, k, data[k : k + 5000])
        store.finish_run(run_id, "finished")
        conn = sqlite3.connect(db)
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        db_before, wal_before = _sizes(db)
        store.delete_run(run_id)  # as the server does
        _, wal_after = _sizes(db)
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        db_final, wal_final = _sizes(db)
        conn.close()
        store.close()
    return {
        "bench": "delete_space",
        "rows": rows,
        "columns": len(columns),
        "db_bytes_before": db_before,
        "wal_bytes_written_by_the_delete": wal_after - wal_before,
        "db_bytes_after_checkpoint": db_final,
        "wal_bytes_after_checkpoint": wal_final,
        "bytes_given_back": db_before - db_final,
        "machine": machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", type=int, default=200_000, help="rows of the deleted run")
    args = parser.parse_args()
    emit(**bench(args.rows))


if __name__ == "__main__":
    main()
