"""One control cycle: observe → ServoController.step → command → advance → a row and a snapshot.

:class:`Cycle` is owned by the run's thread (it holds the plant, the controller and the
feature source); the factories build those from a :class:`RunConfig`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from core import JacobianEstimator, Observation, ServoController, StepRecord
from server.sim.camera import image_jacobian_px_per_deg
from server.sim.columns import RowLayout
from server.sim.config import RunConfig
from server.sim.features import FeatureObservation, FeatureSource, ProjectionSource, VisionSource
from server.sim.live import validate_live_change
from server.sim.plant import Plant
from server.sim.render import HandCameraRenderer
from server.sim.types import Snapshot

__all__ = ["CAMERA", "TARGET_SITE", "Cycle", "make_controller", "make_feature_source"]

CAMERA = "hand_camera"
TARGET_SITE = "target_marker"


def make_feature_source(
    config: RunConfig, *, renderer: HandCameraRenderer | None = None
) -> FeatureSource:
    """The feature source named by ``config.feature_source``.

    ``renderer``: a hand-camera renderer of the config's image size to lend the vision
    source (a warm start); it stays open when the source closes.
    """
    common: dict[str, Any] = {
        "width": config.image_width_px,
        "height": config.image_height_px,
        "noise_px": config.noise_px,
        "latency_frames": config.latency_frames,
        "seed": config.seed,
    }
    if config.feature_source == "projection":
        return ProjectionSource(CAMERA, TARGET_SITE, **common)
    t = config.tracker
    return VisionSource(
        CAMERA,
        TARGET_SITE,
        template_size_px=t.template_size_px,
        search_margin_px=t.search_margin_px,
        lost_threshold=t.lost_threshold,
        renderer=renderer,
        **common,
    )


def make_controller(config: RunConfig) -> ServoController:
    """The core controller built from a config (the controller sees nothing else)."""
    W = None if config.W_diag is None else np.diag(config.W_diag)
    est = JacobianEstimator(
        np.array(config.J0),
        rho=config.rho,
        W=W,
        mode=config.estimator,
        forgetting=config.forgetting,
    )
    return ServoController(
        est,
        gain=config.gain,
        alpha=config.alpha,
        joint_ranges_deg=active_ranges(config),
        eps2=config.eps2,
        eps3=config.eps3,
        epsilon=config.epsilon,
        phi2_cap=config.phi2_cap,
        strict_limits=config.strict_limits,
    )


def active_ranges(config: RunConfig) -> list[tuple[float, float] | None]:
    """The Φ2 range of each active joint [deg] (None: no range)."""
    return [config.joint_ranges_deg.get(name) for name in config.active_joint_names]


class Cycle:
    """The per-cycle work, owned by the run's thread.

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
        controller: ServoController,
        source: FeatureSource,
    ) -> None:
        self.config = config
        self.plant = plant
        self.controller = controller
        self.source = source
        self.layout = RowLayout.of(config)
        self.features = tuple(config.features)
        self.axes = [0 if f == "u" else 1 for f in config.features]
        self.active_idx = [j - 1 for j in config.active_joints]
        self.dofs = [plant.joint_dof(j) for j in config.active_joints]
        self.t_s = 0.0
        self.initial_px: list[float] | None = None

    def apply(self, changes: Mapping[str, Any]) -> None:
        """Apply a live change (validated again against the current config).

        Raises:
            ValueError: see :func:`server.sim.live.validate_live_change`.
            core.CoreError: the controller rejects the value.
        """
        new = validate_live_change(self.config, changes)
        if "gain" in changes:
            self.controller.set_gain(new.gain)
        if "alpha" in changes:
            self.controller.set_alpha(new.alpha)
        if "joint_ranges_deg" in changes:
            self.controller.set_joint_ranges(active_ranges(new))
        if "strict_limits" in changes:
            self.controller.strict_limits = new.strict_limits
        self.config = new

    def step(self, k: int, *, want_image: bool) -> tuple[np.ndarray, Snapshot, str | None]:
        """Run cycle ``k``: returns its row, its snapshot, and why the target was lost (or None)."""
        cfg, plant = self.config, self.plant
        m, d = plant.model, plant.data
        self.t_s = k * cfg.control_period_s
        mujoco.mj_forward(m, d)
        fo: FeatureObservation = self.source.observe(m, d)
        x = fo.xy_px[self.axes]
        if self.initial_px is None:
            self.initial_px = [float(v) for v in fo.truth_xy_px[self.axes]]
        xd = np.array(cfg.target.value_px(self.t_s, self.initial_px))
        theta = plant.theta_deg()
        tau = plant.tau_Nm()
        try:
            jtrue = image_jacobian_px_per_deg(
                m, d, CAMERA, TARGET_SITE, self.dofs, cfg.image_width_px, cfg.image_height_px
            )[self.axes]
        except ValueError:  # the marker is behind the camera: no ground truth
            jtrue = np.full((len(self.axes), len(self.dofs)), np.nan)
        track_err = float(np.linalg.norm(fo.xy_px - fo.truth_xy_px))
        lost: str | None = None
        rec: StepRecord | None = None
        if fo.lost or not np.all(np.isfinite(x)):
            lost = (
                f"target lost at t={self.t_s:.3f} s (tracker score {fo.score:.3f}, "
                f"threshold {cfg.tracker.lost_threshold})"
            )
        else:
            obs = Observation(
                features_px=x,
                target_px=xd,
                theta_deg=theta[self.active_idx],
                tau_Nm=tau[self.active_idx],
                period_s=cfg.control_period_s,
            )
            rec = self.controller.step(obs)
        n = len(self.active_idx)
        u_sent = self._sent(rec) if rec is not None else None
        row = self.layout.encode(
            k=k,
            t_s=self.t_s,
            x_px=x,
            xd_px=xd,
            theta_deg=theta,
            tau_Nm=tau,
            u_deg=u_sent,
            jhat=rec.jhat if rec is not None else None,
            jtrue=jtrue,
            phi=rec.phi if rec is not None else None,
            track_score=fo.score,
            track_err_px=track_err,
        )
        snap = Snapshot(
            k=k,
            t_s=self.t_s,
            features=self.features,
            active_joints=tuple(cfg.active_joints),
            theta_deg=theta,
            tau_Nm=tau,
            qpos=d.qpos.copy(),
            x_px=x,
            xd_px=xd,
            e_px=x - xd,
            tracked_xy_px=fo.xy_px.copy(),
            truth_xy_px=fo.truth_xy_px.copy(),
            jhat=rec.jhat if rec is not None else np.full((len(x), n), np.nan),
            jtrue=jtrue,
            phi=rec.phi if rec is not None else np.full((n, n), np.nan),
            u_deg=u_sent if u_sent is not None else np.zeros(n),
            track_score=fo.score,
            image=fo.image if want_image else None,
            joint_ranges_deg=dict(cfg.joint_ranges_deg),
            alpha=cfg.alpha,
            gain=cfg.gain,
        )
        if u_sent is not None:
            plant.command_velocity(u_sent / cfg.control_period_s)
            plant.advance(cfg.control_period_s)
        return row, snap, lost

    def _sent(self, rec: StepRecord) -> np.ndarray:
        """The displacement the servos can execute this period [deg] (velocity limits).

        When a limit clips the controller's u, the controller is told, so the next Ĵ
        update and Φ2's direction use the motion actually commanded.
        """
        T = self.config.control_period_s
        cap = self.plant.velocity_limit_deg_s()[self.active_idx] * T
        sent = np.clip(rec.u_deg, -cap, cap)
        if not np.array_equal(sent, rec.u_deg):
            self.controller.replace_last_command(sent)
        return sent
