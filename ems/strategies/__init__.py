"""Supervisors, selected by name through the registry.

>>> from ems.strategies import get_strategy
>>> get_strategy("thermostatic").name
'thermostatic'
"""

from ems.strategies.base import REGISTRY, Observation, Supervisor, check_applies, get_strategy
from ems.strategies.battery_only import BatteryOnly
from ems.strategies.ecms import ECMS, AdaptiveECMS, tune_equivalence_factor
from ems.strategies.fixed_power import FixedPower
from ems.strategies.mpc import MPC, CausalMPC
from ems.strategies.mpc_qp import MpcQp
from ems.strategies.rules import LoadFollower, MicrocabRule, PowerFollower, SocBand
from ems.strategies.thermostatic import Thermostatic

__all__ = ["REGISTRY", "AdaptiveECMS", "BatteryOnly", "CausalMPC", "ECMS", "FixedPower",
           "LoadFollower", "MicrocabRule", "MPC", "MpcQp", "Observation", "PowerFollower",
           "SocBand", "Supervisor",
           "Thermostatic", "check_applies", "get_strategy", "tune_equivalence_factor"]
