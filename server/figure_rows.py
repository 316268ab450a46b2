"""A run's samples reduced for its figures in bounded memory, every peak kept.

A long run (up to 200,000 cycles) is too long to load whole for a figure, and every n-th
row would lose a one-cycle torque or error peak before the figure is drawn. Instead its
rows are streamed in batches (:meth:`server.store.RunStore.iter_sample_batches`) into
:data:`FIGURE_BUCKETS` buckets of consecutive cycles, and each bucket becomes four rows
(the M4 aggregation of Jugel et al., VLDB 2014, per column):

1. its first row, as stored;
2. every column's lowest value in the bucket;
3. every column's highest value in the bucket;
4. its last row, as stored.

Rows 2 and 3 are not cycles of the run: they are timed at the bucket's middle cycle (their
``k`` and ``t_s`` are that cycle's), so that drawn, the bucket's line runs from its first
value down to its lowest and up to its highest at its middle, then to its last value.
A bucket is at most ``MAX_SIZE_PX / FIGURE_BUCKETS`` = 2.4 px wide in the widest figure
panel (2400 px; at most 0.96 px at the default sizes), so a peak is drawn at its exact
value within a bucket's width of its time; :func:`server.figures._envelope` reduces the
rows further per pixel column of a narrower panel.

Columns: a column NaN for a whole bucket stays NaN there; a bucket's NaN among values is
ignored (``np.fmin``/``np.fmax``: no warning). ``feature_status`` (0 measured … 3 tracker
lost, see :data:`server.sim.columns.FEATURE_STATUS_CODES`) is a code ordered by severity:
its lowest and highest are the bucket's best and worst cycle, so a lost tracker is not
hidden. What the rows no longer sum to is summed exactly while streaming
(:class:`RowTotals`): the figures' cumulative motion Σ|u|, motion share and RMS torque.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from server.store import RunStore

__all__ = [
    "FIGURE_BUCKETS",
    "MAX_FIGURE_ROWS",
    "ROWS_PER_BUCKET",
    "TIME_COLUMNS",
    "FigureRows",
    "RowTotals",
    "figure_rows",
    "reduce_batches",
    "totals_columns",
]

FIGURE_BUCKETS = 1000
"""Buckets of consecutive cycles a long run is reduced to for a figure [-]."""

ROWS_PER_BUCKET = 4
"""Rows each bucket becomes: first, lowest, highest, last [-]."""

MAX_FIGURE_ROWS = FIGURE_BUCKETS * ROWS_PER_BUCKET
"""Rows a figure holds at most per run (4000); a run of at most this many rows is passed
through as stored."""

TIME_COLUMNS = ("k", "t_s")
"""Columns that time a row: in the lowest and highest rows they are the middle cycle's."""

BATCH_ROWS = 2000
"""Rows read from the store at once [-]."""


@dataclass(frozen=True)
class RowTotals:
    """Sums over every stored cycle of a run whose rows were reduced.

    Attributes:
        columns: The summed columns' names, S of them.
        abs_cumsum: Σ|x| over the run's cycles from the first up to and including the
            cycle of each reduced row (a lowest/highest row: its middle cycle), NaN counted
            as 0; shape (R, S), in the column's unit (u: [deg]).
        sum_sq: Σx² over the finite values of each column, shape (S,) [unit²].
        n_finite: Finite values of each column, shape (S,) [-].
    """

    columns: tuple[str, ...]
    abs_cumsum: np.ndarray
    sum_sq: np.ndarray
    n_finite: np.ndarray

    def index(self, name: str) -> int | None:
        """Position of column ``name`` among :attr:`columns`, or None."""
        return self.columns.index(name) if name in self.columns else None

    def rms(self, name: str) -> float | None:
        """RMS of column ``name`` over its finite values (None: none, or not summed)."""
        i = self.index(name)
        if i is None or self.n_finite[i] == 0:
            return None
        return float(np.sqrt(self.sum_sq[i] / self.n_finite[i]))


