"""The sample row (one per control cycle): its columns, their units, encoding and reading.

This is the one place that knows the column layout, shared by the CSV, the database,
the API and the figures. :class:`RowLayout` encodes a cycle's values into a row;
:class:`SampleTable` reads columns back by name.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from server.sim.config import RunConfig

__all__ = [
    "FEATURE_STATUS_CODES",
    "RowLayout",
    "SampleTable",
    "column_unit",
    "column_units",
    "sample_columns",
]

N_JOINTS = 7
"""Joints of the PA10; θ and τ columns exist for all of them."""

_PREFIX_UNITS = (("Jhat_", "px/deg"), ("Jtrue_", "px/deg"), ("Phi_", "-"))
_SUFFIX_UNITS = (("_px", "px"), ("_deg", "deg"), ("_Nm", "N·m"))
_EXACT_UNITS = {
    "k": "-",
    "t_s": "s",
    "track_score": "-",
    "track_err_px": "px",
    "feature_status": "-",
}

FEATURE_STATUS_CODES = {"ok": 0, "dropped": 1, "occluded": 2, "lost": 3}
"""``feature_status`` column: how the cycle's features were measured (0 = measured)."""


def column_unit(name: str) -> str:
    """Return the unit of a sample column from the naming convention.

    ``k`` -> "-", ``t_s`` -> "s", ``Jhat_*``/``Jtrue_*`` -> "px/deg",
    ``Phi_*`` -> "-", ``track_score`` -> "-", ``*_px`` -> "px",
    ``*_deg`` -> "deg", ``*_Nm`` -> "N·m"; anything else -> "" (unknown).
    """
    if name in _EXACT_UNITS:
        return _EXACT_UNITS[name]
    for prefix, unit in _PREFIX_UNITS:
        if name.startswith(prefix):
            return unit
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def column_units(columns: Sequence[str]) -> dict[str, str]:
    """Return ``{column: unit}`` for the given columns (see :func:`column_unit`)."""
    return {c: column_unit(c) for c in columns}


def _columns(m: int, active: Sequence[int]) -> list[str]:
    feats = range(1, m + 1)
    cols = ["k", "t_s"]
    for i in feats:
        cols += [f"x_{i}_px", f"xd_{i}_px", f"e_{i}_px"]
    for j in range(1, N_JOINTS + 1):
        cols += [f"theta_{j}_deg", f"tau_{j}_Nm"]
    cols += [f"u_{j}_deg" for j in active]
    cols += [f"Jhat_{i}_{j}" for i in feats for j in active]
    cols += [f"Jtrue_{i}_{j}" for i in feats for j in active]
    cols += [f"Phi_{a}_{b}" for a in active for b in active]
    cols += ["track_score", "track_err_px", "feature_status"]
    return cols


def sample_columns(config: RunConfig) -> list[str]:
    """Column names for a run, in order.

    ``k``, ``t_s``; per feature i (1-based) ``x_{i}_px``, ``xd_{i}_px``, ``e_{i}_px``;
    per joint j = 1..7 ``theta_{j}_deg``, ``tau_{j}_Nm``; per active joint
    ``u_{j}_deg``; ``Jhat_{i}_{j}`` and ``Jtrue_{i}_{j}`` [px/deg] for active j;
    ``Phi_{a}_{b}`` for active a, b; ``track_score``, ``track_err_px`` (RMS over the
    tracked points of measured − projected); ``feature_status`` (0 measured, 1 frame
    dropped, 2 marker occluded, 3 tracker lost: the controller held still).
    """
    return RowLayout.of(config).columns


