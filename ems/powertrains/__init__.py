"""Powertrains: composition of components, the cycle-only demand and the compiled step."""

from ems.powertrains.demand import Demand, cycle_demand
from ems.powertrains.plant import CODE_TEXT, SIGNALS, Plant, build_plant, plant_step
from ems.powertrains.vehicle import KINDS, RegenerativeBraking, Vehicle

__all__ = ["CODE_TEXT", "Demand", "KINDS", "Plant", "RegenerativeBraking", "SIGNALS", "Vehicle",
           "build_plant", "cycle_demand", "plant_step"]
