"""calibrated_ibvs: classical image-based visual servo with the true Jacobian (an oracle)."""

from __future__ import annotations

from typing import ClassVar

from core.methods.least_norm import LeastNormMethod
from core.validation import FloatArray


class CalibratedIBVS(LeastNormMethod):
    """``u = J⁺ (−K e)`` with the true image Jacobian J: a calibrated controller.

    J maps joint displacements to feature changes [px/deg]: the camera's interaction
    matrix times the arm's kinematic Jacobian, which a calibrated system knows and the
    paper's uncalibrated one does not. It is handed in each step
    (``step(obs, true_jacobian=J)``), computed by the caller from its model, so this
    method is an **oracle**: a reference for what knowing J buys, not a competitor.
    No estimate is kept; joint ranges and torques play no part. With ``feedforward``,
    ``u = J⁺ (−K e + x_d(k+1) − x_d(k))``.

    Source: S. Hutchinson, G. D. Hager and P. I. Corke, "A tutorial on visual servo
    control", IEEE Trans. Robotics and Automation 12(5), 651–670, 1996; B. Espiau,
    F. Chaumette and P. Rives, "A new approach to visual servoing in robotics", IEEE
    Trans. Robotics and Automation 8(3), 313–326, 1992.

    Args: see :class:`~core.methods.least_norm.LeastNormMethod`.
    """

    name: ClassVar[str] = "calibrated_ibvs"
    title: ClassVar[str] = "calibrated IBVS (oracle: true J)"
    reference: ClassVar[str] = "Hutchinson, Hager & Corke 1996; Espiau, Chaumette & Rives 1992"
    oracle: ClassVar[bool] = True

    def _jacobian(self, x: FloatArray, true_jacobian: FloatArray | None) -> FloatArray:
        assert true_jacobian is not None  # checked by Method._true_jacobian
        return true_jacobian