@dataclass(frozen=True)
class RowLayout:
    """The row layout of a run with ``m`` features and the given active joints.

    Attributes:
        m: number of features.
        active_joints: active joints, 1-based PA10 numbers (n of them).
    """

    m: int
    active_joints: tuple[int, ...]

    @classmethod
    def of(cls, config: RunConfig) -> RowLayout:
        """The layout of a run configuration."""
        return cls(len(config.features), tuple(config.active_joints))

    @property
    def n(self) -> int:
        """Number of active joints."""
        return len(self.active_joints)

    @property
    def columns(self) -> list[str]:
        """The column names in row order (see :func:`sample_columns`)."""
        return _columns(self.m, self.active_joints)

    def encode(
        self,
        *,
        k: int,
        t_s: float,
        x_px: np.ndarray,
        xd_px: np.ndarray,
        theta_deg: np.ndarray,
        tau_Nm: np.ndarray,
        u_deg: np.ndarray | None,
        jhat: np.ndarray | None,
        jtrue: np.ndarray,
        phi: np.ndarray | None,
        track_score: float,
        track_err_px: float,
        feature_status: int = 0,
    ) -> np.ndarray:
        """One row (float64) from a cycle's values; ``e = x − xd`` is computed here.

        Args:
            k: cycle index [-]; t_s: simulated time [s].
            x_px, xd_px: features and their targets (m,) [px].
            theta_deg (7,) [deg], tau_Nm (7,) [N·m]: all joints.
            u_deg: command sent (n,) [deg]; jhat, jtrue: (m, n) [px/deg]; phi: (n, n) [-].
                ``u_deg``, ``jhat`` and ``phi`` are None when the controller did not step
                (the target was lost): their columns are NaN.
            track_score [-], track_err_px [px]: tracker diagnostics.
            feature_status: `FEATURE_STATUS_CODES` of the cycle [-].

        Raises:
            ValueError: a value of the wrong size.
        """
        m, n = self.m, self.n
        x, xd = _vec(x_px, m, "x_px"), _vec(xd_px, m, "xd_px")
        row = np.empty(self.width)
        self.fill(
            row,
            k=k,
            t_s=t_s,
            x_px=x.tolist(),
            xd_px=xd.tolist(),
            e_px=(x - xd).tolist(),
            theta_deg=_vec(theta_deg, N_JOINTS, "theta_deg").tolist(),
            tau_Nm=_vec(tau_Nm, N_JOINTS, "tau_Nm").tolist(),
            u_deg=_vec(u_deg, n, "u_deg").tolist(),
            jhat=_vec(jhat, m * n, "jhat").tolist(),
            jtrue=_vec(jtrue, m * n, "jtrue").tolist(),
            phi=_vec(phi, n * n, "phi").tolist(),
            track_score=track_score,
            track_err_px=track_err_px,
            feature_status=feature_status,
        )
        return row

    @property
    def width(self) -> int:
        """Number of columns C."""
        m, n = self.m, self.n
        return 2 + 3 * m + 2 * N_JOINTS + n + 2 * m * n + n * n + 3

    def fill(
        self,
        row: np.ndarray,
        *,
        k: int,
        t_s: float,
        x_px: Sequence[float],
        xd_px: Sequence[float],
        e_px: Sequence[float],
        theta_deg: Sequence[float],
        tau_Nm: Sequence[float],
        u_deg: Sequence[float] | None,
        jhat: Sequence[float] | None,
        jtrue: Sequence[float],
        phi: Sequence[float] | None,
        track_score: float,
        track_err_px: float,
        feature_status: int,
    ) -> None:
        """:meth:`encode` into ``row`` (a float64 array of :attr:`width`) from Python
        floats, unchecked: the per-cycle form (one numpy call).

        The run fixed the lengths at its start: x_px, xd_px, e_px m values; theta_deg,
        tau_Nm 7; u_deg n; jhat, jtrue m·n (row-major); phi n·n. None for ``u_deg``,
        ``jhat`` or ``phi`` leaves its columns NaN (the controller did not step).
        """
        values = self._blank.copy()
        s_x, s_xd, s_e, s_theta, s_tau, s_u, s_jhat, s_jtrue, s_phi = self._slices
        values[0] = k
        values[1] = t_s
        values[s_x] = x_px
        values[s_xd] = xd_px
        values[s_e] = e_px
        values[s_theta] = theta_deg
        values[s_tau] = tau_Nm
        if u_deg is not None:
            values[s_u] = u_deg
        if jhat is not None:
            values[s_jhat] = jhat
        values[s_jtrue] = jtrue
        if phi is not None:
            values[s_phi] = phi
        values[-3] = track_score
        values[-2] = track_err_px
        values[-1] = feature_status
        row[:] = values

    @functools.cached_property
    def _blank(self) -> list[float]:
        """A row of NaN."""
        return [math.nan] * self.width

    @functools.cached_property
    def _slices(self) -> tuple[slice, ...]:
        """Where x, xd, e (interleaved per feature), θ, τ (interleaved per joint), u, Ĵ, J
        and Φ stand in a row."""
        m, n = self.m, self.n
        b = 2 + 3 * m  # after the features
        c = b + 2 * N_JOINTS  # after the joints
        u, jhat, jtrue, phi = c, c + n, c + n + m * n, c + n + 2 * m * n
        return (
            slice(2, b, 3),
            slice(3, b, 3),
            slice(4, b, 3),
            slice(b, c, 2),
            slice(b + 1, c, 2),
            slice(u, jhat),
            slice(jhat, jtrue),
            slice(jtrue, phi),
            slice(phi, phi + n * n),
        )

    def table(self, rows: np.ndarray) -> SampleTable:
        """Rows of this layout, read by column name."""
        return SampleTable(self.columns, rows)


