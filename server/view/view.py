"""The live view: a viser server and its own thread that follows the live run at ~60 Hz.

The view only reads ``manager.snapshot()``; it never steps a simulation and the
run loop never waits on it. It draws with its own MjModel/MjData (forward
kinematics of ``Snapshot.qpos``), never the run's.

While no browser is connected (``server.get_clients()`` is empty) the thread only
follows the run (the run shown, its status, the plotted history) and draws nothing: no
poses, hand image, plots, Ĵ table or control-panel state. A browser that connects
(``on_client_connect``) gets the current pose, image, plots, table and panel on the next
tick.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from server.hosts import HostAllowList
from server.settings import is_loopback
from server.sim.config import RunConfig
from server.sim.plant import DEFAULT_SCENE
from server.sim.run import CAMERA, Snapshot
from server.sim.types import ACTIVE_STATUSES, RunStatus
from server.view.decor import frame_view
from server.view.geoms import body_poses
from server.view.guard import (
    MAX_VIEW_CONNECTIONS,
    HandshakeGate,
    MessageFilter,
    ViewAccess,
    install_message_filter,
)
from server.view.gui import ControlPanel
from server.view.images import ImagePoint, annotate, image_points, placeholder_image
from server.view.jacobian import JacobianPanel
from server.view.lock import ControlLock
from server.view.plots import History, LivePlots, PlotLayout
from server.view.protocol import RunManagerLike
from server.view.replay import ReplayDesk
from server.view.runs import ENDED, PAUSED, RunCatalog, RunState
from server.view.scene import ArmScene, MarkInput, ray_points
from server.view.server import ViewError, start_viser
from server.view.stored import ReplayStore

__all__ = ["LiveView", "RateMeter", "ViewSettings", "create_live_view"]

log = logging.getLogger(__name__)

RATE_WINDOW_S = 5.0
"""Window of the measured stream rates [s]."""
REPLAY_NOTE = (
    "_Replay a stored run in this browser: pick it, press **Replay this run**, then play, "
    "change the speed or drag the timeline (simulated time; marks: the run's events). "
    "Only this browser's arm, marks and image follow the replay; the live run and the "
    "other browsers go on. **Back to live** ends it._"
)
PLOTS_WIDTH_PX = 400
"""Width of the plots panel docked left [px]."""
CONTROLS_WIDTH_PX = 380
"""Width of the control panel docked right [px]."""
VIEW_DIRECTION = (-0.6, -1.0, 0.45)
"""Default camera: direction from the scene to the camera (behind left of the robot, above)."""
VIEW_FOV_RAD = float(np.radians(45.0))
"""Default camera's vertical field of view [rad] (viser's own 75° distorts the arm)."""
VIEW_ASPECT = 0.6
"""Width / height of the 3-D view the framing assumes: what the two docked panels leave of a
1280 × 800 window (a wider window frames the scene with room to spare) [-]."""
VIEW_FILL = 0.92
"""Largest share of the canvas' half-width and half-height the framed scene takes [-]."""


