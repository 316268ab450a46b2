"""Replay of stored runs in the live view, per browser, beside the live run.

Each browser gets its own replay controls in the "Replay" tab (viser's client-scoped GUI):
pick a stored run (finished, stopped, failed or interrupted), then play, pause, change
the speed (0.25× … 8×) or drag the timeline over simulated time; the run's events are
marks on the timeline. While a browser replays, its arm, joint marks, rays and camera
frustum are its own nodes shadowing the live ones (`ArmOverlay`), posed from the stored
joint angles; the hand image is rendered for that instant from the stored posture; the
plots show the whole run with a cursor at that time.

The posture comes from the *posture track* (every stored cycle, every k-th of a long run),
one stored row per held cycle, posed from memory at every frame; the plots from *every*
stored row reduced to at most `PLOT_POINTS` (`replay_plot_rows`), so no peak is lost
between the held cycles; `load_replay` reads the run once for both.

Nothing here touches a run or the run manager: replays read the run store only, so the
live run and every other browser (live or replaying another run) go on unchanged.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
import viser
from viser import uplot

from server.camera_image import ImagePoint, annotate, image_points, placeholder_image
from server.figure_rows import BATCH_ROWS, ROWS_PER_BUCKET, TIME_COLUMNS, reduce_batches
from server.sim.columns import SampleTable
from server.sim.config import parse_feature
from server.sim.fiducial import MARKER_SITES
from server.sim.plant import DEFAULT_SCENE
from server.sim.types import Snapshot
from server.view.decor import pixel_of
from server.view.geoms import BodyPoses, body_poses, camera_pose
from server.view.jacobian import JacobianPanel, relative_errors
from server.view.markup import md_escape
from server.view.plots import (
    TICK_SPACE_PX,
    PlotLayout,
    PlotSpec,
    plot_axes,
    plot_series,
    plot_specs,
    plot_view,
    series_labels,
)
from server.view.scene import ArmOverlay, MarkInput, SceneLayout, ray_points
from server.view.stored import (
    MAX_REPLAY_ROWS,
    ReplayStore,
    StoredRun,
    load_stored_run,
    replayable_runs,
    stored_run_of,
)
from server.view.widgets import set_value

__all__ = [
    "PLOT_POINTS",
    "REPLAY_BUDGET_BYTES",
    "SPEEDS",
    "ReplayDesk",
    "ReplayPlots",
    "ReplayRenderer",
    "ReplaySession",
    "complete_points",
    "cursor_data",
    "load_replay",
    "plot_columns",
    "replay_plot_rows",
    "speed_of",
]

log = logging.getLogger(__name__)

SPEEDS: tuple[str, ...] = ("0.25×", "0.5×", "1×", "2×", "4×", "8×")
"""Replay speeds offered (simulated time per wall-clock time)."""
PLOT_POINTS = 600
"""Most points per replay plot [-]: a longer run is drawn from `PLOT_POINTS` / 4 = 150
buckets of consecutive cycles, each its first, lowest, highest and last value
(`replay_plot_rows`), so no one-cycle peak is lost."""
IMAGE_HZ = 10.0
"""Most hand images rendered per second for one replaying browser [Hz]."""
SLIDER_HZ = 8.0
"""How often a playing replay moves its timeline slider [Hz]."""
CURSOR_HZ = 4.0
"""How often a playing replay moves its plot cursor [Hz]."""
STATUS_HZ = 4.0
"""How often the replay's status line is refreshed [Hz]."""
NO_RUN = "— pick a stored run —"
RATE_WINDOW_S = 5.0
ORDER_BASE = 1.0e6
"""GUI order of the replay controls (after anything the Replay tab holds for everyone)."""
JOINT_PLOTS_ORDER = ORDER_BASE + 20.0
"""The joint-angle plots come right below the status line (the replay's point: S2 and W1)."""
IMAGE_ORDER = ORDER_BASE + 50.0
"""Then the hand image and the events, then the other plots."""
PLOTS_ORDER = ORDER_BASE + 100.0
READ_LOCKED = (
    "🔒 This server wants its token for reading stored runs: unlock this browser under "
    "*Control lock*, then press *Refresh list*."
)


def speed_of(choice: str) -> float:
    """The factor of a speed entry: "0.25×" → 0.25."""
    return float(choice.rstrip("×"))


def _rate(times: list[float], now: float, window_s: float = RATE_WINDOW_S) -> float:
    while times and times[0] < now - window_s:
        times.pop(0)
    return len(times) / window_s


