"""The methods on the PA10 model: the oracle's true Jacobian, checked on the real model."""

import math

import mujoco
import numpy as np
import pytest

from server.sim.camera import image_jacobian_px_per_deg, project_point
from server.sim.plant import Plant

CAMERA = "hand_camera"
TARGET_SITE = "target_marker"


def _fd_jacobian(plant: Plant, joints: list[int], h_deg: float = 1e-4) -> np.ndarray:
    """Central differences of the marker's pinhole projection, (2, n) [px/deg]."""
    m, d = plant.model, plant.data
    q0 = d.qpos.copy()
    cols = []
    for j in joints:
        adr = m.jnt_qposadr[m.joint(("s1", "s2", "s3", "e1", "e2", "w1", "w2")[j - 1]).id]
        uv = []
        for sign in (1.0, -1.0):
            d.qpos[:] = q0
            d.qpos[adr] += sign * math.radians(h_deg)
            mujoco.mj_forward(m, d)
            uv.append(project_point(m, d, CAMERA, d.site(TARGET_SITE).xpos.copy()))
        cols.append((uv[0] - uv[1]) / (2 * h_deg))
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    return np.stack(cols, axis=1)


@pytest.mark.parametrize(
    "offset_deg",
    [
        {},
        {2: 4.0, 6: -2.5},
        {2: -6.0, 6: 3.0},
        {1: 5.0, 2: 3.0, 3: -4.0, 4: 6.0, 5: 3.0, 6: 2.0, 7: -8.0},
    ],
)
def test_the_oracles_jacobian_is_the_derivative_of_the_projection(offset_deg: dict) -> None:
    plant = Plant(active_joints=list(range(1, 8)))
    m, d = plant.model, plant.data
    for j, off in offset_deg.items():
        adr = m.jnt_qposadr[m.joint(("s1", "s2", "s3", "e1", "e2", "w1", "w2")[j - 1]).id]
        d.qpos[adr] += math.radians(off)
    mujoco.mj_forward(m, d)
    joints = list(range(1, 8))
    dofs = [plant.joint_dof(j) for j in joints]
    J = image_jacobian_px_per_deg(m, d, CAMERA, TARGET_SITE, dofs)
    fd = _fd_jacobian(plant, joints)
    assert np.abs(J).max() > 1.0  # a real Jacobian [px/deg]
    np.testing.assert_allclose(J, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
    # the paper's two joints at home: both move the feature v up (negative), W1 ≈ 5.9 px/deg
    if not offset_deg:
        v_row = J[1, [1, 5]]
        assert v_row[0] < 0 and v_row[1] < 0
        assert v_row[1] == pytest.approx(-5.9, abs=0.3)
