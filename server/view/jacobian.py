"""Ĵ against the true J as one m × n table: readable from the paper's 1 × 2 up to 6 × 7.

Each cell holds Ĵ's entry over J's entry [px/deg] and is shaded by how far the two differ
(|Ĵ − J| against the largest |J| of the matrix, white = equal); rows are the features
(``v``, ``c0.u`` …), columns the active joints (``S1`` … ``W2``). Above the table: the
relative error ‖Ĵ − J‖ / ‖J‖ (Frobenius norms). The table is a markdown element holding
raw HTML (viser renders it; a feature name is HTML-escaped, although it is a validated one,
since a stored run's names come from the store), sent at most `PANEL_HZ` times a second
and only when its text changed.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import numpy as np
import viser

from server.sim.config import JOINT_NAMES

__all__ = [
    "PANEL_HZ",
    "JacobianPanel",
    "format_entry",
    "jacobian_table",
    "relative_error",
    "relative_errors",
]

PANEL_HZ = 2.0
"""Most updates of the table per second [Hz] (its numbers are read, not watched move)."""
SHADE_FULL = 0.5
"""|Ĵ − J| / max|J| at which a cell is fully shaded [-]."""
EMPTY = "_Ĵ against the true J: no run yet._"


def relative_error(jhat: np.ndarray, jtrue: np.ndarray) -> float:
    """‖Ĵ − J‖_F / ‖J‖_F [-]; NaN when either is not finite, J is zero or the shapes differ."""
    a, b = np.asarray(jhat, dtype=float), np.asarray(jtrue, dtype=float)
    if a.shape != b.shape or a.size == 0:
        return math.nan
    return float(relative_errors(a.reshape(1, -1), b.reshape(1, -1))[0])


def relative_errors(jhat: np.ndarray, jtrue: np.ndarray) -> np.ndarray:
    """`relative_error` of many cycles at once: Ĵ and J flattened, one cycle a row, shape
    (N, m·n) each; returns shape (N,) [-], NaN where a row is not finite or J is zero."""
    a, b = np.asarray(jhat, dtype=float), np.asarray(jtrue, dtype=float)
    finite = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    a, b = np.where(finite[:, None], a, 0.0), np.where(finite[:, None], b, 0.0)
    norm = np.sqrt(np.square(b).sum(axis=1))
    diff = np.sqrt(np.square(a - b).sum(axis=1))
    ok = finite & (norm > 0.0)
    return np.where(ok, diff / np.where(ok, norm, 1.0), np.nan)


def format_entry(value: float) -> str:
    """A Jacobian entry in at most 6 characters: ``-0.12``, ``12.3``, ``-123``, ``1e+04``."""
    if not math.isfinite(value):
        return "–"
    a = abs(value)
    if a < 9.995:
        text = f"{value:.2f}"
    elif a < 99.95:
        text = f"{value:.1f}"
    elif a < 9999.5:
        text = f"{value:.0f}"
    else:
        text = f"{value:.0e}"
    return "0.00" if text in ("-0.00", "0.00") else text


def _shade(diff: float) -> str:
    """Background of a cell: white (Ĵ = J) to orange-red (off by `SHADE_FULL` of max|J|)."""
    s = min(max(diff / SHADE_FULL, 0.0), 1.0) if math.isfinite(diff) else 1.0
    g, b = round(255 - 120 * s), round(255 - 200 * s)
    return f"#ff{g:02x}{b:02x}"


def _joint_label(j: int) -> str:
    return JOINT_NAMES[j - 1].upper()


def jacobian_table(
    features: Sequence[str],
    joints: Sequence[int],
    jhat: np.ndarray,
    jtrue: np.ndarray,
    *,
    t_s: float | None = None,
) -> str:
    """The panel's markdown: the relative error, then the m × n table of Ĵ over J.

    Args:
        features: the m feature names (rows).
        joints: the n active joints, 1-based (columns).
        jhat, jtrue: (m, n) [px/deg].
        t_s: simulated time of the values [s], shown beside the error.
    """
    a, b = np.asarray(jhat, dtype=float), np.asarray(jtrue, dtype=float)
    m, n = len(features), len(joints)
    if a.shape != (m, n) or b.shape != (m, n):
        return EMPTY
    rel = relative_error(a, b)
    scale = float(np.nanmax(np.abs(b))) if np.any(np.isfinite(b)) else 0.0
    scale = scale if scale > 0.0 else 1.0
    when = f" · t = {t_s:.1f} s" if t_s is not None else ""
    rel_text = f"{rel:.3f}" if math.isfinite(rel) else "–"
    head = (
        f"**Ĵ against the true J ({m} × {n}) [px/deg]** · "
        f"‖Ĵ−J‖/‖J‖ = **{rel_text}**{when}<br/>"
        "<sub>each cell: Ĵ over J (grey); shaded by |Ĵ−J| / max|J| (white: equal)</sub>"
    )
    cell = "padding:1px 3px;text-align:right;line-height:1.15;color:#111"
    rows = [
        '<table style="font-size:11px;font-variant-numeric:tabular-nums" data-panel="jacobian">',
        "<thead><tr><th></th>"
        + "".join(f'<th style="padding:1px 3px">{_joint_label(j)}</th>' for j in joints)
        + "</tr></thead><tbody>",
    ]
    for i, f in enumerate(features):
        cells = []
        for k in range(n):
            diff = abs(a[i, k] - b[i, k]) / scale
            cells.append(
                f'<td style="{cell};background:{_shade(diff)}">{format_entry(a[i, k])}'
                f'<br/><span style="color:#666">{format_entry(b[i, k])}</span></td>'
            )
        label = html.escape(str(f))
        rows.append(f'<tr><th style="padding:1px 3px">{label}</th>{"".join(cells)}</tr>')
    rows.append("</tbody></table>")
    return head + "\n\n" + "".join(rows)


class JacobianPanel:
    """The table in a GUI container (a markdown element), refreshed at most `PANEL_HZ`.

    Args:
        gui: the GUI API (the server's, or one browser's ``client.gui``).
        order: GUI order of the element (None: where it is created).
        hz: most refreshes per second [Hz].
    """

    def __init__(self, gui: viser.GuiApi, *, order: float | None = None, hz: float = PANEL_HZ):
        self.handle = gui.add_markdown(EMPTY, order=order)
        self.hz = hz
        self._next = 0.0
        self.sent = 0
        """Texts sent so far."""
        self.text = EMPTY
        """What the panel shows now."""

    def show(
        self,
        features: Sequence[str],
        joints: Sequence[int],
        jhat: np.ndarray,
        jtrue: np.ndarray,
        *,
        t_s: float | None = None,
        now: float | None = None,
    ) -> bool:
        """Show these matrices (when ``now`` [s] is given, at most `hz` times a second).

        Returns:
            True when a new text was sent.
        """
        if now is not None:
            if now < self._next:
                return False
            self._next = now + 1.0 / self.hz
        return self._set(jacobian_table(features, joints, jhat, jtrue, t_s=t_s))

    def clear(self) -> None:
        """Back to "no run"."""
        self._next = 0.0
        self._set(EMPTY)

    def _set(self, text: str) -> bool:
        if text == self.text:
            return False
        self.text = text
        self.handle.content = text
        self.sent += 1
        return True

    def remove(self) -> None:
        """Remove the element."""
        self.handle.remove()
