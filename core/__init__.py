"""The method of Ishida, Hosoda and Asada, pure numpy.

Estimator (eq. 3), weighted pseudo-inverse (eq. 6), the potentials Φ1, Φ2, Φ3
(eqs. 8–12) and their weighted sum (eq. 13), and the control law (eq. 7). The
controller works in pixels and degrees (docs/METHOD.md §Units) and sees only an
:class:`Observation`: never a model, a kinematic chain or a camera.
:mod:`core.methods` puts the paper's controller and its baselines (plain
pseudo-inverse, gradient projection, weighted least norm, calibrated IBVS) behind
one interface, :class:`~core.methods.Method`.
"""

from core.controller import ServoController
from core.estimator import EstimatorMode, JacobianEstimator
from core.exceptions import (
    CoreError,
    InvalidParameterError,
    JointRangeError,
    MissingInputError,
    NonFiniteError,
    NumericalError,
    ShapeError,
    UnknownMethodError,
)
from core.methods import (
    DEFAULT_METHOD,
    Method,
    MethodSettings,
    make_method,
    method_class,
    method_names,
)
from core.potentials import (
    ChanDubeyCriterion,
    JointRangePotential,
    LiegeoisCriterion,
    ManipulabilityPotential,
    TorquePotential,
    WeightedPotential,
)
from core.pseudo_inverse import weighted_pseudo_inverse
from core.records import Observation, StepRecord

__all__ = [
    "DEFAULT_METHOD",
    "ChanDubeyCriterion",
    "CoreError",
    "EstimatorMode",
    "InvalidParameterError",
    "JacobianEstimator",
    "JointRangeError",
    "JointRangePotential",
    "LiegeoisCriterion",
    "ManipulabilityPotential",
    "Method",
    "MethodSettings",
    "MissingInputError",
    "NonFiniteError",
    "NumericalError",
    "Observation",
    "ServoController",
    "ShapeError",
    "StepRecord",
    "TorquePotential",
    "UnknownMethodError",
    "WeightedPotential",
    "make_method",
    "method_class",
    "method_names",
    "weighted_pseudo_inverse",
]
