"""The method of Ishida, Hosoda and Asada, pure numpy.

Estimator (eq. 3), weighted pseudo-inverse (eq. 6), the potentials Φ1, Φ2, Φ3
(eqs. 8–12) and their weighted sum (eq. 13), and the control law (eq. 7). The
controller works in pixels and degrees (docs/METHOD.md §Units) and sees only an
:class:`Observation`: never a model, a kinematic chain or a camera.
"""

from core.controller import NumericalError, Observation, ServoController, StepRecord
from core.estimator import EstimatorMode, JacobianEstimator
from core.exceptions import (
    CoreError,
    InvalidParameterError,
    JointRangeError,
    NonFiniteError,
    ShapeError,
)
from core.potentials import (
    JointRangePotential,
    ManipulabilityPotential,
    TorquePotential,
    WeightedPotential,
)
from core.pseudo_inverse import weighted_pseudo_inverse

__all__ = [
    "CoreError",
    "EstimatorMode",
    "InvalidParameterError",
    "JacobianEstimator",
    "JointRangeError",
    "JointRangePotential",
    "ManipulabilityPotential",
    "NonFiniteError",
    "NumericalError",
    "Observation",
    "ServoController",
    "ShapeError",
    "StepRecord",
    "TorquePotential",
    "WeightedPotential",
    "weighted_pseudo_inverse",
]
