"""The sample row: column names, encoding a cycle's values, reading columns back by name."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.sim.columns import RowLayout, column_unit, sample_columns
from server.sim.config import preset


@given(
    m=st.integers(1, 2),
    active=st.lists(st.integers(1, 7), min_size=2, max_size=7, unique=True).map(sorted),
    seed=st.integers(0, 2**32 - 1),
)
def test_an_encoded_row_reads_back_by_name(m: int, active: list[int], seed: int) -> None:
    layout = RowLayout(m, tuple(active))
    n = len(active)
    rng = np.random.default_rng(seed)
    x, xd = rng.normal(size=m) * 100, rng.normal(size=m) * 100
    theta, tau = rng.normal(size=7) * 50, rng.normal(size=7) * 30
    u, jhat, jtrue = rng.normal(size=n), rng.normal(size=(m, n)), rng.normal(size=(m, n))
    phi = rng.normal(size=(n, n))
    row = layout.encode(
        k=12, t_s=0.408, x_px=x, xd_px=xd, theta_deg=theta, tau_Nm=tau, u_deg=u,
        jhat=jhat, jtrue=jtrue, phi=phi, track_score=0.97, track_err_px=0.25,
    )  # fmt: skip
    assert row.shape == (len(layout.columns),)
    t = layout.table(np.vstack([row, row]))
    assert t.n == 2 and t.m == m and t.active_joints == tuple(active)
    assert (t["k"][0], t["t_s"][0], t["track_score"][0], t["track_err_px"][0]) == (
        12.0,
        0.408,
        0.97,
        0.25,
    )
    np.testing.assert_array_equal(t.e_px()[0], x - xd)
    for i in range(1, m + 1):
        assert (t[f"x_{i}_px"][0], t[f"xd_{i}_px"][0]) == (x[i - 1], xd[i - 1])
        for b, j in enumerate(active):
            assert t.jhat(i, j)[0] == jhat[i - 1, b] and t.jtrue(i, j)[0] == jtrue[i - 1, b]
    for j in range(1, 8):
        assert (t.theta_deg(j)[0], t.tau_Nm(j)[0]) == (theta[j - 1], tau[j - 1])
    for a, ja in enumerate(active):
        assert t.u_deg(ja)[0] == u[a]
        for b, jb in enumerate(active):
            assert t.phi(ja, jb)[0] == phi[a, b]


def test_a_cycle_without_a_controller_step_has_nan_commands() -> None:
    layout = RowLayout(1, (2, 6))
    row = layout.encode(
        k=0, t_s=0.0, x_px=np.array([1.0]), xd_px=np.array([0.0]), theta_deg=np.zeros(7),
        tau_Nm=np.zeros(7), u_deg=None, jhat=None, jtrue=np.zeros((1, 2)), phi=None,
        track_score=0.1, track_err_px=5.0,
    )  # fmt: skip
    t = layout.table(row[None, :])
    assert np.isnan(t.u_deg(2)).all() and np.isnan(t.jhat(1, 6)).all()
    assert np.isnan(t.phi(2, 6)).all() and t["e_1_px"][0] == 1.0


def test_wrong_sizes_and_unknown_columns_are_named() -> None:
    layout = RowLayout(1, (2, 6))
    with pytest.raises(ValueError, match="u_deg: expected 2 values, got 3"):
        layout.encode(
            k=0, t_s=0.0, x_px=np.zeros(1), xd_px=np.zeros(1), theta_deg=np.zeros(7),
            tau_Nm=np.zeros(7), u_deg=np.zeros(3), jhat=None, jtrue=np.zeros(2), phi=None,
            track_score=1.0, track_err_px=0.0,
        )  # fmt: skip
    with pytest.raises(KeyError, match="no sample column 'u_3_deg'"):
        layout.table(np.zeros((0, len(layout.columns)))).u_deg(3)


def test_the_layout_of_a_config_names_every_column_with_a_unit() -> None:
    cfg = preset("case3")
    cols = sample_columns(cfg)
    assert cols == RowLayout.of(cfg).columns
    assert cols[:5] == ["k", "t_s", "x_1_px", "xd_1_px", "e_1_px"]
    assert all(column_unit(c) for c in cols)
