"""Pinhole model of a MuJoCo camera: ground-truth projection and image Jacobian (diagnostics)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = [
    "CameraIntrinsics",
    "CameraView",
    "camera_id",
    "image_jacobian_px_per_deg",
    "point_in_camera",
    "project_point",
    "site_id",
]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of a MuJoCo perspective camera rendered at ``width`` x ``height``.

    Pixel coordinates follow the rendered image array ``img[v, u]``: ``u``
    grows to the right (column index), ``v`` grows downward (row index), and
    pixel centres sit at integer coordinates, so the image spans
    ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``. MuJoCo's ``fovy`` is the
    full vertical field of view and pixels are square.

    Attributes:
        width: image width [px].
        height: image height [px].
        fovy_deg: full vertical field of view [deg].
    """

    width: int
    height: int
    fovy_deg: float

    def __post_init__(self) -> None:
        if self.width <= 0:
            raise ValueError(f"width must be positive, got {self.width}")
        if self.height <= 0:
            raise ValueError(f"height must be positive, got {self.height}")
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {self.fovy_deg}")

    @property
    def f_px(self) -> float:
        """Focal length [px], the same horizontally and vertically."""
        return 0.5 * self.height / math.tan(math.radians(0.5 * self.fovy_deg))

    @property
    def cx(self) -> float:
        """Principal point, column [px]."""
        return 0.5 * (self.width - 1)

    @property
    def cy(self) -> float:
        """Principal point, row [px]."""
        return 0.5 * (self.height - 1)

    @classmethod
    def from_model(
        cls, model: mujoco.MjModel, camera: str | int, width: int, height: int
    ) -> CameraIntrinsics:
        """Read a named camera's field of view from the model.

        Args:
            model: the MuJoCo model.
            camera: camera name (or id).
            width: image width [px].
            height: image height [px].

        Returns:
            The intrinsics of that camera at that resolution.

        Raises:
            ValueError: unknown camera, orthographic camera, or one defined by
                ``sensorsize``/``focal`` (not supported here).
        """
        cam = camera_id(model, camera)
        if model.cam_projection[cam] != mujoco.mjtProjection.mjPROJ_PERSPECTIVE:
            raise ValueError(f"camera {camera!r} is orthographic; a perspective camera is needed")
        if np.any(model.cam_sensorsize[cam] != 0):
            raise ValueError(f"camera {camera!r} uses sensorsize/focal; only fovy is supported")
        return cls(width=width, height=height, fovy_deg=float(model.cam_fovy[cam]))


def camera_id(model: mujoco.MjModel, camera: str | int) -> int:
    """Look up a camera id by name (an int is checked and passed through).

    Raises:
        ValueError: when the model has no such camera.
    """
    if not isinstance(camera, str):
        if not 0 <= camera < model.ncam:
            raise ValueError(f"camera id {camera} out of range [0, {model.ncam})")
        return int(camera)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam < 0:
        raise ValueError(f"camera {camera!r} not found in the model")
    return int(cam)


def site_id(model: mujoco.MjModel, site: str | int) -> int:
    """Look up a site id by name (an int is checked and passed through).

    Raises:
        ValueError: when the model has no such site.
    """
    if not isinstance(site, str):
        if not 0 <= site < model.nsite:
            raise ValueError(f"site id {site} out of range [0, {model.nsite})")
        return int(site)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"site {site!r} not found in the model")
    return int(sid)


def point_in_camera(
    model: mujoco.MjModel, data: mujoco.MjData, camera: str | int, point_world: np.ndarray
) -> np.ndarray:
    """Express a world point in the camera frame (MuJoCo convention).

    The camera frame has x to the image right, y to the image top and z
    backward: the camera looks along its -z. Uses ``data.cam_xpos`` and
    ``data.cam_xmat``, so forward kinematics must be current (``mj_forward``
    or ``mj_kinematics``; after ``mj_step`` they lag ``qpos`` by one step).

    Args:
        model: the MuJoCo model.
        data: the MuJoCo data.
        camera: camera name (or id).
        point_world: shape (3,), point in world coordinates [m].

    Returns:
        Shape (3,), the point in camera coordinates [m]; depth is ``-z``.
    """
    cam = camera_id(model, camera)
    p = np.asarray(point_world, dtype=float).reshape(3)
    rot = data.cam_xmat[cam].reshape(3, 3)
    return np.asarray(rot.T @ (p - data.cam_xpos[cam]))