def complete_points(
    snap: Snapshot,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    layout: SceneLayout,
    wh: tuple[int, int],
) -> Snapshot:
    """Fill what a stored cycle lacks from its posture: each point's projection and the
    coordinates of a tracked point that are no feature (``data`` after the posture's
    kinematics)."""
    cam = layout.camera
    if cam is None:
        return snap
    names = snap.points or ((parse_feature(snap.features[0])[0],) if snap.features else ("center",))
    poses = BodyPoses(pos_m=data.xpos, wxyz=data.xquat)
    origin, rot = camera_pose(cam, poses)
    truth = np.full((len(names), 2), np.nan)
    for k, name in enumerate(names):
        sid = mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_SITE, MARKER_SITES.get(name, "target_marker")
        )
        if sid >= 0:
            truth[k] = pixel_of(data.site_xpos[sid], origin, rot, wh[0], wh[1], cam.fovy_rad)
    given = snap.tracked_points_px
    if given is None or np.shape(given) != truth.shape:
        given = np.full(truth.shape, np.nan)
        given[0] = snap.tracked_xy_px
    tracked = np.where(np.isfinite(given), given, truth)
    return replace(
        snap,
        tracked_xy_px=tracked[0].copy(),
        truth_xy_px=truth[0].copy(),
        tracked_points_px=tracked,
        truth_points_px=truth,
        points=tuple(names),
    )


def cursor_data(
    t: np.ndarray, columns: list[np.ndarray], cursor_s: float
) -> tuple[np.ndarray, ...]:
    """A plot's data with a vertical cursor line at ``cursor_s``.

    Three points are inserted at ``cursor_s`` (uPlot's x must ascend; equal x is allowed):
    every series takes its interpolated value there, so its curve runs on unbroken; the
    cursor series (last, on its own 0 … 1 scale: `CURSOR_SCALE`) is 0 everywhere (the
    plot's bottom edge) but 1 at the middle one, a line up to the top edge and back. No
    value is NaN (uPlot would draw nothing): a NaN of a series is bridged linearly.

    Returns:
        (x, *series, cursor), each of length len(t) + 3.
    """
    k = int(np.searchsorted(t, cursor_s, side="right"))
    x = np.concatenate([t[:k], [cursor_s] * 3, t[k:]])
    out: list[np.ndarray] = [x]
    for col in columns:
        finite = np.isfinite(col)
        if not finite.all():  # uPlot draws no plot with a NaN in it: bridge the gaps
            col = np.interp(t, t[finite], col[finite]) if finite.any() else np.zeros_like(t)
        at = float(np.interp(cursor_s, t, col))
        out.append(np.concatenate([col[:k], [at] * 3, col[k:]]))
    cursor = np.zeros(x.shape)
    cursor[k + 1] = 1.0
    out.append(cursor)
    return tuple(out)


def plot_columns(run: StoredRun, layout: PlotLayout, rows: np.ndarray) -> np.ndarray:
    """The plotted values of stored rows of ``run`` at once: row i is ``layout.row`` of the
    snapshot of ``rows[i]`` (`StoredRun.snapshot`), without making the snapshot.

    Args:
        run: the stored run (its columns, and its events for the ranges in force).
        layout: the plot layout of the run (`PlotLayout.of` one of its snapshots).
        rows: stored rows in the run's columns, shape (N, C).

    Returns:
        Shape (N, layout.width) (see `PlotLayout.row`).
    """
    tab = SampleTable(run.table.columns, rows)
    joints, feats = layout.joints, range(1, layout.n_features + 1)
    jhat = tab.block([f"Jhat_{f}_{j}" for f in feats for j in joints])
    jtrue = tab.block([f"Jtrue_{f}_{j}" for f in feats for j in joints])
    parts = [
        tab.block([f"theta_{j}_deg" for j in joints]),
        run.ranges_at(tab["t_s"], joints),
        tab.block([f"e_{f}_px" for f in feats]),
        jhat,
        jtrue,
        tab.block([f"Phi_{j}_{j}" for j in joints]),
        tab.block([f"tau_{j}_Nm" for j in joints]),
        relative_errors(jhat, jtrue)[:, None],
    ]
    return np.hstack(parts)


def replay_plot_rows(
    store: ReplayStore,
    run: StoredRun,
    model: mujoco.MjModel,
    home_qpos: np.ndarray,
    points: int = PLOT_POINTS,
) -> tuple[PlotLayout, np.ndarray, np.ndarray]:
    """The plots' layout, times (R,) [s] and rows (R, layout.width) of a whole stored run.

    Every stored row counts, not only the replay's posture track (every ``run.stride``-th
    cycle): a run of at most ``points`` rows is plotted as stored; a longer one is
    streamed from the store (`ReplayStore.iter_sample_batches`, or read from the track
    when that holds every row) into ``points`` / 4 buckets of consecutive cycles by
    `server.figure_rows.reduce_batches` (the figures' M4 reduction): each bucket its
    first row, every plotted value's lowest and its highest (timed at the bucket's middle
    cycle: they are no cycle of the run) and its last row. So a one-cycle peak of τ, e or
    ‖Ĵ−J‖/‖J‖ is drawn at its value; the posture is never read from these rows.
    """
    layout = PlotLayout.of(run.snapshot(0, model, home_qpos))
    if run.stride == 1:  # the track holds every stored row
        track = run.table.rows
        stored: Iterable[np.ndarray] = (
            track[k : k + BATCH_ROWS] for k in range(0, run.n, BATCH_ROWS)
        )
        return (layout, *_reduced(run, layout, stored, run.n, points))
    stored = store.iter_sample_batches(run.run_id, BATCH_ROWS)
    return (layout, *_reduced(run, layout, stored, run.n_stored, points))


