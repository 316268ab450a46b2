"""Tests of the run figures (server.figures) and their routes (server.api.routes.figures)."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.text import Text

from server.api.routes.figures import router
from server.figure_rows import MAX_FIGURE_ROWS
from server.figures import (
    _DRAW,
    FIGURE_KINDS,
    MIN_JOINT_SPAN_DEG,
    POINTS_PER_COLUMN,
    FigureError,
    RunSeries,
    _envelope,
    compare_figure,
    figure,
    figure_size_px,
    render,
    run_figure,
    run_label,
    shown_tick_labels,
)
from server.sim.config import RunConfig, preset
from server.sim.run import ServoRun
from server.sim.types import RunResult
from server.store import RunStore

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(name: str) -> tuple[RunConfig, RunResult]:
    config = preset(name, {"feature_source": "projection", "duration_s": 2})
    return config, ServoRun(config, image_every=0).execute()


@pytest.fixture(scope="module")
def case2() -> tuple[RunConfig, RunResult]:
    """A real 2 s case2 run (projection source): config and result."""
    return _run("case2")


@pytest.fixture(scope="module")
def case3() -> tuple[RunConfig, RunResult]:
    """A real 2 s case3 run (projection source): config and result."""
    return _run("case3")


def _pixels(png: bytes) -> np.ndarray:
    """Decode PNG bytes to an (H, W, channels) float array in [0, 1]."""
    assert png.startswith(PNG_MAGIC)
    return np.asarray(imread(io.BytesIO(png), format="png"))


def _assert_drawn(png: bytes, width_px: int, height_px: int) -> None:
    """The PNG has the requested size and is not blank (many distinct colours, ink)."""
    img = _pixels(png)
    assert img.shape[:2] == (height_px, width_px)
    rgb = img[..., :3].reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 20
    dark = np.mean(rgb.mean(axis=1) < 0.5)  # text, axes and lines
    assert 0.002 < dark < 0.5


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_run_figure_renders_stored_run(kind: str, case2: tuple[RunConfig, RunResult]) -> None:
    config, result = case2
    stored_config = config.model_dump(mode="json")  # as RunStore keeps it
    png = run_figure(kind, result.columns, result.rows, stored_config, width_px=800, height_px=400)
    _assert_drawn(png, 800, 400)


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_compare_figure_overlays_runs(
    kind: str, case2: tuple[RunConfig, RunResult], case3: tuple[RunConfig, RunResult]
) -> None:
    runs = [
        RunSeries(result.columns, result.rows, config, label=label)
        for label, (config, result) in (("case2", case2), ("case3", case3))
    ]
    png = compare_figure(kind, runs, width_px=960, height_px=540)
    _assert_drawn(png, 960, 540)


def test_run_without_samples_still_draws(case2: tuple[RunConfig, RunResult]) -> None:
    config, result = case2
    empty = np.empty((0, len(result.columns)))
    for kind in FIGURE_KINDS:
        png = run_figure(kind, result.columns, empty, config)
        _assert_drawn(png, *figure_size_px(kind, 1, 2))
    _assert_drawn(run_figure("error", [], np.empty((0, 0)), config), *figure_size_px("error", 1, 2))


def test_range_is_shaded_on_the_ranged_joint(case2: tuple[RunConfig, RunResult]) -> None:
    """The W1 range (47–53°) is drawn as a green band: green pixels appear."""
    config, result = case2
    img = _pixels(run_figure("joints", result.columns, result.rows, config))[..., :3]
    greenish = (img[..., 1] > img[..., 0] + 0.05) & (img[..., 1] > img[..., 2] + 0.05)
    assert greenish.mean() > 0.02


def test_joint_axes_have_a_minimum_span(case2: tuple[RunConfig, RunResult]) -> None:
    """A joint that stays at 30° ± µ-degree noise is drawn flat in ≥ 2°, not autoscaled."""
    config, result = case2
    columns = list(result.columns)
    rows = np.array(result.rows, dtype=np.float64)
    s2 = columns.index("theta_2_deg")
    rng = np.random.default_rng(0)
    rows[:, s2] = 30.0 - 1.5e-5 * rng.random(rows.shape[0])  # 29.999985 … 30.000000
    fig = Figure()
    _DRAW["joints"](fig, [RunSeries(columns, rows, config)])
    axes = {ax.get_ylabel().split(" ")[0]: ax for ax in fig.axes}
    lo, hi = axes["S2"].get_ylim()
    assert hi - lo >= MIN_JOINT_SPAN_DEG - 1e-9
    assert lo < 29.999985 and hi > 30.0  # still around the data
    w_lo, w_hi = axes["W1"].get_ylim()  # a moving joint with its 47–53° range keeps autoscale
    assert w_lo <= 47.0 and w_hi >= 53.0 and w_hi - w_lo < 30.0


def test_bad_arguments_raise(case2: tuple[RunConfig, RunResult]) -> None:
    config, result = case2
    one = RunSeries(result.columns, result.rows, config)
    with pytest.raises(FigureError, match="unknown figure kind 'torque'"):
        render("torque", [one])
    with pytest.raises(FigureError, match="at least 2 runs"):
        compare_figure("error", [one])
    with pytest.raises(FigureError, match="need 1"):
        render("error", [one] * 9)


@pytest.fixture()
def client(
    tmp_path: Path, case2: tuple[RunConfig, RunResult], case3: tuple[RunConfig, RunResult]
) -> Iterator[tuple[TestClient, list[str]]]:
    """A bare app with only the figures router and a store holding the two runs."""
    store = RunStore(tmp_path / "runs.sqlite3")
    ids = []
    for name, (config, result) in (("case2", case2), ("case3", case3)):
        run_id = store.create_run(config.model_dump(mode="json"), preset=name, status="running")
        store.set_columns(run_id, result.columns)
        store.append_samples(run_id, 0, result.rows)
        store.finish_run(run_id, "finished", summary=result.summary)
        ids.append(run_id)
    app = FastAPI()
    app.state.store = store
    app.include_router(router)
    with TestClient(app) as c:
        yield c, ids
    store.close()


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_route_run_figure(client: tuple[TestClient, list[str]], kind: str) -> None:
    c, ids = client
    r = c.get(f"/api/runs/{ids[0]}/figures/{kind}.png", params={"width_px": 640, "height_px": 360})
    assert r.status_code == 200
    assert r.headers["content-type"] == "image/png"
    _assert_drawn(r.content, 640, 360)


def test_route_compare(client: tuple[TestClient, list[str]]) -> None:
    c, ids = client
    r = c.get("/api/compare.png", params={"ids": ",".join(ids), "kind": "joints"})
    assert r.status_code == 200
    _assert_drawn(r.content, *figure_size_px("joints", 1, 2, n_runs=2))
    r = c.get("/api/compare.png", params={"ids": ",".join(ids), "kind": "effort"})
    assert r.status_code == 200
    _assert_drawn(r.content, *figure_size_px("effort", 1, 2, n_runs=2))


def test_route_errors(client: tuple[TestClient, list[str]]) -> None:
    c, ids = client
    unknown = "0" * 32
    assert c.get(f"/api/runs/{unknown}/figures/joints.png").status_code == 404
    assert c.get("/api/runs/nope/figures/joints.png").status_code == 422  # not an id
    r = c.get(f"/api/runs/{ids[0]}/figures/torque.png")
    assert r.status_code == 422
    assert "kind" in r.text
    assert c.get("/api/compare.png", params={"ids": f"{ids[0]},{unknown}"}).status_code == 404
    r = c.get("/api/compare.png", params={"ids": ids[0]})
    assert r.status_code == 422
    assert "ids" in r.text
    many = ",".join(ids + [f"x{i}" for i in range(7)])
    assert c.get("/api/compare.png", params={"ids": many}).status_code == 422
    bad_kind = c.get("/api/compare.png", params={"ids": ",".join(ids), "kind": "torque"})
    assert bad_kind.status_code == 422


def test_a_run_deleted_while_its_figure_is_stored_leaves_it_out_of_the_cache(
    client: tuple[TestClient, list[str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the delete (hide, purge, drop the run's figures) ends between the figure's last look
    # at the run and its entry in the cache: the figure must not be served afterwards
    c, ids = client
    assert c.get(f"/api/runs/{ids[0]}/figures/joints.png").status_code == 200
    service = c.app.state.figures  # type: ignore[attr-defined]
    store = c.app.state.store  # type: ignore[attr-defined]
    put = service.cache.put

    def deleted_first(key: Any, png: bytes, run_ids: frozenset[str]) -> None:
        if ids[1] in run_ids:
            assert store.delete_run(ids[1])  # its forget hook finds nothing to drop yet
        put(key, png, run_ids)

    monkeypatch.setattr(service.cache, "put", deleted_first)
    url = f"/api/runs/{ids[1]}/figures/joints.png"
    assert c.get(url).status_code == 200  # drawn while the run still existed
    assert c.get(url).status_code == 404  # deleted: not served from the cache
    assert c.get(f"/api/runs/{ids[0]}/figures/joints.png").status_code == 200


def _long_rows(result: RunResult, n: int) -> tuple[list[str], np.ndarray]:
    """``n`` synthetic rows: the run's rows over and over, k and t = 34 ms · k continuous."""
    columns = list(result.columns)
    base = np.asarray(result.rows, dtype=np.float64)
    rows = np.resize(base, (n, base.shape[1]))
    rows[:, columns.index("k")] = np.arange(n)
    rows[:, columns.index("t_s")] = 0.034 * np.arange(n)
    return columns, rows