@dataclass(frozen=True)
class FigureRows:
    """A run's rows for a figure.

    Attributes:
        columns: Sample column names, C of them.
        rows: Shape (R, C) float64: the stored rows when the run has at most
            ``4 × buckets`` of them, else four rows per bucket (see the module).
        n_source: Stored rows the figure shows (R when passed through) [-].
        totals: The exact sums of the reduced run (None: rows passed through).
    """

    columns: list[str]
    rows: np.ndarray
    n_source: int
    totals: RowTotals | None = None


def totals_columns(columns: Sequence[str]) -> list[str]:
    """The columns the figures sum over a run: commands ``u_*`` [deg] (motion, share) and
    torques ``tau_*`` [N·m] (RMS)."""
    return [c for c in columns if c.startswith(("u_", "tau_"))]


def _bounds(n: int, buckets: int) -> np.ndarray:
    """First row of each bucket and, last, n: shape (buckets + 1,)."""
    b = np.arange(buckets + 1, dtype=np.int64)
    return (b * n + buckets - 1) // buckets


def reduce_batches(
    columns: Sequence[str],
    batches: Iterable[np.ndarray],
    n_rows: int,
    *,
    buckets: int = FIGURE_BUCKETS,
    sum_columns: Sequence[str] = (),
) -> FigureRows:
    """The first ``n_rows`` rows of ``batches`` as a figure's rows, holding one batch and
    the buckets at a time.

    Args:
        columns: Column names, C of them.
        batches: The run's rows in cycle order, each of shape (b, C) float64; read until
            ``n_rows`` rows (later ones are not read: a run that goes on is shown up to
            ``n_rows``).
        n_rows: Rows to show (the run's stored rows when it was looked up) [-].
        buckets: Buckets of consecutive cycles [-]; with ``n_rows <= 4 × buckets`` the rows
            are returned as they are.
        sum_columns: Columns to sum exactly (:class:`RowTotals`) when reduced.

    Returns:
        The rows: as stored, or ``4 × buckets`` rows (fewer if the batches ended early:
        buckets without rows are left out).
    """
    if buckets < 1:
        raise ValueError("buckets must be >= 1")
    width = len(columns)
    if n_rows <= ROWS_PER_BUCKET * buckets:
        parts, got = [], 0
        for batch in batches:
            parts.append(batch[: n_rows - got])
            got += parts[-1].shape[0]
            if got >= n_rows:
                break
        rows = np.concatenate(parts) if parts else np.empty((0, width), dtype=np.float64)
        return FigureRows(list(columns), rows, rows.shape[0])
    return _Buckets(columns, n_rows, buckets, sum_columns).fill(batches)


