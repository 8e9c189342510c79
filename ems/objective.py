"""Objectives of the benchmark and the sweeps: fuel, or fuel plus a weighted ageing cost.

``parse_objective("fuel+ageing:w=2")`` -> ``Objective(ageing_weight=2.0)``. The
objective of a run is

    J [kg] = fuel_kg + w x (battery life used x battery kg per life
                            + stack life used x stack kg per life)

with the equivalent-fuel prices of :func:`ems.ageing.ageing_fuel_kg_per_life`
(``w = 1``: a kilogram of fuel and its price's worth of battery or stack life
count the same; J equals ``fuel_kg + w * ageing_cost_kg(kpis, vehicle)``). The
DP (:func:`ems.dp.solve`, ``ageing_weight=w``) and ECMS/A-ECMS
(``ageing_weight=w``) minimise this J.
"""

from __future__ import annotations

from dataclasses import dataclass

from ems.errors import EmsInputError

#: Accepted spellings: ``fuel``; ``fuel+ageing`` (w = 1); ``fuel+ageing:w=<number>``.
SYNTAX = "'fuel', 'fuel+ageing' (w = 1) or 'fuel+ageing:w=<number >= 0>'"


@dataclass(frozen=True)
class Objective:
    """Fuel plus ``ageing_weight`` x the ageing's equivalent fuel (0: fuel only)."""

    ageing_weight: float = 0.0

    @property
    def name(self) -> str:
        return "fuel" if self.ageing_weight == 0.0 else f"fuel+ageing:w={self.ageing_weight:g}"


def parse_objective(text) -> Objective:
    """An :class:`Objective` from its command-line spelling (:data:`SYNTAX`); None: fuel."""
    if text is None or isinstance(text, Objective):
        return text or Objective()
    from ems.ageing import check_ageing_weight
    spec = str(text).strip().replace(" ", "")
    if spec == "fuel":
        return Objective()
    head, _, tail = spec.partition(":")
    if head != "fuel+ageing":
        raise EmsInputError(f"unknown objective {text!r}; expected {SYNTAX}",
                            parameter="--objective")
    if not tail:
        return Objective(1.0)
    key, _, value = tail.partition("=")
    if key != "w" or not value:
        raise EmsInputError(f"objective {text!r}: expected {SYNTAX}", parameter="--objective")
    try:
        return Objective(check_ageing_weight(value))
    except EmsInputError:
        raise EmsInputError(f"objective {text!r}: the weight must be a number >= 0, got "
                            f"{value!r}", parameter="--objective") from None


def objective_kg(kpis, vehicle, ageing_weight: float) -> float:
    """J of a run [kg] from its KPIs (fuel_kg or h2_g, and the life fractions of
    :func:`ems.ageing.run_ageing_kpis`)."""
    from ems.ageing import ageing_fuel_kg_per_life
    from ems.kpis import fuel_mass_kg
    fuel = fuel_mass_kg(kpis)
    if ageing_weight == 0.0:
        return fuel
    kg = ageing_fuel_kg_per_life(vehicle)
    return fuel + ageing_weight * (kpis.get("battery_life_used_fraction", 0.0) * kg["battery"]
                                   + kpis.get("fc_life_used_fraction", 0.0) * kg["fuel_cell"])


__all__ = ["Objective", "SYNTAX", "objective_kg", "parse_objective"]