TAU_SPIKE_K, E_SPIKE_K = 12_345, 31_007
"""Cycles of the one-cycle peaks of the long run: 5 and 3 cycles from a multiple of the
stride (10) that every-n-th-row loading used."""


@pytest.fixture()
def long_run(
    client: tuple[TestClient, list[str]], case2: tuple[RunConfig, RunResult]
) -> tuple[str, list[str], np.ndarray]:
    """A stored, ended 40,000-cycle 1 × 2 run with a torque peak of W1 at one cycle and an
    error peak at another: (id, columns, rows)."""
    c, _ = client
    store: RunStore = c.app.state.store  # type: ignore[attr-defined]
    config, result = case2
    columns, rows = _long_rows(result, 40_000)
    rows[TAU_SPIKE_K, columns.index("tau_6_Nm")] = 412.5
    rows[E_SPIKE_K, columns.index("e_1_px")] = -97.25
    run_id = store.create_run(config.model_dump(mode="json"), preset="case2", status="running")
    store.set_columns(run_id, columns)
    store.append_samples(run_id, 0, rows)
    store.finish_run(run_id, "finished", summary=result.summary)
    return run_id, columns, rows


def _drawn_ys(ax: Any) -> np.ndarray:
    lines = [
        ln for ln in ax.get_lines() if not str(ln.get_gid() or "").startswith(("range", "tick"))
    ]
    return np.concatenate([np.asarray(ln.get_ydata(), dtype=float) for ln in lines])