class _Buckets:
    """The running state of :func:`reduce_batches` for a long run (B buckets, C columns)."""

    def __init__(
        self, columns: Sequence[str], n: int, buckets: int, sum_columns: Sequence[str]
    ) -> None:
        self.columns = list(columns)
        self.n, self.b = n, buckets
        width = len(self.columns)
        self.bounds = _bounds(n, buckets)
        self.middle = (self.bounds[:-1] + self.bounds[1:] - 1) // 2  # (B,) row index
        self.first = np.full((buckets, width), np.nan)
        self.last = np.full((buckets, width), np.nan)
        self.lo = np.full((buckets, width), np.nan)
        self.hi = np.full((buckets, width), np.nan)
        self.time_idx = [self.columns.index(c) for c in TIME_COLUMNS if c in self.columns]
        self.mid_time = np.full((buckets, len(self.time_idx)), np.nan)
        self.sum_idx = [self.columns.index(c) for c in sum_columns if c in self.columns]
        s = len(self.sum_idx)
        # Σ|x| through each bucket's first, middle and last cycle (the reduced rows' cycles)
        self.cum = np.zeros((buckets, ROWS_PER_BUCKET, s))
        self.sum_sq = np.zeros(s)
        self.n_finite = np.zeros(s, dtype=np.int64)
        self.carry = np.zeros(s)  # Σ|x| of the rows before the current batch
        self.seen = 0

    def fill(self, batches: Iterable[np.ndarray]) -> FigureRows:
        for batch in batches:
            self._add(batch[: self.n - self.seen])
            if self.seen >= self.n:
                break
        return self._rows()

    def _add(self, batch: np.ndarray) -> None:
        m = batch.shape[0]
        if m == 0:
            return
        i0 = self.seen
        idx = np.arange(i0, i0 + m, dtype=np.int64)
        bucket = np.searchsorted(self.bounds, idx, side="right") - 1  # (m,)
        starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
        ends = np.r_[starts[1:], m] - 1
        ub = bucket[starts]  # the buckets in this batch, in order
        by_column = np.ascontiguousarray(batch.T)  # reduceat along rows: ~3x faster
        self.lo[ub] = np.fmin(self.lo[ub], np.fmin.reduceat(by_column, starts, axis=1).T)
        self.hi[ub] = np.fmax(self.hi[ub], np.fmax.reduceat(by_column, starts, axis=1).T)
        begins = idx[starts] == self.bounds[ub]  # the bucket's first row is in this batch
        self.first[ub[begins]] = batch[starts[begins]]
        self.last[ub] = batch[ends]
        mid = self.middle[ub]
        here = (mid >= i0) & (mid < i0 + m)
        if self.time_idx:
            self.mid_time[ub[here]] = batch[np.ix_(mid[here] - i0, self.time_idx)]
        if self.sum_idx:
            self._sum(batch[:, self.sum_idx], i0, ub)
        self.seen += m

    def _sum(self, values: np.ndarray, i0: int, ub: np.ndarray) -> None:
        finite = np.isfinite(values)
        self.sum_sq += np.square(np.where(finite, values, 0.0)).sum(axis=0)
        self.n_finite += finite.sum(axis=0)
        cum = self.carry + np.cumsum(np.where(finite, np.abs(values), 0.0), axis=0)  # (m, S)
        m = values.shape[0]
        first, last = self.bounds[ub], self.bounds[ub + 1] - 1
        for slot, at in enumerate((first, self.middle[ub], self.middle[ub], last)):
            here = (at >= i0) & (at < i0 + m)
            self.cum[ub[here], slot] = cum[at[here] - i0]
        self.carry = cum[-1]

    def _rows(self) -> FigureRows:
        lo, hi = self.lo.copy(), self.hi.copy()
        lo[:, self.time_idx] = self.mid_time
        hi[:, self.time_idx] = self.mid_time
        rows = np.stack([self.first, lo, hi, self.last], axis=1)  # (B, 4, C)
        filled = int(np.searchsorted(self.bounds, self.seen, side="left"))  # buckets begun
        done = filled if self.seen >= self.n else max(0, filled - 1)  # a partial one: out
        out = rows[:done].reshape(done * ROWS_PER_BUCKET, len(self.columns))
        names = tuple(self.columns[i] for i in self.sum_idx)
        cum = self.cum[:done].reshape(done * ROWS_PER_BUCKET, len(self.sum_idx))
        totals = RowTotals(names, cum, self.sum_sq, self.n_finite)
        return FigureRows(self.columns, out, self.seen, totals)


def figure_rows(
    store: RunStore,
    run_id: str,
    columns: Sequence[str] | None,
    n_rows: int,
    *,
    buckets: int = FIGURE_BUCKETS,
    batch: int = BATCH_ROWS,
) -> FigureRows:
    """Run ``run_id``'s first ``n_rows`` stored rows for a figure (:func:`reduce_batches`),
    streamed from ``store`` in batches of ``batch`` rows; ``columns``: the run's column
    names (None: none set yet, so no rows).

    Raises:
        RunNotFound: the run is unknown, or was deleted while it was read.
    """
    names = list(columns or ())
    batches = store.iter_sample_batches(run_id, batch)
    if not names or n_rows <= 0:
        return FigureRows(names, np.empty((0, len(names)), dtype=np.float64), 0)
    return reduce_batches(
        names, batches, n_rows, buckets=buckets, sum_columns=totals_columns(names)
    )
