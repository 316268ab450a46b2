"""Potentials Φ1, Φ2, Φ3 (eqs. 8–12) and their weighted sum (eq. 13)."""

from core.potentials.joint_range import JointRangePotential
from core.potentials.manipulability import ManipulabilityPotential
from core.potentials.torque import TorquePotential
from core.potentials.weighted_sum import WeightedPotential

__all__ = [
    "JointRangePotential",
    "ManipulabilityPotential",
    "TorquePotential",
    "WeightedPotential",
]
