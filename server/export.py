"""Pure functions turning a run's samples and metadata into CSV, JSON and NPZ downloads.

:func:`run_meta` is the one builder of a run's exported metadata (identity, config,
status, reason, summary, events, software versions), used by the CLI, the reproduction
and the API; the writers add ``format``, the ``columns`` and their ``units``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel

from server.sim.columns import column_unit, column_units
from server.sim.types import RunStatus
from server.versions import software_versions

__all__ = [
    "COLUMN_CHUNK_VALUES",
    "CSV_CHUNK_ROWS",
    "FORMAT",
    "ColumnSpool",
    "EventLike",
    "column_unit",
    "column_units",
    "iter_csv_chunks",
    "iter_json_chunks",
    "iter_npz_chunks",
    "run_meta",
    "to_csv_bytes",
    "to_json_bytes",
    "to_jsonable",
    "to_npz_bytes",
    "write_run_files",
]

#: Value of the "format" key in JSON documents, sidecars and NPZ ``meta_json``.
FORMAT = "pa10-servo.run.v1"
#: Rows formatted per CSV chunk (bounds the memory of one chunk).
CSV_CHUNK_ROWS = 4096
#: Values of one column formatted or written per JSON/NPZ chunk (512 KiB of float64).
COLUMN_CHUNK_VALUES = 65536
_INTEGRAL = re.compile(r"\.0(?=[,\n])")


def to_jsonable(obj: Any) -> Any:
    """Convert ``obj`` to strict-JSON-ready Python values.

    Mappings become dicts with string keys, sequences/sets/arrays become lists,
    numpy scalars and dataclasses are unpacked, and non-finite floats (NaN,
    ±inf) become None, so the result dumps with ``allow_nan=False``.

    Raises:
        TypeError: For values with no JSON equivalent.
    """
    if obj is None or isinstance(obj, str | bool | int):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.generic | np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    raise TypeError(f"value of type {type(obj).__name__} has no JSON form")


class EventLike(Protocol):
    """An applied change: a run's ``Event`` or a stored ``EventRecord``."""

    @property
    def t_s(self) -> float | None: ...

    @property
    def kind(self) -> str: ...

    @property
    def payload(self) -> Mapping[str, Any]: ...


def _event(seq: int, event: EventLike | Mapping[str, Any]) -> dict[str, Any]:
    get = event.get if isinstance(event, Mapping) else lambda k: getattr(event, k, None)
    stored_seq = get("seq")
    return {
        "seq": int(stored_seq) if stored_seq is not None else seq,
        "t_s": get("t_s"),
        "wall_time": get("wall_time"),
        "kind": get("kind"),
        "payload": dict(get("payload") or {}),
    }


def run_meta(
    *,
    config: BaseModel | Mapping[str, Any],
    status: RunStatus | str,
    reason: str | None,
    summary: BaseModel | Mapping[str, Any] | None,
    events: Sequence[EventLike | Mapping[str, Any]],
    **identity: Any,
) -> dict[str, Any]:
    """The metadata of an exported run, as JSON-ready values (NaN → None).

    Layout: ``{**identity, "config", "status", "reason", "summary", "events",
    "software"}``, each event ``{"seq", "t_s" [s], "wall_time" (ISO-8601 UTC, None if
    never stored), "kind", "payload"}``; ``software`` holds the versions of Python,
    pa10-servo, mujoco, numpy and OpenCV of the process that writes the document
    (:func:`server.versions.software_versions`). ``identity`` holds what names the run:
    ``id``, ``preset``, ``created_at`` … (the API), ``run``, ``label`` (the reproduction).

    Args:
        config: the RunConfig (or its stored JSON form).
        status: the run's status; reason: why it ended.
        summary: the RunSummary (or its stored JSON form), None before the run ended.
        events: the applied changes in order.
    """

    def plain(obj: BaseModel | Mapping[str, Any] | None) -> Any:
        return obj.model_dump(mode="json") if isinstance(obj, BaseModel) else obj

    meta = {
        **identity,
        "config": plain(config),
        "status": RunStatus(status).value,
        "reason": reason,
        "summary": plain(summary),
        "events": [_event(i, e) for i, e in enumerate(events)],
        "software": software_versions(),
    }
    jsonable: dict[str, Any] = to_jsonable(meta)
    return jsonable


