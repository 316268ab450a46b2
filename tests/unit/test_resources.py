"""Warm start: a reused compiled model and renderer give what fresh ones give."""

from __future__ import annotations

import numpy as np
import pytest

from server.sim.plant import Plant
from server.sim.render import HandCameraRenderer
from server.sim.resources import SimResources


def test_a_plant_on_the_reused_model_moves_exactly_like_a_fresh_one() -> None:
    res = SimResources()
    fresh = Plant(timestep_s=0.002, active_joints=(2, 6))
    for _ in range(2):  # the second plant reuses the model the first one ran on
        warm = res.plant(timestep_s=0.002, active_joints=(2, 6))
        assert warm.model is res.model
        assert warm.model.opt.timestep == 0.002
        for plant in (warm, fresh):
            plant.command_velocity([5.0, -3.0])
            plant.advance(0.1)
        np.testing.assert_array_equal(warm.data.qpos, fresh.data.qpos)
        fresh = Plant(timestep_s=0.002, active_joints=(2, 6))


@pytest.mark.parametrize("msaa", [False, True])
def test_the_kept_renderer_draws_the_same_image_as_a_new_one(msaa: bool) -> None:
    res = SimResources()
    res.warm_up("hand_camera")
    kept = res.renderer("hand_camera", 320, 240, msaa=msaa)
    assert res.renderer("hand_camera", 320, 240, msaa=msaa) is kept
    assert kept.msaa is msaa
    assert res.renderer("hand_camera", 320, 240, msaa=not msaa) is not kept
    plant = res.plant(timestep_s=0.001, active_joints=(2, 6))
    plant.command_velocity([10.0, 10.0])
    plant.advance(0.2)
    for _ in range(2):  # and again after a run's worth of frames
        with HandCameraRenderer(plant.model, "hand_camera", 320, 240, msaa=msaa) as new:
            np.testing.assert_array_equal(kept.render(plant.data), new.render(plant.data))
        plant.advance(0.2)
    res.close()


def test_an_aruco_run_renders_with_the_kept_multisampled_renderer() -> None:
    from server.sim.config import preset
    from server.sim.run import ServoRun

    res = SimResources()
    cfg = preset("arm7_point", {"pace": "fast", "duration_s": 1.2})
    assert cfg.multisample
    fresh = ServoRun(cfg).execute()
    warm = [ServoRun(cfg, resources=res).execute() for _ in range(2)]
    kept = res.renderer("hand_camera", 320, 240, msaa=True)
    assert len(res._renderers) == 1  # the runs used this one, made once
    for run in warm:
        np.testing.assert_array_equal(run.rows, fresh.rows)
    assert kept.msaa
    res.close()


def test_at_most_a_few_renderers_are_kept() -> None:
    from server.sim.resources import MAX_RENDERERS

    res = SimResources()
    sizes = [(320, 240), (160, 120), (640, 480)]
    made = [res.renderer("hand_camera", w, h) for w, h in sizes]
    assert len(res._renderers) == MAX_RENDERERS
    with pytest.raises(RuntimeError):  # the least recently used one was closed
        made[0].render(res.plant(timestep_s=0.001, active_joints=(2, 6)).data)
    assert res.renderer("hand_camera", 640, 480) is made[2]
    res.close()
