"""DP bound of the power-split (THS) hybrid: SOC state, control engine off or a power on its line.

The kind-generic hybrid DP (:mod:`ems.dp.hybrid`) with the power split's
:data:`KIND`: its candidates are the plant's
:class:`~ems.powertrains.power_split.CandidateTable` (engine off and
``levels - 1`` engine powers on the e-CVT line, evaluated once per cycle by the
plant's own :func:`~ems.powertrains.power_split.drive_point`), and a plan is
replayed by :func:`ems.simulate_power_split.run_power_split`.

The engine off without regeneration is a control at steps that need no
traction (as in the P2 DP). Not modelled: the engine's minimum on/off times; the engine speed is the line's (not a free
control).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.ageing import AgeingCostParams, AgeingParams
from ems.cycles import DriveCycle, load as load_cycle
from ems.dp.hybrid import (CandidateArrays, HybridDPSolution, HybridKind, build_hybrid_problem,
                           solve_hybrid)
from ems.dp.problem import DPProblem
from ems.powertrains.power_split import (MODE_NO_REGEN, MODE_OFF, MODE_ON, PowerSplitPlant,
                                         build_power_split_plant)
from ems.result import resolve_vehicle


#: Default half-width of the final SOC window [-]: 8e-4 SOC is 1 Wh of this kind's
#: small packs (1.3 kWh). Narrower windows can fall between the few SOC moves the
#: standstill steps at a cycle's end allow (engine off or a charging level; the pack
#: moves up to 0.008 SOC per step): on NEDC a +-2e-4 window at 2001 SOC points has no
#: trajectory, +-8e-4 has one on every grid tried (501-4001 points, 11-41 levels).
FINAL_TOLERANCE = 8e-4


#: The outcome of :func:`solve_power_split` (the kind-generic solution).
PowerSplitDPSolution = HybridDPSolution


@dataclass(frozen=True, eq=False)
class PowerSplitDPProblem:
    """A power-split DP problem: the kernel's :class:`~ems.dp.problem.DPProblem` and its levels.

    Attributes
    ----------
    problem : DPProblem
    level : ndarray of int (N, Nu)
        The candidate level (column of the plant's candidate table) behind each
        (step, control index).
    levels : int
        Levels of the candidate table used.
    """

    problem: DPProblem
    level: np.ndarray
    levels: int


def _candidates(plant: PowerSplitPlant, levels: int) -> CandidateArrays:
    """The engine off (column 0) and the engine powers on the line of the candidate table."""
    t = plant.candidates(levels)
    ok = t.code == 0
    off = np.zeros_like(ok)
    off[:, 0] = ok[:, 0] & (t.mode[:, 0] == MODE_OFF)
    on = ok & (t.mode == MODE_ON)
    on[:, 0] = False
    return CandidateArrays(t.battery_power_w, t.fuel_power_w, off, on,
                           ok & (t.mode == MODE_NO_REGEN))


def _replay(plant: PowerSplitPlant, levels: int, index, soc0):
    controls = plant.candidates(levels).controls(np.arange(index.size), index)
    from ems.simulate_power_split import ImposedPowerSplit, run_power_split
    return controls, run_power_split(plant, ImposedPowerSplit(controls, name="dp"), soc0)


#: The power split for :mod:`ems.dp.hybrid`.
KIND = HybridKind(name="power-split", final_tolerance=FINAL_TOLERANCE, candidates=_candidates,
                  replay=_replay, limits="the engine off and every engine power are beyond the "
                                         "engine's, MG1's or MG2's limits")


def build_power_split_problem(plant: PowerSplitPlant, *, nx: int = 1001, levels: int = 21,
                              soc_min=None, soc_max=None,
                              prune: bool = False) -> PowerSplitDPProblem:
    """The DP problem of ``plant`` on a uniform SOC grid of ``nx`` points.

    Parameters
    ----------
    plant : PowerSplitPlant
    nx : int
        SOC grid points over [soc_min, soc_max] (default the battery's window).
    levels : int
        Candidate levels, the engine off included (the plant's candidate table).
    prune : bool
        Keep only the Pareto front of (battery power, fuel) per step.
    """
    problem, index = build_hybrid_problem(plant, KIND, nx=nx, levels=levels, soc_min=soc_min,
                                          soc_max=soc_max, prune=prune)
    return PowerSplitDPProblem(problem, index, plant.candidates(levels).n_levels)


def solve_power_split(vehicle, cycle=None, *, plant: PowerSplitPlant | None = None,
                      nx: int = 1001, levels: int = 21, final_soc="initial", initial_soc=None,
                      final_tolerance: float | None = None, implementation: str = "numba",
                      start_cost_kg=None, prune: bool = True, ageing_weight=0.0,
                      ageing_params: AgeingParams = AgeingParams(),
                      ageing_prices: AgeingCostParams = AgeingCostParams(), threads=None
                      ) -> HybridDPSolution:
    """The DP bound of a power-split vehicle on a cycle (module docstring).

    Parameters
    ----------
    vehicle : Vehicle, str or path
        Ignored when ``plant`` is given.
    cycle : DriveCycle, str or path
    plant : PowerSplitPlant, optional
        A built plant (its candidate table is reused across solves).
    nx, levels : int
        SOC grid points; candidate levels (engine off included).
    final_soc : "initial", "free", float or (low, high)
        As :func:`ems.dp.parallel.solve_parallel`.
    final_tolerance : float, optional
        Half-width of the final window [-] (default :data:`FINAL_TOLERANCE`),
        widened to one grid spacing.
    implementation : {"numba", "numpy"}
        The compiled backward kernel or its NumPy reference.
    start_cost_kg : float, optional
        Fuel of an engine start [kg]: the engine state becomes a second state.
    prune : bool
        Keep the Pareto front of (battery power, fuel) per step.
    ageing_weight : float
        w >= 0 of the objective fuel + w x battery ageing as equivalent fuel [kg],
        as :func:`ems.dp.solver.solve`'s; 0 (default): the fuel DP, bit for bit.
    ageing_params, ageing_prices : AgeingParams, AgeingCostParams
        Ageing model and prices of the objective (:mod:`ems.ageing`).
    threads : int, optional
        numba threads of the backward pass; default the free cores, then one
        or all of them per block of stages, whichever runs faster
        (:class:`ems.workers.ThreadChooser`, as :func:`ems.dp.solver.solve`).
        Results do not depend on it.
    """
    if plant is None:
        vehicle = resolve_vehicle(vehicle)
        cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
        plant = build_power_split_plant(vehicle, cycle)
    return solve_hybrid(plant, KIND, nx=nx, levels=levels, final_soc=final_soc,
                        initial_soc=initial_soc, final_tolerance=final_tolerance,
                        implementation=implementation, start_cost_kg=start_cost_kg,
                        prune=prune, ageing_weight=ageing_weight, ageing_params=ageing_params,
                        ageing_prices=ageing_prices, threads=threads)


__all__ = ["FINAL_TOLERANCE", "KIND", "PowerSplitDPProblem", "PowerSplitDPSolution",
           "build_power_split_problem", "solve_power_split"]
