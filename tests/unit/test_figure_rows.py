"""Tests of a long run's rows reduced for its figures (server.figure_rows)."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import numpy as np
import pytest

from server.figure_rows import (
    MAX_FIGURE_ROWS,
    ROWS_PER_BUCKET,
    FigureRows,
    reduce_batches,
    totals_columns,
)

COLUMNS = ["k", "t_s", "e_1_px", "u_2_deg", "tau_2_Nm", "feature_status"]


def _rows(n: int, seed: int = 0) -> np.ndarray:
    """n synthetic rows of COLUMNS: k, t = 34 ms · k, noise, a status code 0 … 3."""
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, len(COLUMNS)))
    rows[:, 0] = np.arange(n)
    rows[:, 1] = 0.034 * np.arange(n)
    rows[:, 5] = 0.0
    return rows


def _batches(rows: np.ndarray, size: int) -> Iterator[np.ndarray]:
    for i in range(0, rows.shape[0], size):
        yield rows[i : i + size].copy()  # a fresh array, as the store decodes each batch


def _reduce(rows: np.ndarray, buckets: int, batch: int = 333) -> FigureRows:
    return reduce_batches(
        COLUMNS,
        _batches(rows, batch),
        rows.shape[0],
        buckets=buckets,
        sum_columns=totals_columns(COLUMNS),
    )


@pytest.mark.filterwarnings("error")  # an all-NaN bucket must not warn
def test_each_bucket_is_its_first_lowest_highest_and_last_row() -> None:
    n, buckets = 10_007, 50
    rows = _rows(n)
    rows[500:900, 2] = np.nan  # whole buckets without e, and buckets with part of it
    rows[3, 3] = np.nan  # one NaN among a bucket's u
    got = _reduce(rows, buckets)
    assert got.rows.shape == (ROWS_PER_BUCKET * buckets, len(COLUMNS))
    assert got.n_source == n and got.columns == COLUMNS
    starts = [-(-b * n // buckets) for b in range(buckets + 1)]  # ⌈b·n/B⌉
    for b in range(buckets):
        part = rows[starts[b] : starts[b + 1]]
        first, lo, hi, last = got.rows[4 * b : 4 * b + 4]
        np.testing.assert_array_equal(first, part[0])
        np.testing.assert_array_equal(last, part[-1])
        middle = rows[(starts[b] + starts[b + 1] - 1) // 2]
        for reduced, fn in ((lo, np.fmin), (hi, np.fmax)):
            np.testing.assert_array_equal(reduced[:2], middle[:2])  # timed at the middle
            np.testing.assert_array_equal(reduced[2:], fn.reduce(part[:, 2:], axis=0))
    e = got.rows[:, 2]
    assert np.isnan(e).sum() == 6  # one bucket NaN throughout (4 rows), two at one end
    assert np.isfinite(got.rows[:, 3]).all()  # the NaN among u values is ignored
    assert np.all(np.diff(got.rows[:, 1]) >= 0)  # drawn in time order


def test_a_one_cycle_spike_anywhere_is_kept_with_its_bucket_time() -> None:
    n, buckets = 20_000, 100
    for where in (0, 1, 12_345, 19_998, n - 1):
        rows = _rows(n, seed=where)
        rows[where, 4] = 250.0
        rows[where + 1 if where + 1 < n else where - 1, 2] = -80.0
        got = _reduce(rows, buckets, batch=1_999)
        tau, e, t = got.rows[:, 4], got.rows[:, 2], got.rows[:, 1]
        assert tau.max() == 250.0 and e.min() == -80.0, where
        at = t[np.flatnonzero(tau == 250.0)]
        width = 0.034 * n / buckets
        assert np.all(np.abs(at - 0.034 * where) <= width), where  # within its bucket


def test_the_worst_feature_status_of_a_bucket_is_kept() -> None:
    rows = _rows(5_000)
    rows[2_222, 5] = 3.0  # one cycle with the tracker lost
    got = _reduce(rows, 10)
    assert 3.0 in got.rows[:, 5]
    assert set(np.unique(got.rows[:, 5])) == {0.0, 3.0}  # codes, never a blend of them


def test_the_totals_are_exact_over_every_cycle() -> None:
    n, buckets = 9_001, 40
    rows = _rows(n)
    rows[100:140, 3] = np.nan  # cycles without a command
    got = _reduce(rows, buckets)
    totals = got.totals
    assert totals is not None and totals.columns == ("u_2_deg", "tau_2_Nm")
    cum = np.cumsum(np.nan_to_num(np.abs(rows[:, [3, 4]])), axis=0)
    k = got.rows[:, 0].astype(int)  # the cycle of each reduced row (the middle one's)
    np.testing.assert_allclose(totals.abs_cumsum, cum[k], rtol=1e-12)
    assert totals.abs_cumsum[-1, 0] == pytest.approx(np.nansum(np.abs(rows[:, 3])), rel=1e-12)
    assert totals.rms("tau_2_Nm") == pytest.approx(np.sqrt(np.mean(rows[:, 4] ** 2)), rel=1e-12)
    assert totals.n_finite.tolist() == [n - 40, n]
    assert totals.rms("e_1_px") is None  # not summed


def test_a_run_within_the_bound_passes_through_unchanged() -> None:
    buckets = 25
    bound = ROWS_PER_BUCKET * buckets
    rows = _rows(bound)
    same = _reduce(rows, buckets, batch=7)
    assert same.totals is None and same.n_source == bound
    assert same.rows.tobytes() == rows.tobytes()
    longer = _reduce(_rows(bound + 1), buckets)
    assert longer.rows.shape[0] == bound and longer.totals is not None
    empty = reduce_batches(COLUMNS, iter(()), 0)
    assert empty.rows.shape == (0, len(COLUMNS))
    assert MAX_FIGURE_ROWS == 4000


def test_at_most_one_batch_is_held_and_nothing_past_the_rows_is_read() -> None:
    """The reduction keeps the buckets, never the batches: when the next batch is read, no
    batch before the one just reduced is alive (no view of it kept either); and the rows
    stored after the run was looked up (a run that goes on) are not read."""
    n, size = 30_000, 1_000
    rows = _rows(n + 5 * size)
    alive: list[weakref.ref[np.ndarray]] = []
    read = 0

    def batches() -> Iterator[np.ndarray]:
        nonlocal read
        for i in range(0, rows.shape[0], size):
            gc.collect()
            held = [ref for ref in alive[:-1] if ref() is not None]
            assert not held, f"{len(held)} earlier batches still held at batch {i // size}"
            batch = rows[i : i + size].copy()
            alive.append(weakref.ref(batch))
            read += 1
            yield batch

    got = reduce_batches(COLUMNS, batches(), n, buckets=100, sum_columns=["tau_2_Nm"])
    assert read == n // size  # stopped at the n rows looked up
    assert got.n_source == n and got.rows.shape == (400, len(COLUMNS))
    assert got.rows[-1, 0] == n - 1