@dataclass(frozen=True)
class ViewSettings:
    """Settings of the live view.

    Attributes:
        host: address viser binds to.
        port: viser's TCP port (pinned; 0 = any free port, for tests).
        rate_hz: how often the view thread looks for a new snapshot [Hz]; each new
            snapshot is drawn in one atomic pose update (at most one per control cycle).
        image_hz: most image-panel updates per second [Hz].
        plot_hz: plot refreshes per second [Hz].
        gui_hz: control-panel refreshes per second [Hz].
        window_s: plotted history [s of simulated time].
        allow_remote: allow a non-loopback host without a token (then anyone reaching the
            view controls runs); with a token a non-loopback host is allowed.
        allowed_hosts: extra ``Host`` names answered besides loopback and ``host``.
        origins: extra websocket ``Origin`` values allowed besides the page's own.
        token: the API token; when set the controls are read-only in each browser until it
            is unlocked there with this token.
        read_token: the server wants the token for reads too: a locked browser then
            cannot replay stored runs either (the live run stays visible to all).
        max_connections: connections the view's port holds at once (`MAX_VIEW_CONNECTIONS`);
            a websocket beyond them is refused with 503.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    rate_hz: float = 60.0
    image_hz: float = 15.0
    plot_hz: float = 5.0
    gui_hz: float = 10.0
    window_s: float = 30.0
    allow_remote: bool = False
    allowed_hosts: tuple[str, ...] = ()
    origins: tuple[str, ...] = ()
    token: str | None = field(default=None, repr=False)
    read_token: bool = False
    max_connections: int = MAX_VIEW_CONNECTIONS

    @classmethod
    def from_settings(cls, settings: Any) -> ViewSettings:
        """From the app settings: ``view_host``/``view_port`` (or ``viser_host``/``viser_port``)."""
        if isinstance(settings, ViewSettings):
            return settings
        host = getattr(settings, "view_host", None) or getattr(settings, "viser_host", None)
        port = getattr(settings, "view_port", None)
        if port is None:
            port = getattr(settings, "viser_port", None)
        token = getattr(settings, "token", None)
        if token is not None and hasattr(token, "get_secret_value"):
            token = token.get_secret_value()
        return cls(
            host=str(host or cls.host),
            port=int(cls.port if port is None else port),
            allow_remote=bool(getattr(settings, "allow_remote_without_token", False)),
            allowed_hosts=tuple(getattr(settings, "allowed_hosts", ()) or ()),
            origins=tuple(getattr(settings, "view_origins", ()) or ()),
            token=str(token) if token else None,
            read_token=bool(getattr(settings, "read_token", False)),
        )


class RateMeter:
    """Events (or amounts, e.g. bytes) per second over a sliding window.

    Args:
        window_s: averaging window [s].
    """

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._times: deque[tuple[float, float]] = deque()
        self._lock = threading.Lock()

    def tick(self, now: float, amount: float = 1.0) -> None:
        """Count one event (of ``amount``) at time ``now`` [s]."""
        with self._lock:
            self._times.append((now, float(amount)))
            self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and self._times[0][0] < now - self.window_s:
            self._times.popleft()

    def rate_hz(self, now: float) -> float:
        """Events (amount) per second in the window ending at ``now`` [Hz] (any thread)."""
        with self._lock:
            self._trim(now)
            return sum(a for _, a in self._times) / self.window_s


def no_image_text(config: RunConfig | None) -> str:
    """What the hand-camera panel says before (or instead of) a run's first image."""
    if config is not None and config.feature_source == "projection":
        return "projection: no image"  # the exact projection renders nothing
    return "waiting for an image"


