"""Tests for the run export functions (server.export)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from server.export import (
    FORMAT,
    column_unit,
    column_units,
    iter_csv_chunks,
    run_meta,
    to_csv_bytes,
    to_json_bytes,
    to_jsonable,
    to_npz_bytes,
    write_run_files,
)
from server.sim.columns import sample_columns
from server.sim.config import preset
from server.sim.summary import RunSummary, summarize
from server.sim.types import Event, RunStatus
from server.versions import software_versions

COLS = ["k", "t_s", "e_u_px", "q1_deg", "tau1_Nm", "Jhat_0_0", "Phi_3", "track_score"]
META: dict[str, Any] = {
    "id": "abc123",
    "config": {"gain": 0.5, "target_px": [320.0, 240.0], "n": np.int64(7)},
    "events": [{"seq": 0, "t_s": 0.0, "kind": "started", "payload": {}}],
    "summary": {"rms_px": 0.125, "final_err_px": float("nan")},
}


def _rows(n: int = 50, seed: int = 0) -> np.ndarray:
    rows = np.random.default_rng(seed).normal(size=(n, len(COLS))) * 123.456
    rows[:, 0] = np.arange(n)
    rows[:, 1] = np.arange(n) * 0.01
    return rows


def _parse_csv(data: bytes) -> tuple[list[str], np.ndarray]:
    reader = csv.reader(io.StringIO(data.decode("utf-8")))
    header = next(reader)
    values = [[float(v) for v in line] for line in reader]
    return header, np.array(values, dtype=np.float64).reshape(len(values), len(header))


def _strict_json(data: bytes) -> Any:
    def reject(token: str) -> None:
        raise AssertionError(f"non-standard JSON constant {token}")

    return json.loads(data.decode("utf-8"), parse_constant=reject)


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("k", "-"),
        ("t_s", "s"),
        ("e_u_px", "px"),
        ("track_err_px", "px"),
        ("q3_deg", "deg"),
        ("tau1_Nm", "N·m"),
        ("Jhat_1_2", "px/deg"),
        ("Jtrue_0_6", "px/deg"),
        ("Phi_12", "-"),
        ("track_score", "-"),
        ("mystery", ""),
    ],
)
def test_column_unit(name: str, unit: str) -> None:
    assert column_unit(name) == unit


def test_csv_header_is_exactly_the_columns() -> None:
    data = to_csv_bytes(COLS, _rows(3))
    assert data.decode().splitlines()[0] == ",".join(COLS)
    assert data.endswith(b"\n") and data.count(b"\n") == 4


def test_csv_round_trip_exact() -> None:
    rows = _rows()
    header, got = _parse_csv(to_csv_bytes(COLS, rows))
    assert header == COLS
    np.testing.assert_array_equal(got, rows)


def test_csv_number_format() -> None:
    rows = np.array([[12.0, 0.1, math.nan, math.inf, -math.inf, -0.0, 1e-300, 1e16]])
    cols = [f"c{i}" for i in range(8)]
    line = to_csv_bytes(cols, rows).decode().splitlines()[1]
    assert line == "12,0.1,nan,inf,-inf,-0,1e-300,1e+16"


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        st.tuples(st.integers(0, 12), st.integers(1, 6)),
        elements=st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
    )
)
def test_csv_round_trip_any_floats(rows: np.ndarray) -> None:
    cols = [f"c{i}" for i in range(rows.shape[1])]
    header, got = _parse_csv(to_csv_bytes(cols, rows))
    assert header == cols
    assert got.shape == rows.shape
    np.testing.assert_array_equal(got, rows)  # NaN == NaN here
    assert np.array_equal(np.signbit(got), np.signbit(rows) & ~np.isnan(rows))


def test_csv_one_column_nan_row_is_not_blank() -> None:
    data = to_csv_bytes(["x"], np.array([[math.nan], [1.0]]))
    assert data == b"x\nnan\n1\n"
    got = np.loadtxt(io.BytesIO(data), delimiter=",", skiprows=1, ndmin=2)
    assert got.shape == (2, 1) and math.isnan(got[0, 0])


def test_csv_quotes_awkward_header_names() -> None:
    cols = ["a,b", 'say "hi"', "plain"]
    header, _ = _parse_csv(to_csv_bytes(cols, np.zeros((1, 3))))
    assert header == cols


def test_iter_csv_chunks_streams_same_bytes() -> None:
    rows = _rows(10_000)
    batches = [rows[:3], rows[3:3], rows[3:9000], rows[9000:]]
    chunks = list(iter_csv_chunks(COLS, batches))
    assert chunks[0] == (",".join(COLS) + "\n").encode()
    assert len(chunks) > 3 and all(isinstance(c, bytes) for c in chunks)
    assert b"".join(chunks) == to_csv_bytes(COLS, rows)


def test_width_mismatch_rejected() -> None:
    with pytest.raises(ValueError, match="shape"):
        to_csv_bytes(COLS, np.zeros((2, len(COLS) - 1)))
    with pytest.raises(ValueError):
        list(iter_csv_chunks(COLS, [np.zeros((2, len(COLS))), np.zeros((2, 3))]))
    for fn in (to_json_bytes, to_npz_bytes):
        with pytest.raises(ValueError):
            fn(META, COLS, np.zeros(len(COLS)))


def test_empty_run_exports() -> None:
    empty = np.empty((0, len(COLS)))
    assert to_csv_bytes(COLS, empty) == (",".join(COLS) + "\n").encode()
    doc = _strict_json(to_json_bytes(META, COLS, empty))
    assert doc["samples"] == {c: [] for c in COLS}


def test_json_round_trip() -> None:
    rows = _rows()
    rows[4, 2], rows[5, 3] = math.nan, math.inf
    doc = _strict_json(to_json_bytes(META, COLS, rows))
    assert doc["format"] == FORMAT and doc["id"] == "abc123"
    assert doc["config"] == {"gain": 0.5, "target_px": [320.0, 240.0], "n": 7}
    assert doc["events"] == META["events"]
    assert doc["summary"] == {"rms_px": 0.125, "final_err_px": None}
    assert doc["columns"] == COLS and doc["units"] == column_units(COLS)
    assert list(doc["samples"]) == COLS
    assert doc["samples"]["e_u_px"][4] is None and doc["samples"]["q1_deg"][5] is None
    got = np.array([[math.nan if v is None else v for v in doc["samples"][c]] for c in COLS]).T
    expected = np.where(np.isfinite(rows), rows, math.nan)
    np.testing.assert_array_equal(got, expected)


def test_json_units_override_and_reserved_keys() -> None:
    doc = _strict_json(to_json_bytes({"units": {"Phi_3": "1/s"}}, COLS, _rows(1)))
    assert doc["units"]["Phi_3"] == "1/s" and doc["units"]["k"] == "-"
    with pytest.raises(ValueError, match="samples"):
        to_json_bytes({"samples": []}, COLS, _rows(1))
    with pytest.raises(ValueError, match="columns"):
        to_json_bytes({"columns": []}, COLS, _rows(1))


def test_npz_round_trip() -> None:
    rows = _rows()
    rows[1, 1] = math.nan
    cols = [*COLS, "file", "allow_pickle"]  # names that would clash with np.savez's keywords
    rows = np.hstack([rows, np.ones((rows.shape[0], 2))])
    for compress in (True, False):
        data = to_npz_bytes(META, cols, rows, compress=compress)
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            assert set(npz.files) == {*cols, "meta_json"}
            meta = _strict_json(str(npz["meta_json"]).encode())
            assert meta["columns"] == cols and meta["summary"]["final_err_px"] is None
            assert meta["config"]["n"] == 7 and meta["units"]["tau1_Nm"] == "N·m"
            got = np.column_stack([npz[c] for c in meta["columns"]])
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, rows)
    with pytest.raises(ValueError, match="meta_json"):
        to_npz_bytes({}, ["meta_json"], np.zeros((1, 1)))


def test_write_run_files(tmp_path: Path) -> None:
    rows = _rows()
    csv_path = tmp_path / "out" / "run.csv"
    sidecar = write_run_files(csv_path, COLS, rows, META)
    assert sidecar == tmp_path / "out" / "run.json"
    header, got = _parse_csv(csv_path.read_bytes())
    assert header == COLS
    np.testing.assert_array_equal(got, rows)
    doc = _strict_json(sidecar.read_bytes())
    assert doc["csv"] == "run.csv" and doc["n_samples"] == rows.shape[0]
    assert doc["config"]["gain"] == 0.5 and doc["events"] == META["events"]
    assert doc["summary"]["rms_px"] == 0.125 and doc["columns"] == COLS
    assert str(tmp_path) not in sidecar.read_text()  # no machine paths in the sidecar
    assert sorted(p.name for p in csv_path.parent.iterdir()) == ["run.csv", "run.json"]
    with pytest.raises(ValueError, match="json"):
        write_run_files(tmp_path / "x.json", COLS, rows, META)


def test_to_jsonable() -> None:
    value = {1: (np.float32(1.5), {np.int64(2)}), "a": np.array([1.0, np.nan]), "b": -math.inf}
    assert to_jsonable(value) == {"1": [1.5, [2]], "a": [1.0, None], "b": None}
    with pytest.raises(TypeError):
        to_jsonable({"x": object()})


def test_run_meta_is_the_one_run_document() -> None:
    """Typed run objects and their stored JSON forms give the same document."""
    cfg = preset("case3")
    summary = summarize(cfg, sample_columns(cfg), np.zeros((0, len(sample_columns(cfg)))))
    summary = summary.model_copy(update={"final_error_px": math.nan, "motion_share": {"s2": None}})
    events = [Event(0.5, "set", {"gain": 0.1}), Event(1.0, "stop", {})]
    typed = run_meta(
        run="case3",
        config=cfg,
        status=RunStatus.STOPPED,
        reason="stopped by request",
        summary=summary,
        events=events,
    )
    stored_events = [
        {"seq": 0, "t_s": 0.5, "wall_time": "2025-01-31T12:00:00.000000Z", "kind": "set",
         "payload": {"gain": 0.1}},
        {"seq": 1, "t_s": 1.0, "wall_time": "2025-01-31T12:00:01.000000Z", "kind": "stop",
         "payload": {}},
    ]  # fmt: skip
    stored = run_meta(
        run="case3",
        config=cfg.model_dump(mode="json"),
        status="stopped",
        reason="stopped by request",
        summary=json.loads(json.dumps(summary.model_dump(mode="json"))),
        events=stored_events,
    )
    assert list(typed) == ["run", "config", "status", "reason", "summary", "events", "software"]
    assert typed["software"] == software_versions()  # mujoco, numpy, opencv … behind the numbers
    assert typed["status"] == "stopped" and typed["config"] == cfg.model_dump(mode="json")
    assert typed["summary"]["final_error_px"] is None  # NaN: strict JSON
    assert typed["summary"]["motion_share"] == {"s2": None}
    assert [e["kind"] for e in typed["events"]] == ["set", "stop"]
    assert typed["events"][0] == {
        "seq": 0, "t_s": 0.5, "wall_time": None, "kind": "set", "payload": {"gain": 0.1}
    }  # fmt: skip
    for e in stored["events"]:
        e["wall_time"] = None
    assert stored == typed
    doc = _strict_json(to_json_bytes(typed, COLS, _rows(3)))
    assert doc["format"] == FORMAT and doc["units"]["t_s"] == "s" and doc["columns"] == COLS
    assert RunSummary.model_validate(doc["summary"]).motion_share == {"s2": None}
    with pytest.raises(ValueError):
        run_meta(config={}, status="paused", reason=None, summary=None, events=[])


# --- JSON and NPZ as streams --------------------------------------------------------------
def _run_like(n: int) -> tuple[list[str], np.ndarray, list[np.ndarray]]:
    cols = ["k", "t_s", "x_1_px", "Jhat_1_2"]
    rows = np.random.default_rng(3).normal(size=(n, len(cols)))
    rows[:, 0] = np.arange(n)
    if n > 7:
        rows[7, 2] = np.nan
        rows[3, 3] = np.inf
    return cols, rows, [rows[i : i + 1000] for i in range(0, n, 1000)]


@pytest.mark.parametrize("n", [0, 1, 2500, 70_000])
def test_the_streamed_json_is_the_built_one_byte_for_byte(n: int, tmp_path: Path) -> None:
    from server.export import iter_json_chunks, to_json_bytes

    cols, rows, batches = _run_like(n)
    meta = {"id": "r", "events": [{"t_s": 0.0, "kind": "set"}], "summary": {"x_px": 1.5}}
    streamed = b"".join(iter_json_chunks(meta, cols, n, batches, directory=tmp_path))
    assert streamed == to_json_bytes(meta, cols, rows)
    assert list(tmp_path.iterdir()) == []  # the spool file is gone


@pytest.mark.parametrize("n", [0, 2500, 70_000])
def test_the_streamed_npz_holds_what_the_built_one_holds(n: int) -> None:
    from server.export import iter_npz_chunks, to_npz_bytes

    cols, rows, batches = _run_like(n)
    meta = {"id": "r"}
    streamed = b"".join(iter_npz_chunks(meta, cols, n, batches))
    with (
        np.load(io.BytesIO(streamed), allow_pickle=False) as got,
        np.load(io.BytesIO(to_npz_bytes(meta, cols, rows)), allow_pickle=False) as want,
    ):
        assert got.files == want.files
        for name in cols:
            np.testing.assert_array_equal(got[name], want[name])
        assert str(got["meta_json"]) == str(want["meta_json"])


def test_a_stream_keeps_the_rows_present_when_it_began_and_refuses_missing_ones() -> None:
    from server.export import iter_json_chunks, to_json_bytes

    cols, rows, batches = _run_like(2500)
    prefix = b"".join(iter_json_chunks({}, cols, 1200, batches))  # rows arrived later
    assert prefix == to_json_bytes({}, cols, rows[:1200])
    with pytest.raises(ValueError, match="holds 2500 of 3000 rows"):
        b"".join(iter_json_chunks({}, cols, 3000, batches))
