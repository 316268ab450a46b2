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


class CameraView:
    """One camera of a model at one image size, for per-cycle use: ids and intrinsics are
    looked up once, so a projection or an image Jacobian costs only its arithmetic.

    The numbers are those of :func:`project_point` and :func:`image_jacobian_px_per_deg`
    (the same operations in the same order).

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
        rot = data.cam_xmat[cam].reshape(3, 3)
        c = data.cam_xpos[cam]
        f, cx, cy = self._f, self._cx, self._cy
        out = np.empty((len(sites), 2))
        out.fill(np.nan)
        for row, sid in enumerate(sites):
            x, y, z = (rot.T @ (data.site_xpos[sid] - c)).tolist()
            depth = -z
            if depth > 0.0:
                out[row] = (cx + f * x / depth, cy - f * y / depth)
        return out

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
        model, cam = self.model, self.cam
        nv = model.nv
        c = data.cam_xpos[cam].copy()
        rot = data.cam_xmat[cam].reshape(3, 3)
        jac_cam = np.zeros((3, nv))
        jacr_cam = np.zeros((3, nv))
        mujoco.mj_jac(model, data, jac_cam, jacr_cam, c, self._cam_body)
        f = self._f
        out: list[np.ndarray | None] = []
        for sid in sites:
            p = data.site_xpos[sid].copy()
            r = p - c
            px, py, pz = (rot.T @ r).tolist()
            depth = -pz
            if depth <= 0.0:
                out.append(None)
                continue
            jac_site = np.zeros((3, nv))
            mujoco.mj_jac(model, data, jac_site, None, p, self._site_body[sid])
            r0, r1, r2 = r.tolist()
            skew_r = np.array([[0.0, -r2, r1], [r2, 0.0, -r0], [-r1, r0, 0.0]])
            dpcam_dq = rot.T @ (jac_site - jac_cam + skew_r @ jacr_cam)
            dpi = np.array(
                [
                    [f / depth, 0.0, f * px / depth**2],
                    [0.0, -f / depth, -f * py / depth**2],
                ]
            )
            out.append(dpi @ dpcam_dq[:, cols] * _RAD_PER_DEG)
        return out