def test_a_long_runs_one_cycle_peaks_reach_its_figures(
    client: tuple[TestClient, list[str]],
    long_run: tuple[str, list[str], np.ndarray],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A 40,000-cycle run is streamed in batches into MAX_FIGURE_ROWS rows that keep its
    one-cycle torque and error peaks (every 10th row would have dropped both)."""
    import server.api.routes.figures as figures_route

    c, _ = client
    store: RunStore = c.app.state.store  # type: ignore[attr-defined]
    run_id, columns, rows = long_run
    assert TAU_SPIKE_K % 10 and E_SPIKE_K % 10
    batches: list[int] = []
    iterate = store.iter_sample_batches

    def spy(run: str, batch: int = 2000) -> Any:
        for part in iterate(run, batch):
            batches.append(part.shape[0])
            yield part

    def whole(*args: object, **kwargs: object) -> None:
        raise AssertionError("a long run's rows were loaded at once")

    monkeypatch.setattr(store, "iter_sample_batches", spy)
    monkeypatch.setattr(store, "samples", whole)
    series = figures_route._series(store, run_id)  # what the figure processes receive
    assert sum(batches) == rows.shape[0] and max(batches) <= 2000
    assert series.rows.shape == (MAX_FIGURE_ROWS, len(columns)) and series.totals is not None
    tau = series.column("tau_6_Nm")
    e = series.column("e_1_px")
    assert tau is not None and e is not None
    assert tau.max() == 412.5 and e.min() == -97.25
    rms, peak = series.torque_Nm()[6] or (0.0, 0.0)
    assert peak == 412.5
    w1 = rows[:, columns.index("tau_6_Nm")]
    assert rms == pytest.approx(np.sqrt(np.mean(w1**2)), rel=1e-12)  # over every cycle

    effort = figure("effort", [series])
    torque_ax = next(ax for ax in effort.axes if ax.get_title() == "servo torque per joint")
    assert 412.5 in _drawn_ys(torque_ax)
    motion_ax = next(ax for ax in effort.axes if ax.get_title() == "cumulative motion per joint")
    u = rows[:, columns.index("u_6_deg")]
    assert _drawn_ys(motion_ax).max() == pytest.approx(np.nansum(np.abs(u)), rel=1e-9)
    error = figure("error", [series])
    e_ax = next(ax for ax in error.axes if ax.get_ylabel().startswith("e "))
    assert -97.25 in _drawn_ys(e_ax) and e_ax.get_ylim()[0] < -97.25

    r = c.get(f"/api/runs/{run_id}/figures/effort.png")  # the route draws the same series
    assert r.status_code == 200
    _assert_drawn(r.content, *figure_size_px("effort", 1, 2))


def test_a_running_long_runs_motion_shares_sum_every_cycle(
    client: tuple[TestClient, list[str]], case2: tuple[RunConfig, RunResult]
) -> None:
    """Without a summary (the run goes on) the effort figure's shares come from the rows:
    a reduced run's are its exact totals, not its extremes' sums."""
    import server.api.routes.figures as figures_route

    c, _ = client
    store: RunStore = c.app.state.store  # type: ignore[attr-defined]
    config, result = case2
    columns, rows = _long_rows(result, 9_000)
    rows[::7, columns.index("u_2_deg")] *= 5.0  # spread the extremes unlike the sums
    run_id = store.create_run(config.model_dump(mode="json"), preset="case2", status="running")
    store.set_columns(run_id, columns)
    store.append_samples(run_id, 0, rows)
    series = figures_route._series(store, run_id)
    assert series.summary is None and series.rows.shape[0] == MAX_FIGURE_ROWS
    moves = {j: np.nansum(np.abs(rows[:, columns.index(f"u_{j}_deg")])) for j in (2, 6)}
    total = sum(moves.values())
    shares = series.motion_share()
    assert shares == {j: pytest.approx(v / total, rel=1e-12) for j, v in moves.items()}


def test_a_short_runs_figure_is_drawn_from_its_rows_as_stored(
    client: tuple[TestClient, list[str]], case2: tuple[RunConfig, RunResult]
) -> None:
    """A run of at most MAX_FIGURE_ROWS rows passes through: the route's PNG is the very
    figure of the stored rows (the same bytes), for every kind."""
    import server.api.routes.figures as figures_route

    c, ids = client
    store: RunStore = c.app.state.store  # type: ignore[attr-defined]
    config, result = case2
    series = figures_route._series(store, ids[0])
    assert series.totals is None
    assert series.rows.tobytes() == np.asarray(result.rows, dtype=np.float64).tobytes()
    for kind in FIGURE_KINDS:
        png = c.get(f"/api/runs/{ids[0]}/figures/{kind}.png").content
        expected = RunSeries(
            list(result.columns),
            np.asarray(result.rows, dtype=np.float64),
            config.model_dump(mode="json"),
            label=series.label,
            summary=series.summary,
        )
        drawn = figures_route._draw(kind, figures_route.RUN_TITLES[kind], None, None, [expected])
        assert png == drawn, kind


def test_a_long_runs_figure_is_cached_once_it_has_ended(
    client: tuple[TestClient, list[str]], long_run: tuple[str, list[str], np.ndarray]
) -> None:
    """The reduction is the same on every read: the cached PNG of an ended long run is the
    one drawn again, and the key still tells sizes apart."""
    c, _ = client
    run_id, _, _ = long_run
    url = f"/api/runs/{run_id}/figures/joints.png"
    first = c.get(url, params={"width_px": 640, "height_px": 360}).content
    service = c.app.state.figures  # type: ignore[attr-defined]
    hits = service.cache.hits
    assert c.get(url, params={"width_px": 640, "height_px": 360}).content == first
    assert service.cache.hits == hits + 1
    service.cache.drop_run(run_id)
    assert c.get(url, params={"width_px": 640, "height_px": 360}).content == first  # redrawn
    other = c.get(url, params={"width_px": 800, "height_px": 360})
    _assert_drawn(other.content, 800, 360)


class _CountingStore(RunStore):
    """A real store that lists each read of a run's samples (by run id)."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.sample_reads: list[str] = []

    def iter_sample_batches(self, run_id: str, batch: int = 2000) -> Iterator[np.ndarray]:
        self.sample_reads.append(run_id)
        return super().iter_sample_batches(run_id, batch)


@pytest.fixture()
def counted(tmp_path: Path) -> Iterator[tuple[TestClient, _CountingStore]]:
    """A bare app with only the figures router over a store that counts its sample reads."""
    store = _CountingStore(tmp_path / "runs.sqlite3")
    app = FastAPI()
    app.state.store = store
    app.include_router(router)
    with TestClient(app) as c:
        yield c, store
    store.close()


def _store_long(
    store: RunStore, case2: tuple[RunConfig, RunResult], n: int, *, ended: bool = True
) -> tuple[str, list[str], np.ndarray]:
    config, result = case2
    columns, rows = _long_rows(result, n)
    run_id = store.create_run(config.model_dump(mode="json"), preset="case2", status="running")
    store.set_columns(run_id, columns)
    store.append_samples(run_id, 0, rows)
    if ended:
        store.finish_run(run_id, "finished", summary=result.summary)
    return run_id, columns, rows


def test_a_run_pages_figures_read_the_ended_run_once(
    counted: tuple[TestClient, _CountingStore], case2: tuple[RunConfig, RunResult]
) -> None:
    """The four figures of an ended long run read its samples from the store once; each is
    the figure of a fresh read (the same PNG), and a delete drops the kept rows."""
    import server.api.routes.figures as figures_route

    c, store = counted
    run_id, _, _ = _store_long(store, case2, 9_000)
    pngs = {}
    for kind in FIGURE_KINDS:
        r = c.get(f"/api/runs/{run_id}/figures/{kind}.png")
        assert r.status_code == 200
        pngs[kind] = r.content
    assert store.sample_reads == [run_id]
    service = c.app.state.figures  # type: ignore[attr-defined]
    assert run_id in service.rows
    fresh = figures_route._series(store, run_id)  # read again, not kept
    assert store.sample_reads == [run_id, run_id]
    for kind in FIGURE_KINDS:
        drawn = figures_route._draw(kind, figures_route.RUN_TITLES[kind], None, None, [fresh])
        assert pngs[kind] == drawn, kind
    assert c.get(f"/api/runs/{run_id}/figures/joints.png?width_px=640").status_code == 200
    assert len(store.sample_reads) == 2  # another size: drawn again from the kept rows
    assert store.delete_run(run_id)
    assert run_id not in service.rows
    assert c.get(f"/api/runs/{run_id}/figures/error.png").status_code == 404


def test_a_running_runs_figures_read_it_every_time_until_it_ends(
    counted: tuple[TestClient, _CountingStore], case2: tuple[RunConfig, RunResult]
) -> None:
    """A run that goes on is read for each figure (its rows grow) and its rows are not
    kept; once it has ended they are read once more and kept."""
    import server.api.routes.figures as figures_route

    c, store = counted
    run_id, columns, rows = _store_long(store, case2, 6_000, ended=False)
    assert c.get(f"/api/runs/{run_id}/figures/joints.png").status_code == 200
    service = c.app.state.figures  # type: ignore[attr-defined]
    more = rows[:3_000].copy()
    more[:, columns.index("k")] += 6_000
    more[:, columns.index("t_s")] += 0.034 * 6_000
    store.append_samples(run_id, 6_000, more)
    assert c.get(f"/api/runs/{run_id}/figures/error.png").status_code == 200
    assert store.sample_reads == [run_id, run_id] and run_id not in service.rows
    series = figures_route._series(store, run_id, service.rows)
    t = series.column("t_s")
    assert t is not None and t.max() == pytest.approx(0.034 * 8_999)  # the grown run
    assert run_id not in service.rows
    _, result = case2
    store.finish_run(run_id, "finished", summary=result.summary)
    for kind in ("effort", "jacobian"):
        assert c.get(f"/api/runs/{run_id}/figures/{kind}.png").status_code == 200
    assert store.sample_reads == [run_id] * 4 and run_id in service.rows


def test_a_running_runs_figures_asked_for_n_rows_end_at_the_same_cycle(
    counted: tuple[TestClient, _CountingStore], case2: tuple[RunConfig, RunResult]
) -> None:
    """With ``n`` every figure of a running run draws its first n rows, even once the run
    has grown between two of them (the dashboard's one caption time holds for all four);
    an ended run's figure of part of it is drawn without the whole run's summary."""
    import server.api.routes.figures as figures_route

    c, store = counted
    run_id, columns, rows = _store_long(store, case2, 6_000, ended=False)
    first = c.get(f"/api/runs/{run_id}/figures/joints.png", params={"n": 5_000})
    assert first.status_code == 200
    more = rows[:3_000].copy()
    more[:, columns.index("k")] += 6_000
    more[:, columns.index("t_s")] += 0.034 * 6_000
    store.append_samples(run_id, 6_000, more)
    part = figures_route._series(store, run_id, None, 5_000)
    t = part.column("t_s")
    assert t is not None and t.max() == pytest.approx(0.034 * 4_999)
    for kind in FIGURE_KINDS:
        r = c.get(f"/api/runs/{run_id}/figures/{kind}.png", params={"n": 5_000})
        assert r.status_code == 200
        drawn = figures_route._draw(kind, figures_route.RUN_TITLES[kind], None, None, [part])
        assert r.content == drawn, kind
    whole = c.get(f"/api/runs/{run_id}/figures/joints.png")
    assert whole.content != first.content  # without n: every stored row (9000)
    _, result = case2
    store.finish_run(run_id, "finished", summary=result.summary)
    ended = figures_route._series(store, run_id, None, 5_000)
    assert ended.summary is None and len(ended.rows) == len(part.rows)
    assert figures_route._series(store, run_id, None, 10**9).summary is not None
    assert c.get(f"/api/runs/{run_id}/figures/joints.png", params={"n": -1}).status_code == 422


@pytest.fixture(scope="module")
def pose() -> tuple[RunConfig, RunResult]:
    """A short arm7_pose run (6 features × 7 joints, projection source)."""
    config = preset("arm7_pose", {"feature_source": "projection", "duration_s": 1.5})
    return config, ServoRun(config, image_every=0).execute()


def _assert_units(fig: Figure) -> None:
    """Every axis that shows numbers names its unit ([…]); a bar chart's x axis its joints."""
    for ax in fig.axes:
        assert "[" in ax.get_ylabel(), f"y axis without a unit: {ax.get_ylabel()!r}"
        assert shown_tick_labels(ax, "y"), f"y axis without numbers: {ax.get_ylabel()!r}"
        shown = bool(shown_tick_labels(ax, "x"))
        label = ax.get_xlabel()
        if label == "active joint":
            continue
        if shown or label:
            assert "[" in label, f"x axis without a unit: {label!r} ({ax.get_title()!r})"


def test_a_comparison_names_each_feature_row_by_every_runs_feature(
    case2: tuple[RunConfig, RunResult], pose: tuple[RunConfig, RunResult]
) -> None:
    # case2 tracks v; arm7_pose c0.u … c2.v: row 1 holds case2's v and pose's c0.u, the
    # others pose's alone, named as pose names them (not 'v' for both, nor 'f2' …)
    runs = [RunSeries(result.columns, result.rows, config) for config, result in (case2, pose)]
    features = pose[0].features
    rows = [f"v | {features[0]}", *features[1:]]
    error_axes = figure("error", runs).axes
    assert [ax.get_ylabel() for ax in error_axes[::2]] == [f"{f} [px]" for f in rows]
    titles = [ax.get_title() for ax in figure("jacobian", runs).axes]
    assert titles[::7] == [f"∂{f}/∂θ S1" for f in rows]


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_every_axis_has_its_unit(
    kind: str, case2: tuple[RunConfig, RunResult], pose: tuple[RunConfig, RunResult]
) -> None:
    for config, result in (case2, pose):
        fig = figure(kind, [RunSeries(result.columns, result.rows, config)])
        fig.canvas.draw()  # tick labels exist once drawn
        _assert_units(fig)


def test_figures_grow_with_features_and_joints() -> None:
    for kind in FIGURE_KINDS:
        small, big = figure_size_px(kind, 1, 2), figure_size_px(kind, 6, 7)
        assert big[0] >= small[0] and big[1] >= small[1], kind
        assert big != small or kind == "effort", kind
    w, h = figure_size_px("jacobian", 6, 7)
    assert w / 7 >= 180 and h / 6 >= 150  # each of the 42 panels gets room enough to read


@pytest.mark.parametrize("run", ["case2", "pose"])
def test_an_effort_figures_bars_take_each_joints_line_colour(
    run: str, request: pytest.FixtureRequest
) -> None:
    """One colour, one joint: a run's share bar, RMS and peak torque bars of a joint are
    the colour of its lines over time (RMS and peak told apart by fill and hatch, and the
    legend's keys are no joint's colour), for 1 × 2 and 6 × 7 runs alike."""
    config, result = request.getfixturevalue(run)
    series = [RunSeries(result.columns, result.rows, config, summary=result.summary.model_dump())]
    axes = {ax.get_title(): ax for ax in figure("effort", series).axes}
    names = [t.get_text() for t in axes["motion share per joint"].get_xticklabels()]
    assert len(names) == (2 if run == "case2" else 7)
    for title in ("cumulative motion per joint", "servo torque per joint"):
        drawn = [line for line in axes[title].get_lines() if line.get_label() in names]
        lines = {str(line.get_label()): to_hex(line.get_color()) for line in drawn}
        assert list(lines) == names
    share = axes["motion share per joint"].patches
    torque = axes["torque per joint (gravity load included)"].patches
    assert len(share) == len(names) and len(torque) == 2 * len(names)
    rms, peak = torque[: len(names)], torque[len(names) :]
    for i, name in enumerate(names):
        colour = lines[name]
        assert to_hex(share[i].get_facecolor()) == colour, name
        assert to_hex(rms[i].get_facecolor()) == colour and not rms[i].get_hatch(), name
        assert to_hex(peak[i].get_facecolor()) == colour and peak[i].get_hatch(), name
        assert to_hex(peak[i].get_edgecolor()) == colour, name
        assert peak[i].get_facecolor()[3] < rms[i].get_facecolor()[3] == 1.0, name
    assert len(set(lines.values())) == len(names)  # no two joints share a colour
    legend = axes["torque per joint (gravity load included)"].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["RMS τ", "peak |τ|"]
    keys = [to_hex(h.get_facecolor()) for h in legend.legend_handles]
    assert not set(keys) & set(lines.values())


def test_a_six_by_seven_run_has_a_panel_for_every_joint_feature_and_entry(
    pose: tuple[RunConfig, RunResult],
) -> None:
    config, result = pose
    series = [RunSeries(result.columns, result.rows, config, summary=result.summary.model_dump())]
    features, joints = config.features, ["S1", "S2", "S3", "E1", "E2", "W1", "W2"]
    jac = figure("jacobian", series)
    titles = [ax.get_title() for ax in jac.axes]
    assert len(titles) == 42
    assert titles == [f"∂{f}/∂θ {j}" for f in features for j in joints]
    joint_axes = figure("joints", series).axes
    assert [ax.get_ylabel().split(" ")[0] for ax in joint_axes] == joints
    error_axes = figure("error", series).axes
    assert len(error_axes) == 12
    assert [ax.get_ylabel() for ax in error_axes[::2]] == [f"{f} [px]" for f in features]
    effort = figure("effort", series).axes
    assert [t.get_text() for t in effort[0].get_xticklabels()] == joints
    png = run_figure("jacobian", result.columns, result.rows, config)
    _assert_drawn(png, *figure_size_px("jacobian", 6, 7))


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_the_kept_text_layouts_draw_what_agg_draws(
    kind: str, pose: tuple[RunConfig, RunResult], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A figure drawn with the strings laid out and measured once per process is the very
    PNG Agg draws laying each out again, from a cold and a warm cache alike."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    import server.figures as figures_module

    config, result = pose
    series = [RunSeries(result.columns, result.rows, config, summary=result.summary.model_dump())]
    figures_module._glyphs.cache_clear()
    figures_module._metrics.cache_clear()
    cold = render(kind, series)
    warm = render(kind, series)
    assert figures_module._glyphs.cache_info().hits > 0
    monkeypatch.setattr(figures_module, "_Canvas", FigureCanvasAgg)
    assert render(kind, series) == cold == warm


def test_a_render_leaves_the_garbage_collector_as_it_found_it(
    case2: tuple[RunConfig, RunResult],
) -> None:
    import gc

    config, result = case2
    series = [RunSeries(result.columns, result.rows, config)]
    assert gc.isenabled()
    render("error", series, width_px=640, height_px=400)
    assert gc.isenabled()
    gc.disable()
    try:
        render("error", series, width_px=640, height_px=400)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_a_far_limit_is_named_not_drawn(pose: tuple[RunConfig, RunResult]) -> None:
    """arm7's ranges are the PA10's less 5°: a joint that moves 1° is not squashed flat
    by a limit 100° away; the panel names the limit and how far it is."""
    config, result = pose
    axes = figure("joints", [RunSeries(result.columns, result.rows, config)]).axes
    s1 = axes[0]
    lo, hi = s1.get_ylim()
    assert hi - lo < 50.0
    notes = s1.get_title(loc="left")
    assert notes.startswith("Φ2 range -172–172° (shaded)")
    assert "lower limit -172°" in notes and "upper limit 172°" in notes


def test_effort_takes_the_shares_from_the_summary(case2: tuple[RunConfig, RunResult]) -> None:
    config, result = case2
    summary = result.summary.model_dump()
    from_rows = RunSeries(result.columns, result.rows, config).motion_share()
    stored = RunSeries(result.columns, result.rows, config, summary=summary).motion_share()
    assert stored == {2: summary["motion_share"]["s2"], 6: summary["motion_share"]["w1"]}
    assert from_rows[6] == pytest.approx(stored[6], abs=1e-9)
    summary["motion_share"] = {"s2": 0.25, "w1": 0.75}
    fake = RunSeries(result.columns, result.rows, config, summary=summary)
    assert fake.motion_share() == {2: 0.25, 6: 0.75}


def test_a_long_series_is_drawn_with_every_peak() -> None:
    """A run longer than its panel is wide is drawn per pixel column as its first, lowest,
    highest and last sample: the one-sample spikes a stride would skip are all drawn."""
    n, columns = 20_000, 300
    t = np.linspace(0.0, 60.0, n)
    y = np.sin(t)
    spikes = [123, 4_567, 9_999, 15_001, 19_998]
    y[spikes] = [7.0, -9.0, 8.0, -6.5, 9.5]
    y[12_000:12_010] = np.nan  # a gap in the record stays a gap
    t_drawn, y_drawn = _envelope(t, y, columns)
    assert len(y_drawn) <= POINTS_PER_COLUMN * columns + 1
    assert set(y[spikes]) <= set(y_drawn[np.isfinite(y_drawn)])
    assert np.nanmax(y_drawn) == np.nanmax(y) and np.nanmin(y_drawn) == np.nanmin(y)
    assert np.isnan(y_drawn).any()
    assert t_drawn[0] == t[0] and t_drawn[-1] == t[-1] and np.all(np.diff(t_drawn) > 0)
    _, short = _envelope(t[:900], y[:900], columns)  # ≤ 4 samples a column: as it is
    assert len(short) == 900


def test_a_figure_of_a_long_run_keeps_its_peaks(case2: tuple[RunConfig, RunResult]) -> None:
    config, result = case2
    columns = list(result.columns)
    rows = np.repeat(np.asarray(result.rows, dtype=np.float64), 150, axis=0)  # ~9,000 rows
    rows[:, columns.index("t_s")] = np.linspace(0.0, 120.0, rows.shape[0])
    w1 = columns.index("theta_6_deg")
    rows[1_001, w1] = 58.25  # one sample out of its range: the joints figure must show it
    fig = figure("joints", [RunSeries(columns, rows, config)], width_px=640, height_px=360)
    w1_ax = next(ax for ax in fig.axes if ax.get_ylabel().startswith("W1"))
    drawn = [
        ln
        for ln in w1_ax.get_lines()
        if ln.get_gid() not in ("range", "tick-marks-x", "tick-marks-y")
    ]
    ys = np.concatenate([np.asarray(ln.get_ydata(), dtype=float) for ln in drawn])
    assert 58.25 in ys and len(ys) < rows.shape[0] / 2
    assert w1_ax.get_ylim()[1] > 58.25


def _text_boxes(fig: Figure) -> list[tuple[str, Any]]:
    """(text, window extent) of every visible, non-empty text of a drawn figure (its light
    tick labels once: they are texts of their axes)."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    texts = list(fig.texts) + [t for legend in fig.legends for t in legend.get_texts()]
    for ax in fig.axes:
        texts += [a for a in ax.get_children() if isinstance(a, Text) and not a.get_gid()]
        texts += [ax.xaxis.label, ax.yaxis.label, ax.xaxis.offsetText, ax.yaxis.offsetText]
        texts += shown_tick_labels(ax, "x") + shown_tick_labels(ax, "y")
        legend = ax.get_legend()
        texts += list(legend.get_texts()) if legend is not None else []
    return [
        (t.get_text(), t.get_window_extent(renderer))
        for t in texts
        if t.get_visible() and t.get_text()
    ]


@pytest.mark.parametrize("kind", FIGURE_KINDS)
def test_no_text_is_clipped_or_overlaps_another(
    kind: str, case2: tuple[RunConfig, RunResult], pose: tuple[RunConfig, RunResult]
) -> None:
    """Titles, axis labels, tick labels and legends stay inside the image and clear of each
    other, for 1 × 2, 6 × 7 and two, three and five runs compared (the legend wraps to
    more rows when the labels are long)."""
    one = [RunSeries(case2[1].columns, case2[1].rows, case2[0])]
    two = [*one, RunSeries(case2[1].columns, case2[1].rows * 1.01, case2[0], label="other")]
    six_by_seven = [RunSeries(pose[1].columns, pose[1].rows, pose[0])]

    def compared(n: int) -> list[RunSeries]:
        label = "{:08x} custom α=(0, 2e-05→4e-05, 1) K=0.5→0.8"
        return [
            RunSeries(case2[1].columns, case2[1].rows * (1 + i / 100), case2[0], label.format(i))
            for i in range(n)
        ]

    for runs in (one, two, six_by_seven, compared(3), compared(5)):
        fig = figure(kind, runs)
        fig.canvas.draw()
        boxes = _text_boxes(fig)
        width, height = fig.bbox.width, fig.bbox.height
        for text, box in boxes:
            assert box.x0 >= -0.5 and box.y0 >= -0.5, (kind, text, box)
            assert box.x1 <= width + 0.5 and box.y1 <= height + 0.5, (kind, text, box)
        ext = np.array([box.extents for _, box in boxes])  # (x0, y0, x1, y1)
        dx = np.minimum(ext[:, None, 2], ext[None, :, 2]) - np.maximum(
            ext[:, None, 0], ext[None, :, 0]
        )
        dy = np.minimum(ext[:, None, 3], ext[None, :, 3]) - np.maximum(
            ext[:, None, 1], ext[None, :, 1]
        )
        overlap = (dx > 0.5) & (dy > 0.5)
        np.fill_diagonal(overlap, False)
        pairs = [
            (boxes[i][0], boxes[j][0]) for i, j in zip(*np.nonzero(overlap), strict=True) if i < j
        ]
        assert not pairs, (kind, len(runs), pairs[:5])


def test_a_run_label_shows_the_values_a_live_change_set() -> None:
    """α and K as the run ended with them: start→end where a 'set' event changed them."""
    config = preset("case3").model_dump()
    rid = "a1b2c3d4" + "0" * 24
    assert run_label(rid, "case3", config) == "a1b2c3d4 case3 α=(0, 2e-05, 1) K=0.05"
    changes: list[dict[str, Any]] = [
        {"alpha": [0.0, 3e-5, 1.0]},
        {"target": {}},
        {"alpha": [0.0, 4e-5, 1.0], "gain": 0.1},
    ]
    assert (
        run_label(rid, None, config, changes) == "a1b2c3d4 custom α=(0, 2e-05→4e-05, 1) K=0.05→0.1"
    )
    back = [{"gain": 0.2}, {"gain": 0.05}]  # changed and set back: it ended as it started
    assert run_label(rid, "case3", config, back).endswith("K=0.05")


def test_a_run_figure_is_labelled_with_its_live_changes(
    tmp_path: Path, case3: tuple[RunConfig, RunResult]
) -> None:
    """The route labels a run from its stored 'set' events, not only its submitted config."""
    from server.api.routes.figures import _series

    config, result = case3
    store = RunStore(tmp_path / "runs.sqlite3")
    try:
        run_id = store.create_run(config.model_dump(mode="json"), preset="case3", status="running")
        store.set_columns(run_id, result.columns)
        store.append_samples(run_id, 0, result.rows)
        store.append_event(run_id, 0.5, "set", {"gain": 0.1})
        store.append_event(run_id, 0.6, "pause", {})
        store.finish_run(run_id, "finished", summary=result.summary)
        label = _series(store, run_id).label
        assert label == f"{run_id[:8]} case3 α=(0, 2e-05, 1) K=0.05→0.1"
    finally:
        store.close()