def _reduced(
    run: StoredRun, layout: PlotLayout, stored: Iterable[np.ndarray], n_rows: int, points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Times (R,) and plot rows (R, layout.width) of ``n_rows`` stored rows in batches."""
    time_idx = [run.table.columns.index(c) for c in TIME_COLUMNS]
    names = [*layout.columns(), *TIME_COLUMNS]

    def plotted(rows: np.ndarray) -> np.ndarray:
        return np.hstack([plot_columns(run, layout, rows), rows[:, time_idx]])

    buckets = max(1, points // ROWS_PER_BUCKET)
    rows = reduce_batches(names, map(plotted, stored), n_rows, buckets=buckets).rows
    t = np.ascontiguousarray(rows[:, names.index("t_s")])
    return t, np.ascontiguousarray(rows[:, : layout.width])


def load_replay(
    store: ReplayStore,
    run_id: str,
    model: mujoco.MjModel,
    home_qpos: np.ndarray,
    *,
    points: int = PLOT_POINTS,
    max_rows: int = MAX_REPLAY_ROWS,
) -> tuple[StoredRun, PlotLayout, np.ndarray, np.ndarray]:
    """A stored run for replay in one read of its rows: its posture track (as
    `load_stored_run`: every cycle, or every k-th with ``k % stride == 0`` of a run of more
    than ``max_rows``) and its plots' layout, times and rows (as `replay_plot_rows`), the
    batches streamed from the store feeding both.

    Raises:
        KeyError: no such run (`server.store.RunNotFound` when deleted meanwhile).
        ValueError: the run has no samples, or is still active.
    """
    run = stored_run_of(store, run_id, max_rows)
    if run.stride == 1:
        run = run.with_rows(*store.samples(run_id))
        return (run, *replay_plot_rows(store, run, model, home_qpos, points))
    columns = run.table.columns
    k = columns.index("k")
    batches = iter(store.iter_sample_batches(run_id, BATCH_ROWS))
    first = next(batches, None)
    if first is None or not len(first):
        raise ValueError(f"run {run_id[:8]} has no stored samples")
    probe = run.with_rows(columns, first[:1])  # the plot layout of the first cycle
    layout = PlotLayout.of(probe.snapshot(0, model, home_qpos))
    track: list[np.ndarray] = []

    def keep(rows: np.ndarray) -> np.ndarray:
        track.append(rows[rows[:, k] % run.stride == 0])
        return rows

    stored = map(keep, itertools.chain([first], batches))
    t, rows = _reduced(probe, layout, stored, run.n_stored, points)
    return run.with_rows(columns, np.concatenate(track)), layout, t, rows


CURSOR_SCALE = "cursor"
"""The cursor series' own y scale, fixed to 0 … 1 (no axis): bottom to top of the plot."""
CURSOR_RGB = "#111111"


class ReplayPlots:
    """The live view's plots for a whole stored run, with a cursor (one browser's GUI).

    Args:
        gui: the browser's GUI API (``client.gui``), inside the Replay tab's context.
        layout: the plot layout of the run.
        t: times of the plotted cycles, shape (N,) [s].
        rows: their plotted values, shape (N, layout.width) (see `PlotLayout.row`).
        height_px: height of each plot [px].
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        layout: PlotLayout,
        t: np.ndarray,
        rows: np.ndarray,
        height_px: int = 180,
    ) -> None:
        self.layout = layout
        self.t = t
        self.rows = rows
        self.cursor_s = 0.0
        cols = layout.columns()
        self.specs: list[PlotSpec] = plot_specs(layout)
        self.handles: list[tuple[viser.GuiUplotHandle, list[int], PlotSpec]] = []
        self.y_ranges: list[tuple[float, float] | None] = []
        """Each plot's fixed y range [lo, hi] (a joint's angle plot), else None."""
        last = rows[-1] if len(rows) else None
        for k, spec in enumerate(self.specs):
            idx = [cols[c] for c, _, _, _ in spec.series]
            # a joint's angle plot as the live one (`plot_view`): its y range follows the
            # whole run's motion; a far limit is named "(far)" in the legend, and its line
            # lies outside that range (not drawn)
            view = plot_view(spec, [rows[:, i] for i in idx])
            y_range = (view.lo, view.hi) if view is not None else None
            labels = series_labels(spec, cols, last, view)
            series = plot_series(spec, labels)
            series.append(
                uplot.Series(label="now", stroke=CURSOR_RGB, width=2.0, scale=CURSOR_SCALE)
            )
            scales, axes = plot_axes(spec, TICK_SPACE_PX, y_range)
            scales[CURSOR_SCALE] = uplot.Scale(auto=False, range=(0.0, 1.0))
            handle = gui.add_uplot(
                self._data(idx, spec, 0.0),
                tuple(series),
                title=spec.title,
                scales=scales,
                axes=axes,
                legend=uplot.Legend(show=True),
                height=height_px,
                order=(JOINT_PLOTS_ORDER if k < layout.n else PLOTS_ORDER) + k,
            )
            self.handles.append((handle, idx, spec))
            self.y_ranges.append(y_range)

    def _data(self, idx: list[int], spec: PlotSpec, cursor_s: float) -> tuple[np.ndarray, ...]:
        columns = [np.ascontiguousarray(self.rows[:, i]) for i in idx]
        return cursor_data(self.t, columns, cursor_s)

    def set_cursor(self, t_s: float) -> None:
        """Move every plot's cursor to ``t_s`` [s] (re-sends the plots' data)."""
        self.cursor_s = float(t_s)
        for handle, idx, spec in self.handles:
            handle.data = self._data(idx, spec, self.cursor_s)

    def cursor_of(self, k: int = 0) -> float:
        """Where plot ``k``'s cursor is drawn [s] (from the data it was last sent)."""
        data = self.handles[k][0].data
        where = np.flatnonzero(np.asarray(data[-1]) > 0.5)
        return float(np.asarray(data[0])[where[0]]) if where.size else math.nan

    def remove(self) -> None:
        """Remove the plots from the browser."""
        for handle, _, _ in self.handles:
            handle.remove()
        self.handles = []


