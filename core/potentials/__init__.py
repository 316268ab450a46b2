"""Potentials Φ1, Φ2, Φ3 (eqs. 8–12), their weighted sum (eq. 13), and the baselines' criteria."""

from core.potentials.chan_dubey import ChanDubeyCriterion
from core.potentials.joint_range import JointRangePotential
from core.potentials.liegeois import LiegeoisCriterion
from core.potentials.manipulability import ManipulabilityPotential
from core.potentials.torque import TorquePotential
from core.potentials.weighted_sum import WeightedPotential

__all__ = [
    "ChanDubeyCriterion",
    "JointRangePotential",
    "LiegeoisCriterion",
    "ManipulabilityPotential",
    "TorquePotential",
    "WeightedPotential",
]
