"""The Plant: servos hold and follow velocity commands within their limits."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from server.sim.plant import DEFAULT_SCENE, JOINT_NAMES, MODELS_DIR, Plant, PlantError

S2, W1 = 1, 5  # 0-based indices of PA10 joints 2 and 6
HOME_DEG = np.array([0.0, 30.0, 0.0, 10.0, 0.0, 50.0, 0.0])
VEL_LIMIT_DEG_S = np.degrees([1.0, 1.0, 2.0, 2.0, 2 * np.pi, 2 * np.pi, 2 * np.pi])
TORQUE_LIMIT_NM = np.array([200.0, 200.0, 80.0, 80.0, 15.0, 15.0, 10.0])


@pytest.fixture
def plant() -> Plant:
    return Plant()


def test_paths_and_names() -> None:
    assert DEFAULT_SCENE == MODELS_DIR / "pa10" / "scene.xml"
    assert DEFAULT_SCENE.is_file()
    assert JOINT_NAMES == ("s1", "s2", "s3", "e1", "e2", "w1", "w2")


def test_reset_starts_exactly_at_home_in_equilibrium(plant: Plant) -> None:
    np.testing.assert_allclose(plant.theta_deg(), HOME_DEG, atol=1e-5)
    assert plant.time_s == 0.0
    # The servos already carry the gravity load: no acceleration at t = 0.
    np.testing.assert_allclose(plant.data.qacc, 0.0, atol=1e-6)
    np.testing.assert_allclose(plant.tau_Nm(), plant.data.qfrc_bias, atol=1e-6)


def test_every_servo_holds_home_under_gravity(plant: Plant) -> None:
    plant.command_velocity([0.0, 0.0])
    worst = 0.0
    for _ in range(50):
        plant.advance(0.1)
        worst = max(worst, float(np.max(np.abs(plant.theta_deg() - HOME_DEG))))
    assert plant.time_s == pytest.approx(5.0)
    assert worst < 0.05
    tau = plant.tau_Nm()
    assert abs(tau[S2]) >= 10.0 * abs(tau[W1])
    assert abs(tau[S2]) > 10.0  # the shoulder carries a real load
    assert plant.warnings() == {}


def test_servos_are_stiff_under_a_changed_gravity_load(plant: Plant) -> None:
    """After a 5° shoulder move the load changes; stiff servos hold the new pose.

    (The equilibrium reset makes holding *home* trivial, so this checks stiffness.)
    """
    start = plant.theta_deg()
    plant.command_velocity([5.0, 0.0])
    plant.advance(1.0)
    plant.command_velocity([0.0, 0.0])
    plant.advance(0.5)
    moved = plant.theta_deg()
    plant.advance(5.0)
    held = plant.theta_deg()
    assert moved[1] - start[1] == pytest.approx(5.0, abs=0.1)
    others = np.delete(moved - start, 1)
    assert np.abs(others).max() < 0.05  # the held joints sag by less than 0.05°
    assert np.abs(held - moved).max() < 0.05


def test_velocity_command_moves_only_the_commanded_joint(plant: Plant) -> None:
    plant.command_velocity([5.0, 0.0])
    plant.advance(1.0)
    delta = plant.theta_deg() - HOME_DEG
    assert delta[S2] == pytest.approx(5.0, abs=0.5)
    others = np.delete(delta, S2)
    assert np.max(np.abs(others)) < 0.05


def test_wrist_velocity_command(plant: Plant) -> None:
    plant.command_velocity([0.0, -3.0])
    plant.advance(1.0)
    delta = plant.theta_deg() - HOME_DEG
    assert delta[W1] == pytest.approx(-3.0, abs=0.3)
    assert np.max(np.abs(np.delete(delta, W1))) < 0.05


def test_commands_beyond_the_velocity_limit_are_clipped(plant: Plant) -> None:
    np.testing.assert_allclose(plant.velocity_limit_deg_s(), VEL_LIMIT_DEG_S, rtol=1e-5)
    plant.command_velocity([1e6, -1e6])
    ctrl_deg_s = np.degrees(plant.data.ctrl[[S2, W1]])
    np.testing.assert_allclose(ctrl_deg_s, [VEL_LIMIT_DEG_S[S2], -VEL_LIMIT_DEG_S[W1]], rtol=1e-5)
    plant.advance(0.3)
    before = plant.theta_deg()
    plant.advance(0.05)
    speed = (plant.theta_deg() - before) / 0.05
    assert speed[S2] == pytest.approx(VEL_LIMIT_DEG_S[S2], rel=0.02)
    assert speed[W1] == pytest.approx(-VEL_LIMIT_DEG_S[W1], rel=0.02)


def test_inactive_joints_get_zero_command() -> None:
    plant = Plant(active_joints=(6,))
    plant.command_velocity([10.0])
    ctrl = plant.data.ctrl.copy()
    assert ctrl[W1] == pytest.approx(np.radians(10.0))
    assert np.count_nonzero(ctrl) == 1


def test_torque_stays_within_forcerange() -> None:
    np.testing.assert_allclose(Plant().torque_limit_Nm(), TORQUE_LIMIT_NM)
    plant = Plant(active_joints=range(1, 8))
    peak = np.zeros(7)
    for sign in (1.0, -1.0):
        plant.reset()
        plant.command_velocity(sign * VEL_LIMIT_DEG_S)
        for _ in range(300):
            plant.advance(0.001)
            peak = np.maximum(peak, np.abs(plant.tau_Nm()))
    assert np.all(peak <= TORQUE_LIMIT_NM + 1e-9)
    assert np.any(peak >= TORQUE_LIMIT_NM - 1e-9)  # some servo did saturate


def test_unknown_joint_raises() -> None:
    with pytest.raises(PlantError, match=r"active_joints.*9"):
        Plant(active_joints=(2, 9))
    with pytest.raises(PlantError, match="active_joints"):
        Plant(active_joints=(0,))
    with pytest.raises(PlantError, match="active_joints"):
        Plant(active_joints=(2, 2))
    with pytest.raises(PlantError, match="active_joints"):
        Plant(active_joints=())


def test_bad_commands_raise(plant: Plant) -> None:
    with pytest.raises(PlantError, match="qdot_deg_s"):
        plant.command_velocity([np.nan, 0.0])
    with pytest.raises(PlantError, match="qdot_deg_s"):
        plant.command_velocity([np.inf, 0.0])
    with pytest.raises(PlantError, match="qdot_deg_s"):
        plant.command_velocity([1.0, 2.0, 3.0])
    with pytest.raises(PlantError, match="duration_s"):
        plant.advance(float("nan"))
    with pytest.raises(PlantError, match="keyframe"):
        plant.reset("nowhere")
    with pytest.raises(PlantError, match="joint"):
        plant.joint_dof(8)
    assert isinstance(PlantError("x"), ValueError)


def test_bad_construction_raises(tmp_path) -> None:
    with pytest.raises(PlantError, match="scene"):
        Plant(tmp_path / "missing.xml")
    with pytest.raises(PlantError, match="timestep_s"):
        Plant(timestep_s=0.0)
    with pytest.raises(PlantError, match="keyframe"):
        Plant(keyframe="nowhere")


def test_advance_rounds_to_whole_steps(plant: Plant) -> None:
    plant.advance(0.0304)
    assert plant.time_s == pytest.approx(0.030)
    plant.advance(0.0)  # at least one step
    assert plant.time_s == pytest.approx(0.031)
    slow = Plant(timestep_s=0.002)
    assert slow.model.opt.timestep == 0.002
    slow.advance(0.034)
    assert slow.time_s == pytest.approx(0.034)


def test_joint_ranges_and_dofs(plant: Plant) -> None:
    ranges = plant.joint_range_deg()
    assert ranges.shape == (7, 2)
    np.testing.assert_allclose(ranges[:, 1], [177, 94, 174, 137, 255, 165, 255], atol=1e-3)
    np.testing.assert_allclose(ranges[:, 0], -ranges[:, 1])
    for joint, name in enumerate(JOINT_NAMES, start=1):
        assert plant.joint_dof(joint) == plant.model.joint(name).dofadr[0]


def test_set_target_position_moves_the_marker(plant: Plant) -> None:
    site = plant.data.site("target_marker")
    before = site.xpos.copy()
    plant.set_target_position(plant.data.mocap_pos[0] + [0.0, 0.0, 0.05])
    np.testing.assert_allclose(site.xpos - before, [0.0, 0.0, 0.05], atol=1e-12)
    with pytest.raises(PlantError, match="xyz_m"):
        plant.set_target_position([0.0, np.nan, 0.0])
    with pytest.raises(PlantError, match="xyz_m"):
        plant.set_target_position([0.0, 0.0])


def test_shoulder_jacobian_sign() -> None:
    """A positive S2 velocity tilts the arm forward (the camera moves toward +x and down)."""
    plant = Plant()
    cam = plant.model.camera("hand_camera").id
    before = plant.data.cam_xpos[cam].copy()
    plant.command_velocity([10.0, 0.0])
    plant.advance(0.5)
    mujoco.mj_forward(plant.model, plant.data)
    moved = plant.data.cam_xpos[cam] - before
    assert moved[0] > 0.0 and moved[2] < 0.0


def test_warnings_reports_nonzero_counters(plant: Plant) -> None:
    assert plant.warnings() == {}
    plant.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 2
    assert plant.warnings() == {"mjWARN_BADQACC": 2}
    plant.reset()
    assert plant.warnings() == {}


def test_a_cycle_s_begin_and_finish_give_the_numbers_of_mj_forward_and_mj_step() -> None:
    # the cycle reads the state after begin_cycle (mj_step1 + mj_fwdActuation) and steps
    # with finish_cycle (mj_step2 + mj_step): bit for bit what mj_forward, a command and
    # mj_step give, including the torques read before the command
    ref, fast = Plant(active_joints=(2, 4, 6)), Plant(active_joints=(2, 4, 6))
    commands = [[3.0, -70.0, 400.0], [-2.0, 1.5, -500.0], [0.0, 0.0, 0.0]]  # some beyond the caps
    for qdot in commands * 3:
        mujoco.mj_forward(ref.model, ref.data)
        want = ref.state()
        ref.command_velocity(qdot)
        mujoco.mj_step(ref.model, ref.data, nstep=34)
        fast.begin_cycle()
        got = fast.state()
        fast._command(qdot)
        fast.finish_cycle(34)
        assert got == want
        assert fast.data.ctrl.tolist() == ref.data.ctrl.tolist()
        for name in ("qpos", "qvel", "act", "qacc_warmstart"):
            np.testing.assert_array_equal(getattr(fast.data, name), getattr(ref.data, name))
        assert fast.data.time == ref.data.time
    assert fast.warnings() == ref.warnings() == {}
    fast.begin_cycle()
    fast.finish_cycle(1)  # one step: mj_step2 alone
    assert fast.data.time == pytest.approx(ref.data.time + 0.001)


def test_the_state_as_floats_is_theta_tau_and_qpos(plant: Plant) -> None:
    plant.command_velocity([4.0, -6.0])
    plant.advance(0.3)
    theta, tau, qpos = plant.state()
    assert theta == plant.theta_deg().tolist()
    assert tau == plant.tau_Nm().tolist()
    assert qpos == plant.data.qpos.tolist()