@dataclass
class _Render:
    key: int
    snap: Snapshot
    wh: tuple[int, int]
    deliver: Callable[[np.ndarray], None]


class ReplayRenderer:
    """Renders replay hand images in one thread (it alone owns the GL context and data).

    Requests are keyed (one per browser): a newer request replaces an older one not yet
    rendered, so a fast scrub never queues up work.

    Args:
        scene_path: the MJCF scene to render (the runs' own).
        camera: the hand camera's name.
    """

    def __init__(self, scene_path: Any = DEFAULT_SCENE, camera: str = "hand_camera") -> None:
        self._scene_path = scene_path
        self._camera = camera
        self._pending: dict[int, _Render] = {}
        self._cond = threading.Condition()
        self._stop = False
        self.rendered = 0
        """Images rendered so far."""
        self.drawn: dict[int, list[ImagePoint]] = {}
        """The points drawn on each browser's (key's) last rendered image."""
        self.error: str | None = None
        """Why rendering is unavailable (then a placeholder is delivered), or None."""
        self._thread = threading.Thread(target=self._loop, name="pa10-replay-render", daemon=True)
        self._thread.start()

    def request(
        self, key: int, snap: Snapshot, wh: tuple[int, int], deliver: Callable[[np.ndarray], None]
    ) -> None:
        """Render ``snap``'s posture at ``wh`` (width, height) and hand it to ``deliver``."""
        with self._cond:
            self._pending[key] = _Render(key, snap, wh, deliver)
            self._cond.notify()

    def cancel(self, key: int) -> None:
        """Drop a browser's pending request (and what its last image showed)."""
        with self._cond:
            self._pending.pop(key, None)
        self.drawn.pop(key, None)

    def _loop(self) -> None:
        from server.sim.render import HandCameraRenderer

        model = mujoco.MjModel.from_xml_path(str(self._scene_path))
        data = mujoco.MjData(model)
        layout = SceneLayout.of(model, self._camera)
        renderers: dict[tuple[int, int], Any] = {}
        try:
            while True:
                with self._cond:
                    while not self._pending and not self._stop:
                        self._cond.wait()
                    if self._stop:
                        return
                    key = next(iter(self._pending))
                    job = self._pending.pop(key)
                try:
                    image = self._render(job, model, data, layout, renderers, HandCameraRenderer)
                except Exception as exc:  # a bad request must not end the thread
                    log.exception("replay: rendering failed")
                    image = placeholder_image(*job.wh, text="no image")
                    self.error = str(exc)
                try:
                    job.deliver(image)
                except Exception:  # the browser left meanwhile
                    log.debug("replay: could not deliver an image", exc_info=True)
        finally:
            for r in renderers.values():
                r.close()

    def _render(
        self,
        job: _Render,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        layout: SceneLayout,
        renderers: dict[tuple[int, int], Any],
        factory: Any,
    ) -> np.ndarray:
        data.qpos[:] = job.snap.qpos
        mujoco.mj_forward(model, data)
        snap = complete_points(job.snap, model, data, layout, job.wh)
        if self.error is not None and job.wh not in renderers:
            return placeholder_image(*job.wh, text="rendering unavailable")
        if job.wh not in renderers:
            try:
                renderers[job.wh] = factory(model, self._camera, job.wh[0], job.wh[1])
            except Exception as exc:
                self.error = f"no offscreen rendering here ({exc})"
                log.warning("replay: %s", self.error)
                return placeholder_image(*job.wh, text="rendering unavailable")
        image = renderers[job.wh].render(data)
        self.rendered += 1
        self.drawn[job.key] = image_points(snap)
        return annotate(image, snap, snap.feature_axes)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the thread (its GL context is freed in it)."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)