def _vec(value: np.ndarray | None, size: int, name: str) -> np.ndarray:
    if value is None:
        return np.full(size, np.nan)
    flat = np.asarray(value, dtype=np.float64).ravel()
    if flat.size != size:
        raise ValueError(f"{name}: expected {size} values, got {flat.size}")
    return flat


class SampleTable:
    """A run's rows, read by column name (the names of :func:`sample_columns`).

    Args:
        columns: column names, C of them.
        rows: samples, shape (N, C).
    """

    def __init__(self, columns: Sequence[str], rows: np.ndarray) -> None:
        self.columns = list(columns)
        arr = np.asarray(rows, dtype=np.float64)
        self.rows = (
            arr.reshape(-1, len(self.columns)) if arr.size else arr.reshape(0, len(self.columns))
        )
        self._index = {c: i for i, c in enumerate(self.columns)}

    @property
    def n(self) -> int:
        """Number of rows."""
        return int(self.rows.shape[0])

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name``, shape (N,). Raises KeyError naming an unknown column."""
        try:
            return self.rows[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no sample column {name!r}") from None

    def block(self, names: Sequence[str]) -> np.ndarray:
        """Columns ``names`` as an array of shape (N, len(names))."""
        return self.rows[:, [self._index[n] for n in names]].reshape(self.n, len(names))

    @property
    def m(self) -> int:
        """Number of features (``e_{i}_px`` columns)."""
        m = 0
        while f"e_{m + 1}_px" in self._index:
            m += 1
        return m

    @property
    def active_joints(self) -> tuple[int, ...]:
        """Active joints (those with a ``u_{j}_deg`` column), 1-based."""
        return tuple(j for j in range(1, N_JOINTS + 1) if f"u_{j}_deg" in self._index)

    def e_px(self) -> np.ndarray:
        """Image error e = x − xd, shape (N, m) [px]."""
        return self.block([f"e_{i}_px" for i in range(1, self.m + 1)])

    def u_deg(self, joint: int) -> np.ndarray:
        """Command of an active joint (1-based), shape (N,) [deg]."""
        return self[f"u_{joint}_deg"]

    def theta_deg(self, joint: int) -> np.ndarray:
        """Angle of a joint (1-based, any of the 7), shape (N,) [deg]."""
        return self[f"theta_{joint}_deg"]

    def tau_Nm(self, joint: int) -> np.ndarray:
        """Torque of a joint (1-based, any of the 7), shape (N,) [N·m]."""
        return self[f"tau_{joint}_Nm"]

    def jhat(self, feature: int, joint: int) -> np.ndarray:
        """Ĵ entry of a feature (1-based) and an active joint, shape (N,) [px/deg]."""
        return self[f"Jhat_{feature}_{joint}"]

    def jtrue(self, feature: int, joint: int) -> np.ndarray:
        """True Jacobian entry, shape (N,) [px/deg]."""
        return self[f"Jtrue_{feature}_{joint}"]

    def phi(self, a: int, b: int) -> np.ndarray:
        """Φ entry of active joints a, b, shape (N,) [-]."""
        return self[f"Phi_{a}_{b}"]