def _project_cam(p_cam: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """Project a camera-frame point, shape (3,) [m], to pixels, shape (2,) [px]."""
    depth = -p_cam[2]
    if depth <= 0.0:
        raise ValueError(f"point is behind the camera (depth {depth:.4g} m)")
    return np.array([k.cx + k.f_px * p_cam[0] / depth, k.cy - k.f_px * p_cam[1] / depth])


def project_point(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str | int,
    point_world: np.ndarray,
    width: int = 320,
    height: int = 240,
) -> np.ndarray:
    """Project a world point into the named camera's image.

    Args:
        model: the MuJoCo model.
        data: the MuJoCo data (forward kinematics current).
        camera: camera name (or id).
        point_world: shape (3,), point in world coordinates [m].
        width: image width [px].
        height: image height [px].

    Returns:
        Shape (2,), ``(u, v)`` [px]: u to the right (column), v downward
        (row), pixel centres at integers (see `CameraIntrinsics`).

    Raises:
        ValueError: unknown camera, or the point is not in front of it.
    """
    k = CameraIntrinsics.from_model(model, camera, width, height)
    return _project_cam(point_in_camera(model, data, camera, point_world), k)


def image_jacobian_px_per_deg(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str | int,
    site: str | int,
    dofs: Sequence[int],
    width: int = 320,
    height: int = 240,
) -> np.ndarray:
    """Analytic Jacobian of a site's projection with respect to joint dofs.

    With ``r = p_site - c`` and ``p_cam = R^T r``, the camera-frame velocity is
    ``R^T (J_site - J_cam + [r]x Jr_cam) dq``, where ``J_site`` and ``J_cam``
    are translational Jacobians (``mj_jac``) of the site and of the camera
    point on the camera's body and ``Jr_cam`` is that body's rotational
    Jacobian; the pinhole derivative then maps it to pixels. Requires
    ``mj_forward`` (positions and ``cdof``) to be current. Exact for hinge and
    slide dofs; per degree of a hinge (slide dofs come out per 1/(180/pi) m).

    Args:
        model: the MuJoCo model.
        data: the MuJoCo data.
        camera: camera name (or id).
        site: name (or id) of the site whose projection is differentiated.
        dofs: dof indices (columns of MuJoCo's nv-wide Jacobians, e.g.
            ``model.jnt_dofadr[joint_id]``), length n.
        width: image width [px].
        height: image height [px].

    Returns:
        Shape (2, n), d(u, v)/d(theta) [px/deg].

    Raises:
        ValueError: unknown camera or site, a dof index out of range, or the
            site is not in front of the camera.
    """
    cam = camera_id(model, camera)
    sid = site_id(model, site)
    cols = np.asarray(list(dofs), dtype=int)
    if cols.size and (cols.min() < 0 or cols.max() >= model.nv):
        raise ValueError(f"dofs must lie in [0, {model.nv}), got {list(dofs)}")
    k = CameraIntrinsics.from_model(model, camera, width, height)

    c = data.cam_xpos[cam].copy()
    rot = data.cam_xmat[cam].reshape(3, 3)
    p = data.site_xpos[sid].copy()
    r = p - c
    p_cam = rot.T @ r

    jac_site = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jac_site, None, p, int(model.site_bodyid[sid]))
    jac_cam = np.zeros((3, model.nv))
    jacr_cam = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jac_cam, jacr_cam, c, int(model.cam_bodyid[cam]))
    skew_r = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    dpcam_dq = rot.T @ (jac_site - jac_cam + skew_r @ jacr_cam)

    depth = -p_cam[2]
    if depth <= 0.0:
        raise ValueError(f"site {site!r} is behind camera {camera!r} (depth {depth:.4g} m)")
    f = k.f_px
    dpi = np.array(
        [
            [f / depth, 0.0, f * p_cam[0] / depth**2],
            [0.0, -f / depth, -f * p_cam[1] / depth**2],
        ]
    )
    return np.asarray(dpi @ dpcam_dq[:, cols] * (math.pi / 180.0))