def _dumps(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=False, ensure_ascii=False, separators=(",", ":")).encode()


def _check_rows(columns: Sequence[str], rows: np.ndarray) -> np.ndarray:
    arr = np.asarray(rows, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        raise ValueError(f"rows must have shape (N, {len(columns)}); got {arr.shape}")
    return arr


def _document(meta: Mapping[str, Any], columns: Sequence[str]) -> dict[str, Any]:
    """Return ``{"format", **meta, "units", "columns"}`` as JSON-ready values."""
    clash = {"format", "columns"} & set(meta)
    if clash:
        raise ValueError(f"meta must not contain the reserved keys {sorted(clash)}")
    units = column_units(columns) | dict(meta.get("units") or {})
    return {"format": FORMAT, **to_jsonable(meta), "units": units, "columns": list(columns)}


def _csv_header(columns: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(columns)
    return buf.getvalue()


def _csv_block(rows: np.ndarray) -> str:
    """Format rows as CSV lines: shortest exact repr, '12' for 12.0, NaN as 'nan'."""
    if rows.shape[0] == 0:
        return ""
    text = "\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n"
    return _INTEGRAL.sub("", text)


def iter_csv_chunks(columns: Sequence[str], row_batches: Iterable[np.ndarray]) -> Iterator[bytes]:
    """Yield a CSV file as UTF-8 chunks: the header line, then the rows of each batch.

    Format: header = the column names (quoted only if they contain ``,`` ``"``
    or a newline), ``\\n`` line ends, one line per control cycle. Each value is
    Python's shortest round-trip ``repr`` of the float64, so ``float(text)``
    gives back the exact value; integral values drop ``.0`` (``12`` not
    ``12.0``), NaN is ``nan`` (not an empty field, which would make a blank
    line of a one-column row), ±inf is ``inf``/``-inf``. numpy ``loadtxt``,
    pandas and ``float()`` all read these back.

    Args:
        columns: Column names, C of them.
        row_batches: Arrays of shape (N_i, C) in row order.

    Raises:
        ValueError: A batch does not have C columns (raised when reached).
    """
    yield _csv_header(columns).encode()
    for batch in row_batches:
        arr = _check_rows(columns, batch)
        for start in range(0, arr.shape[0], CSV_CHUNK_ROWS):
            yield _csv_block(arr[start : start + CSV_CHUNK_ROWS]).encode()


def to_csv_bytes(columns: Sequence[str], rows: np.ndarray) -> bytes:
    """Return the whole CSV for rows of shape (N, C); format as :func:`iter_csv_chunks`."""
    arr = _check_rows(columns, rows)
    return b"".join(iter_csv_chunks(columns, [arr]))


def _column_values(col: np.ndarray) -> list[Any]:
    if np.isfinite(col).all():
        return col.tolist()
    obj = col.astype(object)
    obj[~np.isfinite(col)] = None
    return obj.tolist()


def to_json_bytes(meta: Mapping[str, Any], columns: Sequence[str], rows: np.ndarray) -> bytes:
    """Return a strict JSON document (UTF-8) for a run.

    Layout: ``{"format", **meta, "units": {column: unit}, "columns": [...],
    "samples": {column: [values]}}``. ``meta`` typically holds ``id``,
    ``config``, ``events``, ``summary`` and optionally ``units`` overrides.
    Floats are exact (shortest repr); NaN and ±inf become ``null``.

    Args:
        meta: JSON-able run metadata (see :func:`to_jsonable`).
        columns: Column names, C of them.
        rows: Samples of shape (N, C).
    """
    arr = _check_rows(columns, rows)
    doc = _document(meta, columns)
    if "samples" in meta:
        raise ValueError("meta must not contain the reserved key 'samples'")
    doc["samples"] = {c: _column_values(arr[:, i]) for i, c in enumerate(columns)}
    return _dumps(doc)


def to_npz_bytes(
    meta: Mapping[str, Any], columns: Sequence[str], rows: np.ndarray, compress: bool = True
) -> bytes:
    """Return a ``.npz`` archive: one float64 array (N,) per column plus ``meta_json``.

    ``meta_json`` is a 0-d unicode array holding the JSON of ``{"format",
    **meta, "units", "columns"}``, so ``np.load(f, allow_pickle=False)``
    reads everything; ``columns`` keeps the column order.

    Args:
        meta: JSON-able run metadata.
        columns: Column names, C of them; none may be ``meta_json``.
        rows: Samples of shape (N, C).
        compress: Use zip deflate (smaller, slower).
    """
    arr = _check_rows(columns, rows)
    if "meta_json" in columns:
        raise ValueError("a column must not be named 'meta_json'")
    arrays = {c: np.ascontiguousarray(arr[:, i]) for i, c in enumerate(columns)}
    arrays["meta_json"] = np.array(_dumps(_document(meta, columns)).decode())
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for name, values in arrays.items():  # as np.savez, without its keyword clashes
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, values, allow_pickle=False)
    return buf.getvalue()


class ColumnSpool:
    """Row batches in, one column at a time out, through a temporary file.

    JSON and NPZ hold the samples column by column while the store yields them row by
    row: the spool writes each batch's columns to their places in a column-major
    temporary file (``n_rows`` × C float64, deleted when closed), then reads a column
    back in chunks. Memory: one batch plus one chunk, whatever the run's length.

    Args:
        n_rows: rows to keep (later ones are ignored: a running run's export is the
            prefix it had when the export began).
        n_columns: C.
        directory: where the temporary file goes (default: the system's).

    Raises:
        ValueError: fewer than ``n_rows`` rows were added when a column is read.
    """

    def __init__(self, n_rows: int, n_columns: int, directory: Path | None = None) -> None:
        self.n_rows, self.n_columns = int(n_rows), int(n_columns)
        self._file = tempfile.TemporaryFile(dir=directory)  # noqa: SIM115 - see close()
        self._filled = 0

    def add(self, rows: np.ndarray) -> None:
        """Append rows of shape (N, C) (beyond ``n_rows``: dropped)."""
        arr = np.asarray(rows, dtype="<f8")
        if arr.ndim != 2 or arr.shape[1] != self.n_columns:
            raise ValueError(f"rows must have shape (N, {self.n_columns}); got {arr.shape}")
        arr = arr[: max(0, self.n_rows - self._filled)]
        if arr.shape[0] == 0:
            return
        fd = self._file.fileno()
        for c in range(self.n_columns):
            offset = (c * self.n_rows + self._filled) * 8
            os.pwrite(fd, np.ascontiguousarray(arr[:, c]).tobytes(), offset)
        self._filled += arr.shape[0]

    def column(self, c: int, chunk: int = COLUMN_CHUNK_VALUES) -> Iterator[np.ndarray]:
        """Column ``c`` in order, as float64 arrays of at most ``chunk`` values."""
        if self._filled < self.n_rows:
            raise ValueError(f"the spool holds {self._filled} of {self.n_rows} rows")
        fd = self._file.fileno()
        for start in range(0, self.n_rows, chunk):
            n = min(chunk, self.n_rows - start)
            data = os.pread(fd, n * 8, (c * self.n_rows + start) * 8)
            yield np.frombuffer(data, dtype="<f8")

    def close(self) -> None:
        """Delete the temporary file."""
        self._file.close()

    def __enter__(self) -> ColumnSpool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _spooled(
    columns: Sequence[str],
    n_rows: int,
    row_batches: Iterable[np.ndarray],
    directory: Path | None,
) -> ColumnSpool:
    spool = ColumnSpool(n_rows, len(columns), directory)
    try:
        for batch in row_batches:
            spool.add(_check_rows(columns, batch))
            if spool._filled >= n_rows:
                break
    except BaseException:
        spool.close()
        raise
    return spool


def iter_json_chunks(
    meta: Mapping[str, Any],
    columns: Sequence[str],
    n_rows: int,
    row_batches: Iterable[np.ndarray],
    *,
    directory: Path | None = None,
) -> Iterator[bytes]:
    """Yield the document of :func:`to_json_bytes` as UTF-8 chunks, byte for byte the same.

    The first ``n_rows`` rows of ``row_batches`` go through a :class:`ColumnSpool`
    (in ``directory``), so memory stays at one batch and one chunk of one column.

    Raises:
        ValueError: a batch of the wrong width, or fewer than ``n_rows`` rows.
    """
    if "samples" in meta:
        raise ValueError("meta must not contain the reserved key 'samples'")
    head = _dumps(_document(meta, columns))
    with _spooled(columns, n_rows, row_batches, directory) as spool:
        yield head[:-1] + b',"samples":{'
        for i, name in enumerate(columns):
            parts = [b"," if i else b"", _dumps(name), b":["]
            first = True
            for chunk in spool.column(i):
                text = _dumps(_column_values(chunk))[1:-1]
                parts.append(text if first else b"," + text)
                first = False
            parts.append(b"]")
            yield b"".join(parts)
        yield b"}}"


class _Sink:
    """A write-only, unseekable file that collects what a ZipFile writes (for streaming)."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def write(self, data: bytes) -> int:
        self._parts.append(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def take(self) -> bytes:
        data, self._parts = b"".join(self._parts), []
        return data


def iter_npz_chunks(
    meta: Mapping[str, Any],
    columns: Sequence[str],
    n_rows: int,
    row_batches: Iterable[np.ndarray],
    *,
    compress: bool = True,
    directory: Path | None = None,
) -> Iterator[bytes]:
    """Yield an archive with the contents of :func:`to_npz_bytes`, streamed.

    The same members (one ``<column>.npy`` of shape (n_rows,) each, then
    ``meta_json``), written by ``zipfile`` to an unseekable stream (sizes in data
    descriptors, which ``np.load`` reads), through a :class:`ColumnSpool`.

    Raises:
        ValueError: a column named ``meta_json``, a batch of the wrong width, or fewer
            than ``n_rows`` rows.
    """
    if "meta_json" in columns:
        raise ValueError("a column must not be named 'meta_json'")
    meta_json = np.array(_dumps(_document(meta, columns)).decode())
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    header = {"descr": "<f8", "fortran_order": False, "shape": (n_rows,)}
    with _spooled(columns, n_rows, row_batches, directory) as spool:
        sink = _Sink()
        with zipfile.ZipFile(sink, "w", compression=method) as zf:
            for i, name in enumerate(columns):
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array_header_1_0(f, header)
                    for chunk in spool.column(i):
                        f.write(chunk.tobytes())
                        if len(sink._parts) > 16:
                            yield sink.take()
                yield sink.take()
            with zf.open("meta_json.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, meta_json, allow_pickle=False)
        yield sink.take()


def _atomic_write(path: Path, chunks: Iterable[bytes]) -> None:
    """Write ``chunks`` to a temporary file beside ``path``, then rename it over ``path``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            for chunk in chunks:
                f.write(chunk)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_run_files(
    csv_path: Path, columns: Sequence[str], rows: np.ndarray, meta: Mapping[str, Any]
) -> Path:
    """Write the samples CSV and a JSON sidecar (same stem, ``.json``) for the CLI.

    The sidecar is ``{"format", **meta, "units", "columns", "n_samples",
    "csv": <CSV file name>}`` (``meta``: config, events, summary). Both files
    are written atomically; missing parent directories are created.

    Args:
        csv_path: Target CSV file; must not end in ``.json``.
        columns: Column names, C of them.
        rows: Samples of shape (N, C).
        meta: JSON-able run metadata.

    Returns:
        The path of the JSON sidecar.
    """
    csv_path = Path(csv_path)
    sidecar = csv_path.with_suffix(".json")
    if sidecar == csv_path:
        raise ValueError("the CSV path must not end in .json (that name is the sidecar)")
    arr = _check_rows(columns, rows)
    doc = _document(meta, columns) | {"n_samples": int(arr.shape[0]), "csv": csv_path.name}
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(csv_path, iter_csv_chunks(columns, [arr]))
    _atomic_write(sidecar, [_dumps(doc), b"\n"])
    return sidecar