def _choice(rec: Any) -> str:
    status = str(getattr(rec.status, "value", rec.status))
    return f"{rec.id[:8]} · {rec.preset or 'custom'} · {status} · {str(rec.created_at)[:19]}"


class ReplaySession:
    """One browser's replay: its controls, its stored run, its place in time.

    Callbacks (viser's threads) load and steer; `tick` (the view thread) draws.
    """

    def __init__(self, desk: ReplayDesk, client: viser.ClientHandle) -> None:
        self.desk = desk
        self.client = client
        self.client_id = client.client_id
        self._lock = threading.RLock()
        self.run: StoredRun | None = None
        self.overlay: ArmOverlay | None = None
        self.plots: ReplayPlots | None = None
        self.t_s = 0.0
        self.playing = False
        self.speed = 1.0
        self._last_now: float | None = None
        self._shown: int | None = None
        self._imaged: int | None = None
        self._next: dict[str, float] = {
            "image": 0.0,
            "slider": 0.0,
            "cursor": 0.0,
            "status": 0.0,
            "jacobian": 0.0,
        }
        self._jacobian_at: tuple[str, int] | None = None
        self._slider_sent = math.nan
        self._choices: dict[str, str] = {}
        self.frames: list[float] = []
        """Wall-clock times of the frames (poses) drawn in the last seconds."""
        self.frames_total = 0
        self.message = ""
        gui = client.gui
        order = iter(ORDER_BASE + k for k in range(100))
        with desk.tab_context():
            self.picker = gui.add_dropdown(
                "Stored run",
                (NO_RUN,),
                initial_value=NO_RUN,
                order=next(order),
                hint="An ended run from the run store (id · preset · status · created)",
            )
            self.refresh = gui.add_button(
                "Refresh list", order=next(order), hint="Read the stored runs again"
            )
            self.load = gui.add_button(
                "Replay this run", order=next(order), hint="Only this browser replays"
            )
            self.back = gui.add_button(
                "Back to live",
                disabled=True,
                order=next(order),
                hint="Show the live run again in this browser",
            )
            self._slider_order = next(order)
            self.slider = self._add_slider(1.0, 0.034, None)
            self.play = gui.add_button(
                "▶ Play", disabled=True, order=next(order), hint="Play or pause the replay"
            )
            self.speed_box = gui.add_dropdown(
                "Speed",
                SPEEDS,
                initial_value="1×",
                order=next(order),
                hint="Simulated seconds per wall-clock second",
            )
            self.status = gui.add_markdown(
                "_No replay: this browser shows the live run._", order=next(order)
            )
            self.image = gui.add_image(
                placeholder_image(320, 240, "replay: no run"),
                label="Hand camera at that instant (rendered from the stored posture)",
                format="jpeg",
                jpeg_quality=80,
                order=IMAGE_ORDER,
            )
            self.events_md = gui.add_markdown("", order=IMAGE_ORDER + 1)
            self.jacobian = JacobianPanel(gui, order=IMAGE_ORDER + 2, hz=CURSOR_HZ)
        self.refresh.on_click(lambda e: self.list_runs())
        self.load.on_click(lambda e: self._load_choice())
        self.back.on_click(lambda e: self.stop())
        self.play.on_click(lambda e: self.toggle())
        self.speed_box.on_update(self._speed_cb)
        self.list_runs()

    def _add_slider(
        self, max_s: float, step_s: float, marks: tuple[tuple[float, str], ...] | None
    ) -> viser.GuiSliderHandle[float]:
        """The timeline (made anew for each run: its length, step and event marks)."""
        slider = self.client.gui.add_slider(
            "t [s] (simulated)",
            min=0.0,
            max=max_s,
            step=step_s,
            initial_value=0.0,
            marks=marks,
            disabled=marks is None and max_s == 1.0,
            order=self._slider_order,
            hint="Drag to any time of the run; the marks are its events",
        )
        slider.on_update(self._slider_cb)
        return slider

    # --- callbacks ----------------------------------------------------------------
    def list_runs(self) -> None:
        """Fill the run picker with the stored ended runs."""
        store = self.desk.store()
        if not self.desk.may_read(self.client_id):
            store = None
            self._say(READ_LOCKED)
        records = replayable_runs(store) if store is not None else []
        self._choices = {_choice(r): r.id for r in records}
        options = (NO_RUN, *self._choices)
        current = str(self.picker.value)
        self.picker.options = options
        set_value(self.picker, current if current in options else NO_RUN)

    def _load_choice(self) -> None:
        run_id = self._choices.get(str(self.picker.value))
        if run_id is None:
            self._say("Pick a stored run first.")
            return
        self.start(run_id)

    def start(self, run_id: str) -> None:
        """Replay a stored run in this browser, from t = 0, paused."""
        store = self.desk.store()
        if not self.desk.may_read(self.client_id):
            self._say(READ_LOCKED)
            return
        if store is None:
            self._say("⚠ no run store: nothing to replay")
            return
        try:
            run, layout, t, rows = self.desk.load(store, run_id)
        except (KeyError, ValueError) as exc:  # RunNotFound (deleted meanwhile) is a KeyError
            self._say(f"⚠ {exc.args[0] if exc.args else exc}")
            return
        with self._lock:
            self._clear()
            self.run = run
            self.overlay = ArmOverlay(self.client.scene, self.desk.layout, self._wh())
            with self.desk.tab_context():
                self.plots = ReplayPlots(self.client.gui, layout, t, rows)
            self.t_s, self.playing, self._last_now = 0.0, False, None
            self._shown = self._imaged = None
            self._slider_sent = math.nan
            marks = tuple((m.t_s, m.label) for m in run.events[:40])
            self.slider.remove()
            with self.desk.tab_context():
                self.slider = self._add_slider(
                    max(run.duration_s, run.period_s), run.period_s, marks
                )
            self.slider.disabled = False
            self.play.disabled = False
            self.play.label = "▶ Play"
            self.back.disabled = False
            self.events_md.content = self._events_text(run)
            self._say("")

    def stop(self) -> None:
        """End the replay: this browser shows the live run again."""
        with self._lock:
            self._clear()
            self.slider.disabled = True
            self.play.disabled = True
            self.play.label = "▶ Play"
            self.back.disabled = True
            self.events_md.content = ""
            self.jacobian.clear()
            self.image.image = placeholder_image(320, 240, "replay: no run")
            self.status.content = "_No replay: this browser shows the live run._"

    def _clear(self) -> None:
        self.desk.renderer.cancel(self.client_id)
        if self.overlay is not None:
            self.overlay.remove()
        if self.plots is not None:
            self.plots.remove()
        self.run = self.overlay = self.plots = None
        self._jacobian_at = None
        self.playing = False

    def toggle(self) -> None:
        """Play or pause (at the end, play starts again from 0)."""
        with self._lock:
            if self.run is None:
                return
            self.playing = not self.playing
            if self.playing and self.t_s >= self.run.duration_s - 1e-9:
                self.t_s = 0.0
            self._last_now = None
            self.play.label = "Pause" if self.playing else "▶ Play"

    def seek(self, t_s: float, *, from_slider: bool = False) -> None:
        """Go to simulated time ``t_s`` [s] (clipped to the run); the timeline follows."""
        with self._lock:
            if self.run is None:
                return
            self.t_s = min(max(float(t_s), 0.0), self.run.duration_s)
            self._slider_sent = self.t_s
            if not from_slider:
                set_value(self.slider, round(self.t_s, 3))
            self._next["cursor"] = 0.0  # the cursor follows at once

    def set_speed(self, factor: float) -> None:
        """Replay speed: simulated seconds per wall-clock second (0.25 … 8); the menu follows."""
        with self._lock:
            self.speed = min(max(float(factor), 0.25), 8.0)
            choice = f"{self.speed:g}×"
            if choice in SPEEDS and str(self.speed_box.value) != choice:
                set_value(self.speed_box, choice)

    def _speed_cb(self, event: viser.GuiEvent[Any]) -> None:
        if event.client_id is not None:
            with self._lock:
                self.speed = speed_of(str(self.speed_box.value))

    def _slider_cb(self, event: viser.GuiEvent[Any]) -> None:
        if event.client_id is None:
            return  # the replay moving its own slider
        self.seek(float(self.slider.value), from_slider=True)

    def _say(self, text: str) -> None:
        self.message = text
        if text:
            self.status.content = text

    # --- drawing (view thread) ----------------------------------------------------
    def _wh(self) -> tuple[int, int]:
        cfg = self.run.config if self.run is not None else None
        return (cfg.image_width_px, cfg.image_height_px) if cfg is not None else (320, 240)

    def _due(self, what: str, now: float, hz: float) -> bool:
        if now < self._next[what]:
            return False
        self._next[what] = now + 1.0 / hz
        return True

    def tick(self, now: float) -> None:
        """Advance a playing replay and draw what changed."""
        with self._lock:
            run, overlay = self.run, self.overlay
            if run is None or overlay is None:
                return
            if self.playing:
                if self._last_now is not None:
                    self.t_s += (now - self._last_now) * self.speed
                if self.t_s >= run.duration_s:
                    self.t_s = run.duration_s
                    self.playing = False
                    self.play.label = "▶ Play"
            self._last_now = now
            i = run.index_at(self.t_s)
            if i != self._shown:
                self._show(run, overlay, i)
                self._shown = i
                self.frames.append(now)
                self.frames_total += 1
            self._show_jacobian(run, i, now)
            if i != self._imaged and self._due("image", now, IMAGE_HZ):
                self._imaged = i
                snap = run.snapshot(i, self.desk.model, self.desk.home_qpos)
                self.desk.renderer.request(self.client_id, snap, self._wh(), self._deliver(run))
            moved = abs(self.t_s - self._slider_sent) > 1e-6
            if self.playing and moved and self._due("slider", now, SLIDER_HZ):
                self._slider_sent = self.t_s
                set_value(self.slider, round(self.t_s, 3))
            cursor_t = float(run.t_s[i])
            if (
                self.plots is not None
                and abs(self.plots.cursor_s - cursor_t) > 1e-9
                and self._due("cursor", now, CURSOR_HZ)
            ):
                self.plots.set_cursor(cursor_t)
            if self._due("status", now, STATUS_HZ):
                self._show_status(run, i)

    def _show(self, run: StoredRun, overlay: ArmOverlay, i: int) -> None:
        snap = run.snapshot(i, self.desk.model, self.desk.home_qpos)
        poses = body_poses(self.desk.model, self.desk.data, snap.qpos)
        snap = complete_points(snap, self.desk.model, self.desk.data, self.desk.layout, self._wh())
        tracked, desired = ray_points(image_points(snap))
        marks = MarkInput(
            theta_deg=snap.theta_deg,
            active_joints=snap.active_joints,
            task_ranges_deg=snap.joint_ranges_deg,
            tracked_uv_px=tracked,
            desired_uv_px=desired,
            image_wh_px=self._wh(),
        )
        with self.desk.server.atomic():
            overlay.set_poses(poses)
            overlay.show_marks(poses, marks)

    def _show_jacobian(self, run: StoredRun, i: int, now: float) -> None:
        """Ĵ against J at the replayed instant (at most `CURSOR_HZ`; only when it changed)."""
        if now < self._next["jacobian"]:
            return
        self._next["jacobian"] = now + 1.0 / CURSOR_HZ
        if self._jacobian_at == (run.run_id, i):
            return
        self._jacobian_at = (run.run_id, i)
        tab = run.table
        joints = tab.active_joints
        m = tab.m
        jhat = np.array([[tab.jhat(f, j)[i] for j in joints] for f in range(1, m + 1)])
        jtrue = np.array([[tab.jtrue(f, j)[i] for j in joints] for f in range(1, m + 1)])
        self.jacobian.show(run.features, joints, jhat, jtrue, t_s=float(run.t_s[i]))

    def _deliver(self, run: StoredRun) -> Callable[[np.ndarray], None]:
        shown = weakref.ref(run)  # a render job kept by the renderer never holds a track

        def deliver(image: np.ndarray) -> None:
            with self._lock:
                if self.run is None or self.run is not shown() or self.overlay is None:
                    return  # another run (or none) meanwhile
                self.image.image = image
                self.overlay.set_camera_image(image)

        return deliver

    def _show_status(self, run: StoredRun, i: int) -> None:
        state = "playing" if self.playing else "paused"
        speed = f"{self.speed:g}×"
        text = (
            f"**REPLAY** of run `{run.run_id[:8]}` ({md_escape(run.preset or 'custom')}, "
            f"{run.status}) · "
            f"t = {run.t_s[i]:.2f} of {run.duration_s:.2f} s · {state} at {speed}"
            + (f" · posed every {run.stride}th cycle" if run.stride > 1 else "")
            + "<br/><sub>Only this browser replays; the live run goes on (Back to live).</sub>"
        )
        if self.message:
            text += f"<br/>{self.message}"
        if self.status.content != text:
            self.status.content = text

    @staticmethod
    def _events_text(run: StoredRun) -> str:
        if not run.events:
            return "_Events: none (the run was never changed while it ran)._"
        lines = [f"- t = {m.t_s:.2f} s: **{m.label}** ({m.kind})" for m in run.events[:40]]
        more = f"\n- … {len(run.events) - 40} more" if len(run.events) > 40 else ""
        return "**Events** (marks on the timeline):\n" + "\n".join(lines) + more

    def frame_rate_hz(self, now: float | None = None) -> float:
        """Frames (new poses) drawn per second over the last few seconds [Hz]."""
        with self._lock:
            return _rate(self.frames, time.monotonic() if now is None else now)