_RAD_PER_DEG = math.pi / 180.0


def _moved_by_dofs(model: mujoco.MjModel, body: int) -> bool:
    """Whether a dof of the body or of one of its ancestors moves it (its ``mj_jac`` is
    not identically zero)."""
    while body > 0:
        if model.body_dofnum[body] > 0:
            return True
        body = int(model.body_parentid[body])
    return False


class CameraView:
    """One camera of a model at one image size, for per-cycle use: ids, intrinsics and the
    Jacobians' buffers are set up once, and the arithmetic is done in Python floats (a few
    numbers per site: cheaper than numpy calls on 3-vectors).

    The projections are those of :func:`project_point`, bit for bit (the same operations in
    the same order: numpy's matrix-vector product sums in order); the image Jacobians are
    those of :func:`image_jacobian_px_per_deg` to the last bits (numpy's matrix products
    fuse each multiply-add, Python rounds the product and the sum each).

    Args:
        model: the MuJoCo model.
        camera: camera name (or id).
        width: image width [px].
        height: image height [px].

    Raises:
        ValueError: see :meth:`CameraIntrinsics.from_model`.
    """

    def __init__(self, model: mujoco.MjModel, camera: str | int, width: int, height: int) -> None:
        self.model = model
        self.camera = camera
        self.cam = camera_id(model, camera)
        self.intrinsics = CameraIntrinsics.from_model(model, camera, width, height)
        self._f = self.intrinsics.f_px
        self._cx, self._cy = self.intrinsics.cx, self.intrinsics.cy
        self._cam_body = int(model.cam_bodyid[self.cam])
        self._site_body = [int(b) for b in model.site_bodyid]
        # a site that no dof moves (the target board, a mocap body) has J_site = 0
        self._site_fixed = [not _moved_by_dofs(model, b) for b in self._site_body]
        nv = model.nv
        # mj_jac's outputs, overwritten by every call: the camera's translational and
        # rotational Jacobians (rows 0-2, 3-5), the site's translational one
        self._jac_cam = np.zeros((6, nv))
        self._jac_site = np.zeros((3, nv))

    def project(self, data: mujoco.MjData, point_world: np.ndarray) -> np.ndarray:
        """:func:`project_point` of a world point, shape (3,) [m] → ``(u, v)`` (2,) [px].

        Raises:
            ValueError: the point is not in front of the camera.
        """
        cam = self.cam
        rot = data.cam_xmat[cam].reshape(3, 3)
        p_cam = rot.T @ (point_world - data.cam_xpos[cam])
        depth = -p_cam[2]
        if depth <= 0.0:
            raise ValueError(f"point is behind the camera (depth {depth:.4g} m)")
        f = self._f
        return np.array([self._cx + f * p_cam[0] / depth, self._cy - f * p_cam[1] / depth])

    def project_sites(self, data: mujoco.MjData, sites: Sequence[int]) -> np.ndarray:
        """:meth:`project` of each site id's position, shape (p, 2) [px]; NaN for a site
        not in front of the camera."""
        cam = self.cam
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.cam_xmat[cam].tolist()
        c0, c1, c2 = data.cam_xpos[cam].tolist()
        f, cx, cy = self._f, self._cx, self._cy
        xpos = data.site_xpos
        out: list[tuple[float, float]] = []
        for sid in sites:
            p0, p1, p2 = xpos[sid].tolist()
            q0, q1, q2 = p0 - c0, p1 - c1, p2 - c2  # p_cam = Rᵀ (p − c), depth = −z
            depth = -(r02 * q0 + r12 * q1 + r22 * q2)
            if depth > 0.0:
                x = r00 * q0 + r10 * q1 + r20 * q2
                y = r01 * q0 + r11 * q1 + r21 * q2
                out.append((cx + f * x / depth, cy - f * y / depth))
            else:
                out.append((math.nan, math.nan))
        return np.array(out) if out else np.empty((0, 2))

    def jacobians(
        self, data: mujoco.MjData, sites: Sequence[int], cols: np.ndarray
    ) -> list[np.ndarray | None]:
        """:func:`image_jacobian_px_per_deg` of each site id, (2, n) [px/deg] each.

        Args:
            data: the MuJoCo data (``mj_forward`` current).
            sites: site ids.
            cols: dof indices (n), checked by the caller.

        Returns:
            One (2, n) array per site; None for a site not in front of the camera.
        """
        n = len(cols)
        return [
            None if rows is None else np.array(rows).reshape(2, n)
            for rows in self.jacobian_rows(data, sites, cols)
        ]

    def jacobian_rows(
        self, data: mujoco.MjData, sites: Sequence[int], cols: np.ndarray
    ) -> list[tuple[list[float], list[float]] | None]:
        """:meth:`jacobians` as Python floats: per site id its (du/dθ, dv/dθ) rows, n
        values each [px/deg], or None for a site not in front of the camera.

        With ``r = p − c`` and ``p_cam = Rᵀ r``: ``dp_cam/dq = Rᵀ (J_site − J_cam + [r]ₓ
        Jr_cam)`` per dof column, then the pinhole derivative (see the function).
        """
        model, cam = self.model, self.cam
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.cam_xmat[cam].tolist()
        c = data.cam_xpos[cam]
        c0, c1, c2 = c.tolist()
        jac_cam, jac_site = self._jac_cam, self._jac_site
        mujoco.mj_jac(model, data, jac_cam[:3], jac_cam[3:], c, self._cam_body)
        jc0, jc1, jc2, w0, w1, w2 = jac_cam.take(cols, 1).tolist()  # translation, rotation
        f = self._f
        xpos = data.site_xpos
        zeros = [0.0] * len(cols)
        out: list[tuple[list[float], list[float]] | None] = []
        for sid in sites:
            p = xpos[sid]
            p0, p1, p2 = p.tolist()
            q0, q1, q2 = p0 - c0, p1 - c1, p2 - c2
            px = r00 * q0 + r10 * q1 + r20 * q2
            py = r01 * q0 + r11 * q1 + r21 * q2
            depth = -(r02 * q0 + r12 * q1 + r22 * q2)
            if depth <= 0.0:
                out.append(None)
                continue
            if self._site_fixed[sid]:
                s0 = s1 = s2 = zeros
            else:
                mujoco.mj_jac(model, data, jac_site, None, p, self._site_body[sid])
                s0, s1, s2 = jac_site.take(cols, 1).tolist()
            a, bu = f / depth, f * px / depth**2  # the pinhole derivative's entries
            na, bv = -f / depth, -f * py / depth**2
            du: list[float] = []
            dv: list[float] = []
            for j in range(len(cols)):
                # v = J_site − J_cam + r × ω (the skew product), then Rᵀ v
                v0 = s0[j] - jc0[j] + (-q2 * w1[j] + q1 * w2[j])
                v1 = s1[j] - jc1[j] + (q2 * w0[j] + -q0 * w2[j])
                v2 = s2[j] - jc2[j] + (-q1 * w0[j] + q0 * w1[j])
                d0 = r00 * v0 + r10 * v1 + r20 * v2
                d1 = r01 * v0 + r11 * v1 + r21 * v2
                d2 = r02 * v0 + r12 * v1 + r22 * v2
                du.append((a * d0 + bu * d2) * _RAD_PER_DEG)
                dv.append((na * d1 + bv * d2) * _RAD_PER_DEG)
            out.append((du, dv))
        return out
