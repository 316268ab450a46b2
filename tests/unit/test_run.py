"""The control cycle on the MuJoCo PA10: convergence, pacing, live changes, failures."""

import threading
import time

import numpy as np
import pytest

import core
from server.sim import cycle as cycle_module
from server.sim import run as run_module
from server.sim.config import preset
from server.sim.run import ServoRun
from server.sim.types import Command


def quick(name: str = "case2", **overrides: object):
    base = {
        "feature_source": "projection",
        "duration_s": 6.0,
        "target": {"schedule": {"kind": "steps", "steps": [{"t_s": 0.5, "offset_px": [-30.0]}]}},
    }
    base.update(overrides)
    return preset(name, base)


def test_case2_converges_and_the_wrist_takes_the_task() -> None:
    res = ServoRun(quick("case2")).execute()
    assert res.status == "finished", res.reason
    assert res.summary.final_error_px < 0.5
    assert res.summary.settle_time_s is not None
    assert res.summary.motion_share["w1"] > 0.9
    assert res.rows.shape == (res.summary.n_samples, len(res.columns))


def test_rows_follow_the_documented_column_contract() -> None:
    res = ServoRun(quick("case1", duration_s=1.0)).execute()
    c = res.columns
    rows = res.rows
    assert c[:5] == ["k", "t_s", "x_1_px", "xd_1_px", "e_1_px"]
    np.testing.assert_allclose(rows[:, c.index("k")], np.arange(len(rows)))
    np.testing.assert_allclose(rows[:, c.index("t_s")], np.arange(len(rows)) * 0.034)
    e = rows[:, c.index("x_1_px")] - rows[:, c.index("xd_1_px")]
    np.testing.assert_allclose(rows[:, c.index("e_1_px")], e)
    # u(k) = −J#(Ĵ(k), Φ(k)) K e(k) with the row's own Ĵ and Φ
    for k in (0, 5, 20):
        J = rows[k, [c.index("Jhat_1_2"), c.index("Jhat_1_6")]].reshape(1, 2)
        Phi = rows[k, [c.index(f"Phi_{a}_{b}") for a in (2, 6) for b in (2, 6)]].reshape(2, 2)
        u = -core.weighted_pseudo_inverse(J, Phi) @ (0.05 * rows[k, [c.index("e_1_px")]])
        np.testing.assert_allclose(rows[k, [c.index("u_2_deg"), c.index("u_6_deg")]], u)
    # Ĵ(k+1) is Ĵ(k) updated with x(k+1) − x(k) and u(k)
    est = core.JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    for k in range(10):
        uk = rows[k, [c.index("u_2_deg"), c.index("u_6_deg")]]
        dx = rows[k + 1, [c.index("x_1_px")]] - rows[k, [c.index("x_1_px")]]
        J = est.update(dx, uk)
        np.testing.assert_allclose(
            rows[k + 1, [c.index("Jhat_1_2"), c.index("Jhat_1_6")]], J[0], rtol=1e-9
        )
    # the true Jacobian is negative in both joints at home (the paper's signs)
    assert rows[0, c.index("Jtrue_1_2")] < 0 and rows[0, c.index("Jtrue_1_6")] < 0