REPLAY_BUDGET_BYTES = 256 * 2**20
"""The posture tracks replayed at once, over all browsers, hold at most this much [bytes]."""


def _track_bytes(run: StoredRun) -> int:
    """Bytes of a run's posture track: held (rows read) or to be read (`stored_run_of`)."""
    if run.n:
        return int(run.table.rows.nbytes + run.t_s.nbytes)
    rows = -(-run.n_stored // run.stride)
    return rows * (len(run.table.columns) + 1) * 8


class ReplayDesk:
    """Every browser's replay: the sessions, the shared renderer, the Replay tab.

    Args:
        server: the viser server.
        tab: the server-scoped "Replay" tab the per-browser controls go into.
        model, data: the view's own model and data (forward kinematics, view thread only).
        layout: the arm scene's layout (node names the replays shadow).
        store: returns the run store (None when the view has none).
        home_qpos: the model's home posture (joints the runs do not store).
        may_read: whether a browser (client id) may read stored runs now.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        tab: Any,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        layout: SceneLayout,
        store: Callable[[], ReplayStore | None],
        home_qpos: np.ndarray,
        may_read: Callable[[int], bool] = lambda client_id: True,
    ) -> None:
        self.server = server
        self.tab = tab
        self.model = model
        self.data = data
        self.layout = layout
        self.store = store
        self.home_qpos = np.asarray(home_qpos, dtype=float)
        self.may_read = may_read
        self.renderer = ReplayRenderer()
        self._tab_lock = threading.Lock()
        self._lock = threading.Lock()
        self.sessions: dict[int, ReplaySession] = {}
        self._plot_cache: dict[str, tuple[PlotLayout, np.ndarray, np.ndarray]] = {}
        self._load_lock = threading.Lock()
        self._tracks: weakref.WeakValueDictionary[str, StoredRun] = weakref.WeakValueDictionary()
        self.budget_bytes = REPLAY_BUDGET_BYTES
        """At most this many bytes of posture tracks held at once (`load`)."""
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def tab_context(self) -> Any:
        """``with desk.tab_context():`` puts client elements into the Replay tab (one at a time)."""
        desk = self

        class _Ctx:
            def __enter__(self) -> None:
                desk._tab_lock.acquire()
                try:
                    desk.tab.__enter__()
                except Exception:
                    desk._tab_lock.release()
                    raise

            def __exit__(self, *exc: object) -> None:
                try:
                    desk.tab.__exit__(*exc)
                finally:
                    desk._tab_lock.release()

        return _Ctx()

    def _connect(self, client: viser.ClientHandle) -> None:
        try:
            session = ReplaySession(self, client)
        except Exception:  # a browser that left at once, or no store
            log.exception("replay: could not set up a browser's replay controls")
            return
        with self._lock:
            self.sessions[client.client_id] = session

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            self.renderer.cancel(client.client_id)

    def session(self, client_id: int) -> ReplaySession | None:
        """A browser's replay session."""
        with self._lock:
            return self.sessions.get(client_id)

    def load(
        self, store: ReplayStore, run_id: str
    ) -> tuple[StoredRun, PlotLayout, np.ndarray, np.ndarray]:
        """A run's posture track and its plots' layout, times and rows (`load_replay`: one
        read; the plots' rows, at most `PLOT_POINTS`, cached by run id, then the track
        alone is read: `load_stored_run`).

        Browsers replaying the same run share one track (held while any of them replays
        it), and the tracks held at once stay within ``budget_bytes``: one load at a time,
        and a run whose track would exceed it is refused (ValueError) until a browser goes
        back to live. Otherwise each browser (any page can open a websocket) would hold
        its own copy, some 28 MB for a 6 × 7 run of `MAX_REPLAY_ROWS` rows.

        Raises:
            KeyError: no such run.
            ValueError: the run has no samples, is still active, or its track does not fit.
        """
        with self._load_lock:
            head = stored_run_of(store, run_id)  # the run still exists and has ended
            shared = self._tracks.get(run_id)
            if shared is None:
                need = _track_bytes(head)
                held = self.held_bytes()
                if held + need > self.budget_bytes:
                    raise ValueError(
                        f"too much replayed at once: {len(self._tracks)} run(s) held "
                        f"({held / 2**20:.1f} MB); this one needs {need / 2**20:.1f} MB more "
                        f"of {self.budget_bytes / 2**20:.0f} MB. Try again when another "
                        "browser is back to live."
                    )
            with self._lock:
                cached = self._plot_cache.get(run_id)
            if cached is not None:
                run = shared if shared is not None else load_stored_run(store, run_id)
                self._tracks[run_id] = run
                return (run, *cached)
            run, layout, t, rows = load_replay(store, run_id, self.model, self.home_qpos)
            if shared is not None:
                run = shared
            self._tracks[run_id] = run
            with self._lock:
                if len(self._plot_cache) > 16:
                    self._plot_cache.clear()
                self._plot_cache[run_id] = (layout, t, rows)
            return run, layout, t, rows

    def held_bytes(self) -> int:
        """Bytes of the posture tracks browsers replay now (each shared track once)."""
        return sum(_track_bytes(r) for r in list(self._tracks.values()))

    def tick(self, now: float) -> None:
        """Advance and draw every replaying browser (view thread)."""
        with self._lock:
            sessions = list(self.sessions.values())
        for s in sessions:
            try:
                s.tick(now)
            except Exception:
                log.exception("replay: a browser's replay failed to draw")

    def stats(self, now: float | None = None) -> dict[int, float]:
        """Frame rate of each replaying browser [Hz] (client id → rate)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            sessions = list(self.sessions.values())
        return {s.client_id: s.frame_rate_hz(now) for s in sessions if s.run is not None}

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the renderer thread."""
        self.renderer.close(timeout_s)
