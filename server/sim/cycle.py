"""One control cycle: observe → Method.step → command → advance → a row and a snapshot.

:class:`Cycle` is owned by the run's thread (it holds the plant, the controller and the
feature source); the factories build those from a :class:`RunConfig`. The controller is
the :class:`core.Method` named by ``config.method`` (the paper's by default); only an
oracle method is handed the true image Jacobian.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import mujoco
import numpy as np

from core import Method, MethodSettings, Observation, StepRecord, make_method, method_class
from core.records import assemble
from core.validation import frozen
from server.sim.camera import CameraView, site_id
from server.sim.columns import FEATURE_STATUS_CODES, RowLayout
from server.sim.config import ConstantTarget, RunConfig, StepsTarget, Target, parse_feature
from server.sim.features import (
    ArucoSource,
    FeatureObservation,
    FeatureSource,
    ProjectionSource,
    VisionSource,
)
from server.sim.fiducial import MARKER_SITES, POINT_NAMES
from server.sim.live import validate_live_change
from server.sim.plant import JOINT_NAMES, Plant
from server.sim.render import HandCameraRenderer
from server.sim.types import Snapshot

__all__ = [
    "CAMERA",
    "TARGET_SITE",
    "Cycle",
    "make_controller",
    "make_feature_source",
    "method_settings",
]

CAMERA = "hand_camera"
TARGET_SITE = "target_marker"


def make_feature_source(
    config: RunConfig, *, renderer: HandCameraRenderer | None = None
) -> FeatureSource:
    """The feature source named by ``config.feature_source`` and ``config.tracker.kind``.

    Its points are ``config.feature_points`` (the template tracker: the centre only).
    ``renderer``: a hand-camera renderer of the config's image size to lend the source
    (a warm start); it stays open when the source closes.
    """
    t = config.tracker
    common: dict[str, Any] = {
        "width": config.image_width_px,
        "height": config.image_height_px,
        "noise_px": config.noise_px,
        "latency_frames": config.latency_frames,
        "seed": config.seed,
        "faults": config.camera_faults,
        "antialias": config.multisample,
        "renderer": renderer,
    }
    points = config.feature_points
    if config.feature_source == "projection":
        return ProjectionSource(CAMERA, [MARKER_SITES[p] for p in points], **common)
    if config.tracker_kind == "aruco":
        return ArucoSource(CAMERA, points, lost_threshold=t.lost_threshold, **common)
    return VisionSource(
        CAMERA,
        TARGET_SITE,
        template_size_px=t.template_size_px,
        search_margin_px=t.search_margin_px,
        lost_threshold=t.lost_threshold,
        marker_sites=[MARKER_SITES[p] for p in POINT_NAMES],
        **common,
    )


def method_settings(config: RunConfig, J0: np.ndarray | None = None) -> MethodSettings:
    """The core's settings of the run's method, from a config (units as in RunConfig).

    Args:
        config: the run configuration.
        J0: Ĵ(0) (m, n) [px/deg] measured by exploration; default ``config.J0``.

    Raises:
        ValueError: no Ĵ(0) (``config.J0`` is null and none is given).
    """
    if J0 is None:
        if config.J0 is None:
            raise ValueError("J0: none given (J0_init 'explore' measures it at the start)")
        J0 = np.array(config.J0)
    return MethodSettings(
        J0=np.asarray(J0, dtype=float),
        gain=config.gain,
        joint_ranges_deg=active_ranges(config),
        feedforward=config.feedforward,
        rho=config.rho,
        W=None if config.W_diag is None else np.diag(config.W_diag),
        estimator_mode=config.estimator,
        forgetting=config.forgetting,
        alpha=config.alpha,
        eps2=config.eps2,
        eps3=config.eps3,
        epsilon=config.epsilon,
        phi2_cap=config.phi2_cap,
        strict_limits=config.strict_limits,
        k_H_deg2=config.k_H_deg2,
        wln_cap=config.wln_cap,
    )


def make_controller(config: RunConfig, J0: np.ndarray | None = None) -> Method:
    """The core method named by ``config.method`` (the controller sees nothing else).

    Args:
        config: the run configuration.
        J0: Ĵ(0) (m, n) [px/deg] measured by exploration; default ``config.J0``.

    Raises:
        ValueError: no Ĵ(0) (``config.J0`` is null and none is given).
    """
    return make_method(config.method, method_settings(config, J0))


def active_ranges(config: RunConfig) -> list[tuple[float, float] | None]:
    """The Φ2 range of each active joint [deg] (None: no range)."""
    return [config.joint_ranges_deg.get(name) for name in config.active_joint_names]


class _Exploration:
    """The exploratory motion that measures Ĵ(0) (``J0_init.kind = 'explore'``).

    Each active joint in turn moves +δ for one period, holds for one, moves back −δ and
    holds for one. Every measured cycle records the features x and all active angles θ;
    Ĵ(0) is the least-squares fit of Δx = Ĵ Δθ over the differences between successive
    measured cycles. Using every joint's *measured* motion makes the fit immune to the
    servos' lag (a joint still moving while the next one starts) and to missing frames
    (a gap merely joins two differences). If the motions do not determine Ĵ (too many
    frames missing), the schedule is repeated, at most ``MAX_ROUNDS`` times.
    """

    MAX_ROUNDS = 3
    PATTERN = (1.0, 0.0, -1.0, 0.0)

    def __init__(self, n: int, m: int, step_deg: float) -> None:
        self.n, self.m, self.step_deg = n, m, step_deg
        self.rounds = 0
        self._i = 0
        self._x: list[np.ndarray] = []
        self._th: list[np.ndarray] = []
        self.J: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self.J is not None

    def step(self, x: np.ndarray | None, theta: np.ndarray) -> np.ndarray:
        """Record this cycle's measurement and return the displacement to send (n,) [deg].

        Raises:
            ValueError: Ĵ(0) is still undetermined after ``MAX_ROUNDS`` rounds.
        """
        if x is not None:
            self._x.append(x.copy())
            self._th.append(theta.copy())
        per_round = self.n * len(self.PATTERN)
        if self._i >= per_round:
            self.rounds += 1
            if self._fit():
                return np.zeros(self.n)
            if self.rounds >= self.MAX_ROUNDS:
                raise ValueError(
                    f"J0 exploration: Ĵ(0) undetermined after {self.rounds} rounds "
                    "(too many frames missing)"
                )
            self._i = 0
        joint, phase = divmod(self._i, len(self.PATTERN))
        self._i += 1
        u = np.zeros(self.n)
        u[joint] = self.PATTERN[phase] * self.step_deg
        return u

    def _fit(self) -> bool:
        if len(self._x) < 2:
            return False
        dx = np.diff(np.array(self._x), axis=0).T  # (m, N)
        dth = np.diff(np.array(self._th), axis=0).T  # (n, N)
        s = np.linalg.svd(dth, compute_uv=False)
        if s.size < self.n or s[-1] < 0.05 * self.step_deg:
            return False
        self.J = np.linalg.lstsq(dth.T, dx.T, rcond=None)[0].T
        return True


def target_path(target: Target, initial_px: list[float]) -> Callable[[float], np.ndarray]:
    """x_d(t) [px] as an array, the values of ``Target.value_px(t, initial_px)``.

    Every array is read-only: constant and piecewise-constant schedules give one per level
    (made once); a sine is evaluated at each t, with the same arithmetic as ``value_px``.
    """
    s = target.schedule

    def level(rel: list[float]) -> np.ndarray:
        if target.reference == "absolute":
            return frozen(np.array(rel, dtype=float))
        values = [x0 + r for x0, r in zip(initial_px, rel, strict=True)]
        return frozen(np.array(values, dtype=float))

    if isinstance(s, ConstantTarget):
        const = level(list(s.offset_px))
        return lambda t_s: const
    if isinstance(s, StepsTarget):
        times = [step.t_s for step in s.steps]
        levels = [level([0.0] * len(s.steps[0].offset_px))]
        levels += [level(list(step.offset_px)) for step in s.steps]
        # the last step with t_s + 1e-9 >= step.t_s (times are non-decreasing)
        return lambda t_s: levels[bisect.bisect_right(times, t_s + 1e-9)]
    return lambda t_s: frozen(np.array(target.value_px(t_s, initial_px), dtype=float))


def _slices(sizes: list[int]) -> list[slice]:
    """Consecutive slices of the given sizes from 0."""
    out, start = [], 0
    for size in sizes:
        out.append(slice(start, start + size))
        start += size
    return out


class SnapshotParts(NamedTuple):
    """What a cycle's :class:`Snapshot` is made of (:meth:`Cycle.snapshot`), kept until
    someone asks for it: lists the cycle never changes again and read-only arrays.

    Attributes:
        k, t_s: the cycle and its time [s].
        theta, tau, qpos: all 7 angles [deg] and torques [N·m], MuJoCo's qpos.
        x, xd: the features and their targets (m,) [px]; e: x − x_d (m floats) [px].
        observation: the feature source's observation (its points, truth and score).
        jhat, phi: Ĵ (m, n) and Φ (n, n), or None (the controller did not step).
        jtrue: the true Jacobian (m·n floats, row-major) [px/deg].
        sent: the command sent (n,) [deg]; image: the hand image, or None.
        fixed: the snapshot's fields the run fixes (config, method).
    """

    k: int
    t_s: float
    theta: list[float]
    tau: list[float]
    qpos: list[float]
    x: np.ndarray
    xd: np.ndarray
    e: list[float]
    observation: FeatureObservation
    jhat: np.ndarray | None
    jtrue: list[float]
    phi: np.ndarray | None
    sent: np.ndarray
    image: np.ndarray | None
    fixed: dict[str, Any]


class Cycle:
    """The per-cycle work, owned by the run's thread.

    Everything whose shape or value the run fixes at its start (indices, ids, the camera's
    intrinsics, the servo limits, the target's levels) is worked out once here, so
    :meth:`step` does only the cycle's arithmetic.

    Args:
        config: the run configuration (replaced by :meth:`apply`).
        plant: the MuJoCo PA10.
        controller: the core controller.
        source: the feature source (already reset).
    """

    def __init__(
        self,
        *,
        config: RunConfig,
        plant: Plant,
        controller: Method | None,
        source: FeatureSource,
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.oracle = method_class(config.method).oracle
        self.source = source
        self.layout = RowLayout.of(config)
        self.features = tuple(config.features)
        points = config.feature_points
        pairs = [parse_feature(f) for f in config.features]
        self.rows = np.array([points.index(p) for p, _ in pairs], dtype=np.intp)
        self.axes = np.array([0 if a == "u" else 1 for _, a in pairs], dtype=np.intp)
        self.sites = [MARKER_SITES[p] for p, _ in pairs]
        self.active_idx = np.array([j - 1 for j in config.active_joints], dtype=np.intp)
        self.dofs = [plant.joint_dof(j) for j in config.active_joints]
        m, n = len(self.features), len(self.active_idx)
        self.m, self.n = m, n
        self.t_s = 0.0
        self.initial_px: list[float] | None = None
        self.explore: _Exploration | None = None
        if controller is None:
            self.explore = _Exploration(n, m, config.J0_init.step_deg)
        self.missing_since_s: float | None = None
        self.explore_cycles = 0
        self.J0_measured: np.ndarray | None = None
        # fixed for the run: the camera, the Jacobian's sites and columns, the servo caps
        model = plant.model
        self._view = CameraView(model, CAMERA, config.image_width_px, config.image_height_px)
        self._site_ids = sorted({site_id(model, s) for s in self.sites})
        by_id = {sid: i for i, sid in enumerate(self._site_ids)}
        # each feature's (index into _site_ids, image axis)
        self._feature_site_axis = [
            (by_id[site_id(model, s)], axis)
            for s, axis in zip(self.sites, self.axes.tolist(), strict=True)
        ]
        self._row_axis = list(zip(self.rows.tolist(), self.axes.tolist(), strict=True))
        self._active_list = self.active_idx.tolist()
        # step's one array: x (m), the active θ, τ (n); a snapshot's: θ, τ (7), qpos, e, J
        self._buf_parts = _slices([m, n, n])
        joints = len(JOINT_NAMES)
        self._snap_parts = _slices([joints, joints, plant.model.nq, m, m * n])
        self._cols = np.asarray(self.dofs, dtype=int)
        if self._cols.size and (self._cols.min() < 0 or self._cols.max() >= model.nv):
            raise ValueError(f"dofs must lie in [0, {model.nv}), got {self.dofs}")
        self._steps = plant.steps(config.control_period_s)
        # `Plant._command` writes only the active servos: the others must stay commanded 0
        plant.data.ctrl[:] = 0.0
        self._zero_u = frozen(np.zeros(n))
        self._zero_list = [0.0] * n
        self._nan_phi = frozen(np.full((n, n), np.nan))
        self._nan_jhat = frozen(np.full((m, n), np.nan))
        self._nan_row = [math.nan] * n
        self._set_config(config)

    def _set_config(self, config: RunConfig) -> None:
        """Take ``config`` and what the cycle derives from it."""
        self.config = config
        self._period = config.control_period_s
        cap_deg = self.plant.velocity_limit_deg_s()[self.active_idx] * self._period
        self._caps_deg = ((-cap_deg).tolist(), cap_deg.tolist())  # (lower, upper) per joint
        self._lost_timeout_s = config.camera_faults.lost_timeout_s
        self._snap_fixed: dict[str, Any] = {
            "features": self.features,
            "active_joints": tuple(config.active_joints),
            "points": tuple(config.feature_points),
            "joint_ranges_deg": dict(config.joint_ranges_deg),
            "alpha": config.alpha,
            "gain": config.gain,
            "method": config.method,
            "oracle": self.oracle,
        }
        self._xd: Callable[[float], np.ndarray] | None = None  # made at the first cycle

    def apply(self, changes: Mapping[str, Any]) -> None:
        """Apply a live change (validated again against the current config).

        Raises:
            ValueError: see :func:`server.sim.live.validate_live_change`.
            core.CoreError: the controller rejects the value.
        """
        new = validate_live_change(self.config, changes)
        if self.controller is None:  # still exploring: the controller is made from `new`
            self._set_config(new)
            return
        if "gain" in changes:
            self.controller.set_gain(new.gain)
        if "alpha" in changes:
            self.controller.set_alpha(new.alpha)
        if "joint_ranges_deg" in changes:
            self.controller.set_joint_ranges(active_ranges(new))
        if "strict_limits" in changes:
            self.controller.strict_limits = new.strict_limits
        self._set_config(new)

    def _jtrue(self, d: mujoco.MjData) -> list[float]:
        """The true image Jacobian of the features (m, n) [px/deg], row-major as Python
        floats; NaN rows for a marker point behind the camera (no ground truth)."""
        per_site = self._view.jacobian_rows(d, self._site_ids, self._cols)
        nan_row = self._nan_row
        out: list[float] = []
        for s, axis in self._feature_site_axis:
            J = per_site[s]
            out += nan_row if J is None else J[axis]
        return out

    def step(
        self, k: int, row: np.ndarray, *, want_image: bool
    ) -> tuple[SnapshotParts, str | None]:
        """Run cycle ``k``: writes its sample into ``row`` (float64, the layout's width) and
        returns what its snapshot is made of (:meth:`snapshot`) and why the target was lost
        (or None).

        While the features are missing (a dropped frame, an occlusion, the tracker lost) the
        arm holds still and Ĵ is not updated; the target counts as lost only once they have
        been missing for longer than ``camera_faults.lost_timeout_s``.

        Raises:
            ValueError: the Ĵ(0) exploration failed.
        """
        plant, period = self.plant, self._period
        m, d = plant.model, plant.data
        t_s = self.t_s = k * period
        plant.begin_cycle()
        fo: FeatureObservation = self.source.observe(m, d)
        # the snapshot shares the observation's arrays: read-only before any view is taken
        # (with latency_frames > 0 a queued observation is a later cycle's control input)
        fo.points_px.setflags(write=False)
        fo.truth_px.setflags(write=False)
        if fo.image is not None:
            fo.image.setflags(write=False)
        points = fo.points_px.tolist()
        x_list = [points[r][a] for r, a in self._row_axis]
        if self.initial_px is None:
            truth = fo.truth_px.tolist()
            self.initial_px = [truth[r][a] for r, a in self._row_axis]
        xd_at = self._xd
        if xd_at is None:
            xd_at = self._xd = target_path(self.config.target, self.initial_px)
        xd = xd_at(t_s)
        xd_next = xd_at(t_s + period)
        xd_list = xd.tolist()
        e_list = [a - b for a, b in zip(x_list, xd_list, strict=True)]
        theta_list, tau_list, qpos_list = plant.state()
        jtrue_list = self._jtrue(d)
        # the controller's arrays: read-only views of one array (the snapshot shares x)
        idx = self._active_list
        buf = np.array([*x_list, *[theta_list[i] for i in idx], *[tau_list[i] for i in idx]])
        buf.setflags(write=False)
        x, theta_active, tau_active = [buf[s] for s in self._buf_parts]
        isfinite = math.isfinite
        if fo.points_px is fo.truth_px:  # measured = projected: x − x is 0, or NaN
            finite = all(isfinite(u) and isfinite(v) for u, v in points)
            track_err = 0.0 if finite else math.nan
        else:
            err = fo.points_px - fo.truth_px
            track_err = math.sqrt(float((err**2).sum(axis=1).sum()) / err.shape[0])
        measured = fo.status == "ok" and all(map(isfinite, x_list))
        status = fo.status if fo.status != "ok" or measured else "lost"
        lost: str | None = None
        rec: StepRecord | None = None
        # hold still (zero velocity) while the features are missing
        sent, sent_list = self._zero_u, self._zero_list
        if not measured:
            if self.missing_since_s is None:
                self.missing_since_s = t_s
            gap_s = t_s - self.missing_since_s + period
            if gap_s > self._lost_timeout_s + 1e-9:
                why = fo.reason or f"tracker score {fo.score:.3f}"
                lost = (
                    f"target lost at t={t_s:.3f} s: features missing for "
                    f"{gap_s:.3f} s ({why}; timeout {self._lost_timeout_s:g} s)"
                )
        else:
            self.missing_since_s = None
        if self.explore is not None:
            sent = frozen(self._explore_step(x if measured else None, theta_active))
            sent_list = sent.tolist()
        elif measured:
            obs = assemble(
                Observation,
                {
                    "features_px": x,
                    "target_px": xd,
                    "theta_deg": theta_active,
                    "tau_Nm": tau_active,
                    "period_s": period,
                    "next_target_px": xd_next,
                },
            )
            controller = self.controller
            assert controller is not None
            if self.oracle:  # ground truth goes to an oracle, and only to it
                jtrue = frozen(np.array(jtrue_list).reshape(self.m, self.n))
                rec = controller.step(obs, true_jacobian=jtrue)
            else:
                rec = controller.step(obs)
            sent, sent_list = self._sent(rec)
        jhat = self._jhat() if rec is None else rec.jhat
        self.layout.fill(
            row,
            k=k,
            t_s=t_s,
            x_px=x_list,
            xd_px=xd_list,
            e_px=e_list,
            theta_deg=theta_list,
            tau_Nm=tau_list,
            u_deg=sent_list,
            jhat=None if jhat is None else jhat.ravel().tolist(),
            jtrue=jtrue_list,
            phi=None if rec is None else rec.phi.ravel().tolist(),
            track_score=fo.score,
            track_err_px=track_err,
            feature_status=FEATURE_STATUS_CODES[status],
        )
        if jhat is not None and rec is None:
            jhat.setflags(write=False)  # the estimate's copy: the snapshot shares it
        parts = SnapshotParts(
            k,
            t_s,
            theta_list,
            tau_list,
            qpos_list,
            x,
            xd,
            e_list,
            fo,
            jhat,
            jtrue_list,
            None if rec is None else rec.phi,
            sent,
            fo.image if want_image else None,
            self._snap_fixed,
        )
        plant._command([u / period for u in sent_list])
        plant.finish_cycle(self._steps)
        return parts, lost

    def snapshot(self, parts: SnapshotParts) -> Snapshot:
        """The :class:`Snapshot` of a cycle (any thread: it reads only ``parts`` and what
        the run fixes). Every array is read-only, so no reader can write into a later
        cycle's input (the observation's, the target's and the controller's arrays are
        already)."""
        p = parts
        buf = np.array([*p.theta, *p.tau, *p.qpos, *p.e, *p.jtrue])
        buf.setflags(write=False)
        theta, tau, qpos, e, jtrue = [buf[s] for s in self._snap_parts]
        fo = p.observation
        return assemble(
            Snapshot,
            {
                "k": p.k,
                "t_s": p.t_s,
                "theta_deg": theta,
                "tau_Nm": tau,
                "qpos": qpos,
                "x_px": p.x,
                "xd_px": p.xd,
                "e_px": e,
                "tracked_xy_px": fo.points_px[0],
                "truth_xy_px": fo.truth_px[0],
                "tracked_points_px": fo.points_px,
                "truth_points_px": fo.truth_px,
                "jhat": self._nan_jhat if p.jhat is None else p.jhat,
                "jtrue": jtrue.reshape(self.m, self.n),
                "phi": self._nan_phi if p.phi is None else p.phi,
                "u_deg": p.sent,
                "track_score": fo.score,
                "image": p.image,
                **p.fixed,
            },
        )

    def _jhat(self) -> np.ndarray | None:
        """The current Ĵ (m, n) [px/deg] when not stepping (None while exploring, or for an
        oracle, which keeps no estimate)."""
        if self.controller is None:
            return None
        return self.controller.estimate

    def _explore_step(self, x: np.ndarray | None, theta_active: np.ndarray) -> np.ndarray:
        """One cycle of the Ĵ(0) exploration (the active joints' angles ``theta_active``);
        makes the controller when it is complete."""
        ex = self.explore
        assert ex is not None
        self.explore_cycles += 1
        u = ex.step(x, theta_active)
        if ex.J is not None:
            self.J0_measured = ex.J.copy()
            self.controller = make_controller(self.config, J0=ex.J)
            self.explore = None
        return u

    def _sent(self, rec: StepRecord) -> tuple[np.ndarray, list[float]]:
        """The displacement the servos can execute this period [deg] (velocity limits), as
        an array (read-only: the record's own when nothing was clipped) and as floats.

        When a limit clips the controller's u, the controller is told, so the next Ĵ
        update and Φ2's direction use the motion actually commanded.
        """
        u = rec.u_deg.tolist()
        # np.clip's values, np.minimum(np.maximum(u, −cap), cap) (a NaN stays NaN)
        sent = [
            lo if v < lo else hi if v > hi else v
            for v, lo, hi in zip(u, *self._caps_deg, strict=True)
        ]
        if sent == u:
            return rec.u_deg, sent
        assert self.controller is not None
        self.controller.replace_last_command(sent)
        return frozen(np.array(sent)), sent