def test_the_controller_is_handed_only_its_observation(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple] = []
    original = core.ServoController.step

    def spy(self: core.ServoController, *args: object, **kwargs: object):
        seen.append((args, kwargs))
        return original(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(core.ServoController, "step", spy)
    ServoRun(quick(duration_s=0.5)).execute()
    assert seen
    for args, kwargs in seen:
        assert not kwargs and len(args) == 1
        assert type(args[0]) is core.Observation
    ctl = cycle_module.make_controller(quick())

    def walk(obj: object, depth: int = 0) -> None:
        assert "mujoco" not in type(obj).__module__, type(obj)
        if depth < 4 and hasattr(obj, "__dict__"):
            for v in vars(obj).values():
                walk(v, depth + 1)

    walk(ctl)


def test_vision_mode_tracks_within_half_a_pixel_of_the_projection() -> None:
    res = ServoRun(quick("case3", feature_source="vision", duration_s=4.0)).execute()
    assert res.status == "finished", res.reason
    assert res.summary.rms_track_err_px < 0.5


class FakeClock:
    """``time`` for the run module: ``sleep`` moves the clock on; each cycle costs ``cost_s``."""

    def __init__(self, cost_s: float) -> None:
        self.now = 1000.0
        self.cost_s = cost_s
        self.slept: list[float] = []

    def perf_counter(self) -> float:
        return self.now

    monotonic = perf_counter

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.slept.append(seconds)
        self.now += seconds


@pytest.mark.parametrize("cost_s", [0.0, 0.01, 0.05])
def test_realtime_pace_keeps_the_wall_clock(monkeypatch: pytest.MonkeyPatch, cost_s: float) -> None:
    """On a clock of its own (no verdict depends on this machine's speed): each cycle
    sleeps until its deadline; a cycle slower than the period (0.05 s > 0.034 s) runs late
    without sleeping, and the run never skips or rushes cycles to catch up."""
    clock = FakeClock(cost_s)
    monkeypatch.setattr(run_module, "time", clock)
    original = cycle_module.Cycle.step

    def costly_step(self: cycle_module.Cycle, k: int, row, *, want_image: bool):
        clock.now += clock.cost_s
        return original(self, k, row, want_image=want_image)

    monkeypatch.setattr(cycle_module.Cycle, "step", costly_step)
    cfg = quick("case2", pace="realtime", duration_s=5.0)
    res = ServoRun(cfg).execute()
    assert res.status == "finished"
    n = res.summary.n_samples
    assert n == cfg.n_cycles
    period = cfg.control_period_s
    expected_wall = max(n * period, n * cost_s)
    assert res.summary.wall_time_s == pytest.approx(expected_wall, rel=1e-9)
    assert res.summary.realtime_factor == pytest.approx(n * period / expected_wall)
    if cost_s < period:
        assert res.summary.realtime_factor == pytest.approx(1.0)  # keeps the wall clock
        assert len(clock.slept) == n  # every cycle waits for its deadline
        assert sum(clock.slept) == pytest.approx(n * (period - cost_s))
    else:
        assert clock.slept == []  # late: never sleeps


def test_realtime_pace_never_runs_ahead_of_the_wall_clock() -> None:
    """The real clock: a run paced in real time takes at least its simulated time.

    (A busy machine can only make it slower; how close it keeps to 1.0 is measured by
    ``bench/``, and the pacing itself is checked on a fake clock above.)
    """
    cfg = quick("case2", pace="realtime", duration_s=1.0)
    t0 = time.perf_counter()
    res = ServoRun(cfg).execute()
    wall = time.perf_counter() - t0
    assert res.status == "finished"
    assert wall >= res.summary.sim_time_s - 1e-3
    assert res.summary.realtime_factor <= 1.0 + 1e-3


def test_live_gain_change_is_applied_at_a_cycle_boundary_and_recorded() -> None:
    # submitted from another thread once the run is past the target step at 0.5 s (so
    # e ≠ 0 around the change), whatever the speed of the machine: it waits for cycles
    reached = {30: threading.Event(), 45: threading.Event()}

    def progress(k: int, n: int) -> None:
        for at, event in reached.items():
            if k >= at:
                event.set()

    run = ServoRun(quick("case2", pace="realtime", duration_s=60.0), progress=progress)
    worker = threading.Thread(target=lambda: setattr(run, "result", run.execute()))
    worker.start()
    assert run.started.wait(120)
    assert reached[30].wait(120)  # 30 cycles: t ≥ 1.02 s
    run.submit(Command("set", {"gain": 0.2}))
    run.submit(Command("set", {"gain": -1.0}))
    assert reached[45].wait(120)
    run.stop()
    worker.join(120)
    res = run.result  # type: ignore[attr-defined]
    assert res.status == "stopped"
    kinds = [(e.kind, e.payload) for e in res.events]
    assert ("set", {"gain": 0.2}) in kinds
    assert any(k == "rejected" and "gain" in p["error"] for k, p in kinds)
    assert run.config.gain == 0.2
    assert 1.0 < res.summary.sim_time_s < 60.0
    # the rows themselves use the new K from the event's time on: recover K from
    # u = −J#(Ĵ, Φ) K e in each row
    c, rows = res.columns, res.rows
    t_set = next(e.t_s for e in res.events if e.kind == "set")

    def gain_of(k: int) -> float:
        J = rows[k, [c.index("Jhat_1_2"), c.index("Jhat_1_6")]].reshape(1, 2)
        Phi = rows[k, [c.index(f"Phi_{a}_{b}") for a in (2, 6) for b in (2, 6)]].reshape(2, 2)
        unit = -core.weighted_pseudo_inverse(J, Phi) @ rows[k, [c.index("e_1_px")]]
        u = rows[k, [c.index("u_2_deg"), c.index("u_6_deg")]]
        return float(u @ unit / (unit @ unit))

    k_set = int(np.argmin(np.abs(rows[:, c.index("t_s")] - t_set)))
    assert rows[k_set, c.index("t_s")] == pytest.approx(t_set)
    assert gain_of(k_set - 1) == pytest.approx(0.05, rel=1e-6)
    assert gain_of(k_set) == pytest.approx(0.2, rel=1e-6)
    assert gain_of(len(rows) - 1) == pytest.approx(0.2, rel=1e-6)


def test_a_diverging_estimate_fails_the_run_cleanly_and_keeps_its_data() -> None:
    # Ĵ(0) with the wrong sign: the loop runs away until the command blows up
    res = ServoRun(quick("case1", J0=[[10.0, 1.0]], gain=0.5, duration_s=20.0)).execute()
    assert res.status == "failed"
    assert res.reason and ("target lost" in res.reason or "numerical" in res.reason)
    assert res.rows.shape[0] > 1


def test_a_lost_target_ends_the_run_with_that_reason() -> None:
    cfg = quick("case2", feature_source="vision", duration_s=3.0)
    run = ServoRun(cfg)
    worker = threading.Thread(target=lambda: setattr(run, "result", run.execute()))

    original = cycle_module.Cycle.step

    def step_then_hide(self: cycle_module.Cycle, k: int, row, *, want_image: bool):
        if k == 10:
            self.plant.set_target_position([0.0, 5.0, 0.2])  # out of view
        return original(self, k, row, want_image=want_image)

    cycle_module.Cycle.step = step_then_hide  # type: ignore[method-assign]
    try:
        worker.start()
        worker.join(120)
    finally:
        cycle_module.Cycle.step = original  # type: ignore[method-assign]
    res = run.result  # type: ignore[attr-defined]
    assert res.status == "failed"
    assert "target lost" in res.reason
    # held still for camera_faults.lost_timeout_s (1 s ≈ 29 cycles), then ended
    assert 38 <= res.rows.shape[0] <= 41


@pytest.mark.parametrize(("latency", "noise_px"), [(0, 0.0), (2, 0.0), (2, 0.5)])
def test_every_array_a_snapshot_shares_is_read_only(latency: int, noise_px: float) -> None:
    # with a latency, a snapshot's truth points are a later cycle's control input: no
    # reader of the snapshot can write into them (nor into any other array it shares)
    snaps: list = []
    cfg = quick("case2", duration_s=0.5, latency_frames=latency, noise_px=noise_px)
    res = ServoRun(cfg, on_snapshot=snaps.append, image_every=0).execute()
    assert res.status == "finished", res.reason
    assert len(snaps) == res.rows.shape[0]
    for snap in (snaps[0], snaps[len(snaps) // 2], snaps[-1]):
        arrays = {k: v for k, v in vars(snap).items() if isinstance(v, np.ndarray)}
        assert {"theta_deg", "x_px", "truth_points_px", "jhat", "u_deg"} <= arrays.keys()
        for name, arr in arrays.items():
            assert not arr.flags.writeable, name
            with pytest.raises(ValueError, match="read-only"):
                arr[...] = 0.0


def test_a_run_without_memory_for_its_rows_fails_with_a_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg = quick("case1", duration_s=1.0)
    run = ServoRun(cfg)
    width = len(run.columns)
    closed: list[bool] = []
    original_source = ServoRun._plant_and_source

    def spied(self: ServoRun, config):
        plant, source = original_source(self, config)
        close = source.close

        def close_and_record() -> None:
            closed.append(True)
            close()

        source.close = close_and_record  # type: ignore[method-assign]
        return plant, source

    empty = np.empty

    def no_memory_for_the_rows(shape, *args, **kwargs):
        if shape == (cfg.n_cycles, width):
            raise MemoryError
        return empty(shape, *args, **kwargs)

    monkeypatch.setattr(ServoRun, "_plant_and_source", spied)
    monkeypatch.setattr(run_module.np, "empty", no_memory_for_the_rows)
    res = run.execute()
    assert res.status == "failed"
    assert res.reason is not None and "not enough memory" in res.reason
    assert f"{cfg.n_cycles} cycles" in res.reason
    assert closed
    assert res.rows.shape == (0, width)


class _Record:
    """The part of a StepRecord that Cycle._sent reads."""

    def __init__(self, u_deg: np.ndarray) -> None:
        self.u_deg = u_deg


def test_the_servo_caps_clip_a_command_as_np_clip_and_tell_the_controller() -> None:
    cfg = quick("case3")
    plant = run_module.Plant(timestep_s=cfg.physics_timestep_s, active_joints=cfg.active_joints)
    source = cycle_module.make_feature_source(cfg)
    source.reset(plant.model, plant.data)
    told: list[list[float]] = []

    class Controller:
        def replace_last_command(self, sent: list[float]) -> None:
            told.append(list(sent))

    cycle = cycle_module.Cycle(config=cfg, plant=plant, controller=None, source=source)
    cycle.controller = Controller()  # type: ignore[assignment]
    cap = plant.velocity_limit_deg_s()[cycle.active_idx] * cfg.control_period_s
    for u in ([0.5 * cap[0], -0.5 * cap[1]], [3.0 * cap[0], -0.2], [-0.1, -7.0 * cap[1]]):
        u_deg = np.array(u)
        u_deg.setflags(write=False)
        sent, sent_list = cycle._sent(_Record(u_deg))  # type: ignore[arg-type]
        expected = np.minimum(np.maximum(u_deg, -cap), cap)  # np.clip's values
        np.testing.assert_array_equal(sent, expected)
        assert sent_list == expected.tolist()
        assert not sent.flags.writeable
        if np.array_equal(expected, u_deg):
            assert sent is u_deg  # nothing clipped: the record's own array
        else:
            assert told[-1] == expected.tolist()
    assert len(told) == 2
    source.close()


def _same_snapshot(a: object, b: object) -> None:
    fields_a, fields_b = vars(a), vars(b)
    assert fields_a.keys() == fields_b.keys()
    for name, value in fields_a.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, fields_b[name], err_msg=name)
            assert not value.flags.writeable, name
        else:
            assert value == fields_b[name], name


def test_a_run_without_a_snapshot_hook_makes_the_snapshot_it_is_asked_for() -> None:
    # the snapshot is made from the latest cycle when read: the one a hook is handed
    cfg = quick("case2", duration_s=0.5, noise_px=0.3, latency_frames=1)
    handed: list = []
    hooked = ServoRun(cfg, on_snapshot=handed.append, image_every=0)
    assert hooked.snapshot is None
    hooked.execute()
    seen: list = []

    def progress(k: int, n: int) -> None:
        if k in (1, 7):
            seen.append(plain.snapshot)

    plain = ServoRun(cfg, image_every=0, progress=progress)
    plain.execute()
    assert [s.k for s in seen] == [0, 6]
    _same_snapshot(seen[0], handed[0])
    _same_snapshot(seen[1], handed[6])
    last = plain.snapshot
    assert last is plain.snapshot  # made once per cycle however often it is read
    _same_snapshot(last, hooked.snapshot)
    assert last.k == len(handed) - 1


def test_on_cycle_says_which_cycles_have_an_image_and_makes_no_snapshot(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the cheap hook: (k, has image) every cycle; the snapshots are made only when read
    cfg = quick("case3", feature_source="vision", duration_s=8 * 0.034)
    handed: list = []
    ServoRun(cfg, on_snapshot=handed.append, image_every=3).execute()
    made: list[int] = []
    snapshot = cycle_module.Cycle.snapshot

    def counted(self: cycle_module.Cycle, parts: cycle_module.SnapshotParts):
        made.append(parts.k)
        return snapshot(self, parts)

    monkeypatch.setattr(cycle_module.Cycle, "snapshot", counted)
    cycles: list[tuple[int, bool]] = []
    seen: dict[int, tuple] = {}

    def on_cycle(k: int, image: bool) -> None:
        cycles.append((k, image))
        if k in (4, 6):
            seen[k] = (run.snapshot, run.image_snapshot)

    run = ServoRun(cfg, on_cycle=on_cycle, image_every=3)
    assert run.image_snapshot is None
    run.execute()
    assert cycles == [(k, k % 3 == 0) for k in range(8)]
    assert [s.image is not None for s in handed] == [image for _, image in cycles]
    latest, image = seen[4]
    assert latest.k == 4 and latest.image is None and image.k == 3
    _same_snapshot(image, handed[3])
    latest, image = seen[6]
    assert latest is image and latest.k == 6  # the latest cycle has the image: one object
    _same_snapshot(latest, handed[6])
    assert run.snapshot.k == 7 and run.image_snapshot is seen[6][1]
    assert made == [4, 3, 6, 7]  # each snapshot read, once