class LiveView:
    """The viser live view of the run manager's live run.

    Args:
        manager: the run manager (``server.manager.RunManager``).
        settings: `ViewSettings`, or the app settings (see `ViewSettings.from_settings`).

    Raises:
        ViewPortInUse: the port is taken.
        ViewError: a non-loopback host with neither a token nor ``allow_remote``.
    """

    def __init__(self, manager: RunManagerLike, settings: Any = None) -> None:
        cfg = ViewSettings.from_settings(settings) if settings is not None else ViewSettings()
        if not is_loopback(cfg.host) and not cfg.allow_remote and cfg.token is None:
            raise ViewError(
                f"refusing to serve the live view on {cfg.host!r} without a token: anyone "
                "reaching it would control runs (it has no authentication but the token lock, "
                "and no transport security); set a token, bind to 127.0.0.1, or allow remote "
                "access explicitly"
            )
        self.settings = cfg
        self._manager = manager
        self.gate = HandshakeGate(
            HostAllowList(cfg.host, cfg.allowed_hosts), cfg.origins, cfg.max_connections
        )
        self.access = ViewAccess(cfg.token)
        self.server = start_viser(cfg.host, cfg.port, self.gate)
        try:
            self.lock = ControlLock(self.server, self.access)
            self.message_filter = MessageFilter(self.server, self.access, self.lock.refused)
            install_message_filter(self.server, self.message_filter)
            self._setup()
        except Exception:
            self.server.stop()
            raise
        self.server.on_client_connect(lambda _client: self._catch_up.set())
        self.gate.accepting = True  # browsers connect from now on
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="pa10-live-view", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The TCP port viser listens on."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """Address of the view."""
        return f"http://{self.settings.host}:{self.port}"

    # --- set-up --------------------------------------------------------------------
    def _setup(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(DEFAULT_SCENE))
        self.data = mujoco.MjData(self.model)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        self._home_qpos = self.model.key_qpos[key].copy() if key >= 0 else self.model.qpos0.copy()
        server, gui = self.server, self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        server.scene.set_up_direction("+z")
        self.scene = ArmScene(server, self.model, camera=CAMERA)
        self._frame_camera()
        self._image_wh = (320, 240)
        self.image = gui.add_image(
            placeholder_image(*self._image_wh),
            label="Hand camera (legend at its foot): tracked, desired and error [px]",
            format="jpeg",
            jpeg_quality=85,
        )
        self.stream_md = gui.add_markdown("")
        self._reset_requested = threading.Event()
        self.catalog = RunCatalog(self._manager)
        self._manager.subscribe(self.catalog.on_status)
        self.panel = ControlPanel(
            gui, self._manager, self.catalog, on_reset=self._reset_requested.set
        )
        panel = gui.add_panel()
        with panel.add_tab("Live plots") as tab:
            gui.add_markdown(
                f"_x axis: simulated time [s], the last {self.settings.window_s:g} s._"
            )
            self.jacobian = JacobianPanel(gui)
        with panel.add_tab("Replay") as replay_tab:
            gui.add_markdown(REPLAY_NOTE)
        panel.dock_left()
        panel.set_width(PLOTS_WIDTH_PX)
        gui.main_panel.dock_right()  # the 3-D canvas is what the two docked panels leave
        gui.main_panel.set_width(CONTROLS_WIDTH_PX)
        self.plots = LivePlots(gui, tab)
        self.replay = ReplayDesk(
            server,
            replay_tab,
            self.model,
            self.data,
            self.scene.layout,
            store=self._replay_store,
            home_qpos=self._home_qpos,
            may_read=self._may_read_store,
        )
        self.history = History(self.settings.window_s)
        self._followed: str | None = None
        self._dismissed: set[str] = set()
        self._last_snap: Snapshot | None = None
        self._last_image_snap: Snapshot | None = None
        self._posed: tuple[Any, ...] | None = None
        """What the last pose drawn was made of (the same again is not drawn)."""
        self._catch_up = threading.Event()
        """Set when a browser connects: draw everything on the next tick."""
        self.watched = False
        """Whether a browser was connected at the last tick (else nothing is drawn)."""
        self._state = RunState()
        self.pose_rate = RateMeter(RATE_WINDOW_S)
        self.image_rate = RateMeter(RATE_WINDOW_S)
        self.frame_rate = RateMeter(RATE_WINDOW_S)
        self.snapshot_rate = RateMeter(RATE_WINDOW_S)
        self.plot_bytes = RateMeter(RATE_WINDOW_S)
        self.image_points: list[ImagePoint] = []
        """The points drawn on the hand image last sent (names, tracked and desired [px])."""
        self._next = {"image": 0.0, "plot": 0.0, "gui": 0.0, "stats": 0.0}
        self.cpu_pct = 0.0
        """CPU time of the view thread over the last second [% of one core]."""
        self._cpu_mark = (time.monotonic(), 0.0)
        self._home_marks = MarkInput(
            theta_deg=np.degrees(self._home_qpos[:7]), active_joints=(), task_ranges_deg={}
        )
        self._show_pose(self._home_qpos)

    def _frame_camera(self) -> None:
        """Default camera: framing the arm at home, the hand camera and the board.

        From the robot's back left, above: the pitch joints S2, E1, W1 move the arm across
        the view and the board's marker faces the viewer at an angle.
        """
        server = self.server
        poses = body_poses(self.model, self.data, self._home_qpos)
        server.initial_camera.fov = VIEW_FOV_RAD
        position, look_at = frame_view(
            self.scene.framing_points(poses),
            VIEW_DIRECTION,
            fov_y_rad=VIEW_FOV_RAD,
            aspect=VIEW_ASPECT,
            fill=VIEW_FILL,
        )
        server.initial_camera.position = position
        server.initial_camera.look_at = look_at
        server.initial_camera.up = (0.0, 0.0, 1.0)

    # --- the thread ----------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.settings.rate_hz
        deadline = time.monotonic()
        errors = 0
        while not self._stop.is_set():
            try:
                self._tick(time.monotonic())
            except Exception:  # the view must outlive any bad snapshot or GUI error
                errors += 1
                if errors <= 5 or errors % 100 == 0:
                    log.exception("live view tick failed (%d so far)", errors)
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # far behind (a VM stall): do not try to catch up
                deadline = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    def _due(self, what: str, now: float, hz: float) -> bool:
        if now < self._next[what]:
            return False
        self._next[what] = max(self._next[what] + 1.0 / hz, now - 0.5 / hz)
        return True

    def _tick(self, now: float) -> None:
        if self._reset_requested.is_set():
            self._reset_requested.clear()
            self._do_reset()
        state = self._follow(now)
        snap = state.snapshot
        fresh = snap is not None and snap is not self._last_snap
        if fresh:
            assert snap is not None
            self.snapshot_rate.tick(now)
            self._last_snap = snap
            layout = PlotLayout.of(snap)
            if self.plots.layout != layout:
                self.history.clear()
                self.plots.ensure(layout)
            self.history.append(snap.t_s, layout.row(snap))
        # Drawing is for browsers: with none connected, nothing is posed, annotated,
        # encoded or sent (nor is the panel synced); one that connects gets it all on
        # this tick (`_catch_up`).
        self.watched = bool(self.server.get_clients())
        catch_up = self.watched and self._catch_up.is_set()
        if catch_up:
            self._catch_up.clear()
        if self.watched:
            self._draw(state, now, pose=fresh or catch_up, catch_up=catch_up)
        self.panel.flush(now)
        if self.watched and (self._due("gui", now, self.settings.gui_hz) or catch_up):
            self.panel.sync(state)
        self.replay.tick(now)
        if self._due("stats", now, 1.0) or catch_up:
            self._show_stats(now)
        self.frame_rate.tick(now)

    def _draw(self, state: RunState, now: float, *, pose: bool, catch_up: bool) -> None:
        """Pose (with ``pose``: a new snapshot), hand image, Ĵ table and plots of the
        followed run (for connected browsers).

        With ``catch_up`` (a browser just connected) the table and the plots are sent now
        rather than at their next due time, and the image even when the run has ended.
        """
        snap = state.snapshot
        if snap is not None:
            if pose:
                self._pose_of(snap, state)
            self.jacobian.show(
                snap.features,
                snap.active_joints,
                snap.jhat,
                snap.jtrue,
                t_s=snap.t_s,
                now=None if catch_up else now,
            )
        self._show_image(state, now, catch_up=catch_up)
        plot_hz = self.plots.rate_hz(self.settings.plot_hz)
        if (self._due("plot", now, plot_hz) or catch_up) and len(self.history):
            self.plots.update(self.history)
            self.plot_bytes.tick(now, self.plots.last_bytes)

    def _follow(self, now: float) -> RunState:
        """Pick the run to show (the live one; else the last one shown) and its status."""
        m = self._manager
        live = m.live_run_id()
        run_id = live if live is not None and live not in self._dismissed else self._followed
        changed = run_id != self._followed
        if changed:
            self._followed = run_id
            self._last_snap = self._last_image_snap = None
            self.history.clear()
            self.jacobian.clear()
            self.image_points = []
        if run_id is None:
            self._state = RunState()
            return self._state
        snap = m.snapshot(run_id) or self._last_snap
        preset, config = self.catalog.lookup(run_id)
        config = m.current_config(run_id) or config
        if changed:  # never the last run's picture under this one
            self.image.image = placeholder_image(*self._image_wh, text=no_image_text(config))
        try:
            active = m.is_active(run_id)
        except Exception:  # unknown to the manager (deleted): show it as ended
            active = False
        if not active:
            status = self.catalog.status(run_id) or ENDED
            if status in ACTIVE_STATUSES:
                status = ENDED
        elif snap is None:
            status = RunStatus.QUEUED
        else:
            status = PAUSED if m.is_paused(run_id) else RunStatus.RUNNING
        self._state = RunState(run_id, status, snap, config, preset)
        return self._state

    def _do_reset(self) -> None:
        """Reset (asked by the panel): restore the preset's values and stop the run shown if
        it is live, let go of it, clear the plots and show home.

        Done here, at the start of a tick, with the state the last tick showed: the run the
        browsers saw is the one stopped (the panel's copy of the state is synced only at
        the GUI rate, so it may not know that run yet), and no state of that run reaches
        the panel after its values were restored (a tick's `panel.sync` of a state made
        before the click would have put the run's α, K and target back).
        """
        self.panel.reset_to_preset(self._state)
        if self._followed is not None:
            self._dismissed.add(self._followed)
        self._followed = None
        self._last_snap = self._last_image_snap = None
        self.history.clear()
        self.plots.update(self.history)
        self.jacobian.clear()
        self.image_points = []
        self._show_pose(self._home_qpos)
        self.image.image = placeholder_image(*self._image_wh)

    # --- drawing -------------------------------------------------------------------
    def _marks_of(self, snap: Snapshot, state: RunState) -> MarkInput:
        """The joint marks and image rays of a snapshot (a ray to every tracked point)."""
        tracked, desired = ray_points(image_points(snap))
        cfg = state.config
        wh = (cfg.image_width_px, cfg.image_height_px) if cfg is not None else self._image_wh
        return MarkInput(
            theta_deg=np.asarray(snap.theta_deg, dtype=float),
            active_joints=tuple(int(j) for j in snap.active_joints),
            task_ranges_deg=dict(snap.joint_ranges_deg),
            tracked_uv_px=tracked,
            desired_uv_px=desired,
            image_wh_px=(int(wh[0]), int(wh[1])),
        )

    def _pose_of(self, snap: Snapshot, state: RunState) -> None:
        """Draw a snapshot's pose and marks unless they are the ones drawn last."""
        marks = self._marks_of(snap, state)
        key = (
            np.asarray(snap.qpos, dtype=float).tobytes(),
            marks.theta_deg.tobytes(),
            marks.active_joints,
            tuple(sorted(marks.task_ranges_deg.items())),
            None if marks.tracked_uv_px is None else np.asarray(marks.tracked_uv_px).tobytes(),
            None if marks.desired_uv_px is None else np.asarray(marks.desired_uv_px).tobytes(),
            marks.image_wh_px,
        )
        if key != self._posed:
            self._show_pose(snap.qpos, marks)
            self._posed = key

    def _show_pose(self, qpos: np.ndarray, marks: MarkInput | None = None) -> None:
        self._posed = None  # whatever is drawn now, the next snapshot's pose is drawn
        poses = body_poses(self.model, self.data, qpos)
        with self.server.atomic():  # one atomic update per frame
            sent = self.scene.set_poses(poses)
            self.scene.show_marks(poses, marks or self._home_marks)
        if sent:
            self.pose_rate.tick(time.monotonic())

    def _show_image(self, state: RunState, now: float, *, catch_up: bool = False) -> None:
        """The newest hand image with its own snapshot's points (so they match the picture).

        Annotated and encoded only when a new image snapshot arrived, at most `image_hz`
        times a second; with ``catch_up`` at once, and also for a run that has ended (a
        browser that connects after the end gets the last image).
        """
        if state.run_id is None or not (state.live or catch_up):
            return
        snap = self._manager.image_snapshot(state.run_id)
        if snap is None or snap.image is None or snap is self._last_image_snap:
            return
        if not self._due("image", now, self.settings.image_hz) and not catch_up:
            return
        self._last_image_snap = snap
        image = np.asarray(snap.image)
        self.image.image = annotate(image, snap, snap.feature_axes)
        self.image_points = image_points(snap)
        self.scene.set_camera_image(image)
        self.image_rate.tick(now)

    def _show_stats(self, now: float) -> None:
        cpu = time.thread_time()  # of the view thread
        if now > self._cpu_mark[0]:
            self.cpu_pct = 100.0 * (cpu - self._cpu_mark[1]) / (now - self._cpu_mark[0])
        self._cpu_mark = (now, cpu)
        if not self.watched:
            return
        s = self.stats(now)
        text = (
            f"<sub>stream: poses {s['poses_hz']:.1f} Hz · image {s['image_hz']:.1f} Hz · "
            f"snapshots {s['snapshots_hz']:.1f} Hz · plots {s['plot_kB_s']:.0f} kB/s · "
            f"view loop {s['loop_hz']:.1f} Hz, "
            f"{s['view_cpu_pct']:.0f}% CPU · {s['clients']:.0f} browser(s)</sub>"
        )
        if self.stream_md.content != text:
            self.stream_md.content = text

    def stats(self, now: float | None = None) -> dict[str, float]:
        """Rates over the last `RATE_WINDOW_S` [Hz], the plot data sent to each browser
        [kB/s], the view thread's CPU [%], browsers [-]."""
        now = time.monotonic() if now is None else now
        return {
            "poses_hz": self.pose_rate.rate_hz(now),
            "image_hz": self.image_rate.rate_hz(now),
            "snapshots_hz": self.snapshot_rate.rate_hz(now),
            "plot_kB_s": self.plot_bytes.rate_hz(now) / 1000.0,
            "loop_hz": self.frame_rate.rate_hz(now),
            "view_cpu_pct": self.cpu_pct,
            "clients": float(len(self.server.get_clients())),
            "replays": float(len(replays := self.replay.stats(now))),
            "replay_fps_min": min(replays.values(), default=0.0),
        }

    @property
    def state(self) -> RunState:
        """The followed run as last shown."""
        return self._state

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the view thread, the replay renderer and the viser server (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
        self.replay.close(timeout_s)
        self.server.stop()

    def _may_read_store(self, client_id: int) -> bool:
        """Whether a browser may replay stored runs (with ``read_token``: once unlocked)."""
        return not (self.settings.read_token and self.access.locked(client_id))

    def _replay_store(self) -> ReplayStore | None:
        """The run store replays read (the manager's), or None."""
        store = getattr(self._manager, "store", None)
        needed = ("get_run", "list_runs", "samples", "events")
        return store if all(callable(getattr(store, n, None)) for n in needed) else None


def create_live_view(manager: RunManagerLike, settings: Any = None) -> LiveView:
    """The app's ``view_factory``: a started `LiveView` of ``manager``.

    Args:
        manager: the run manager.
        settings: the app settings (``view_host``, ``view_port``,
            ``allow_remote_without_token``) or a `ViewSettings`.
    """
    return LiveView(manager, settings)
