"""The convex model of a plant, the solution of a full-cycle program, a re-solve's checks.

Shared by the two forms of the program: the cvxpy one
(:mod:`ems.convex.program`) and the direct Clarabel one
(:mod:`ems.convex.direct`); both import this module, neither the other's
internals. Units inside the programs are kW and MJ (:data:`KW_PER_W`,
:data:`MJ_PER_J`); the interface is SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ems.errors import EmsInputError
from ems.powertrains.fits import ConvexBattery, ConvexFuel, fit_battery, fit_fuel

#: Clarabel settings: iterative refinement off: the same iterations and duality gap
#: (about 1e-8) on these programs in 0.6 x the time (measured, benchmarks/RESULTS.md).
CLARABEL_OPTIONS = {"iterative_refinement_enable": False}

#: Unit scales of the programs (well scaled for the solvers): W -> kW, J -> MJ.
KW_PER_W = 1e-3
MJ_PER_J = 1e-6


@dataclass(frozen=True, eq=False)
class ConvexModel:
    """A plant with its convex fits.

    Attributes
    ----------
    plant : Plant
    fuel : ConvexFuel
    battery : ConvexBattery
    """

    plant: object
    fuel: ConvexFuel
    battery: ConvexBattery


def convexify(plant, *, relaxation: str = "origin_hull", battery_mode: str = "bound"):
    """The convex fits of ``plant`` (a series or fuel-cell hybrid)."""
    v = plant.vehicle
    if not v.has_apu:
        raise EmsInputError(f"the convex program needs an APU to decide on; {v.name} is "
                            f"{v.kind}", parameter="vehicle")
    if plant.demand.infeasible.any():
        raise EmsInputError("the drivetrain cannot follow the cycle: "
                            + plant.demand.first_infeasible(), parameter="cycle")
    return ConvexModel(plant, fit_fuel(plant, relaxation), fit_battery(v.battery, battery_mode))


@dataclass(frozen=True, eq=False)
class ConvexSolution:
    """Outcome of one convex solve.

    Attributes
    ----------
    fuel_kg : float
        Optimal cost: fuel (or hydrogen) mass of the convex program [kg].
    fuel_energy_j : float
        The same as LHV energy [J].
    apu_power_w, battery_chemical_power_w, battery_power_w : ndarray (N,)
        Optimal APU power, battery chemical and terminal power [W].
    energy_j, soc : ndarray (N+1,)
        Stored chemical energy [J] and the SOC it corresponds to [-].
    costate : ndarray (N,)
        Dual of the energy dynamics: marginal fuel energy per unit of
        chemical energy at each step [-] (the ECMS equivalence factor).
    certificate : dict
        Solver, status, iterations, primal and dual objective [MJ], duality
        gap (relative), primal and dual residuals (Clarabel), solve time.
    build_time_s, solve_time_s : float
        Problem construction (cvxpy compilation, 0 on a re-solve) and solve
        (parameter update, solver, unpacking) [s].
    """

    fuel_kg: float
    fuel_energy_j: float
    apu_power_w: np.ndarray
    battery_chemical_power_w: np.ndarray
    battery_power_w: np.ndarray
    energy_j: np.ndarray
    soc: np.ndarray
    costate: np.ndarray
    certificate: dict
    build_time_s: float
    solve_time_s: float
    model: ConvexModel = field(repr=False, default=None)
    #: w x the equivalent fuel of the battery ageing under-estimate [kg] (0: fuel only);
    #: the program's objective is fuel_kg + ageing_kg (ems.objective).
    ageing_kg: float = 0.0

    @property
    def status(self) -> str:
        """The solver's status (``optimal`` when solved)."""
        return self.certificate["status"]

    @property
    def optimal(self) -> bool:
        """True for an optimal (not inaccurate, not infeasible) solution."""
        return self.certificate["status"] == "optimal"


def solve_inputs(plant, battery, dt_s, bus_power_w, initial_soc, final_soc):
    """Checked (bus power [W], initial SOC, final SOC) of a re-solve; defaults from the plant."""
    bus = plant.demand.bus_power_w if bus_power_w is None else np.asarray(bus_power_w, float)
    if bus.shape != dt_s.shape or not np.all(np.isfinite(bus)):
        raise EmsInputError(f"bus_power_w needs {dt_s.size} finite values, got shape "
                            f"{bus.shape}", parameter="bus_power_w")
    soc0 = plant.vehicle.initial_soc if initial_soc is None else float(initial_soc)
    socf = soc0 if final_soc is None else float(final_soc)
    for name, x in (("initial_soc", soc0), ("final_soc", socf)):
        if not battery.soc_min <= x <= battery.soc_max:
            raise EmsInputError(f"{name} {x} is outside the battery's window "
                                f"[{battery.soc_min}, {battery.soc_max}]", parameter=name)
    return bus, soc0, socf
