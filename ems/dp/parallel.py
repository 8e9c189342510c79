"""DP bound of the parallel (P2) hybrid: SOC state, control gear x engine-torque level.

The kind-generic hybrid DP (:mod:`ems.dp.hybrid`: candidates compacted per
step, engine off first, Pareto pruning, the engine on/off state, boundary
lines, the series DP's backward kernel, forward re-minimisation and replay
through the plant) with the P2's :data:`KIND`: its candidates are
the plant's :class:`~ems.powertrains.parallel.CandidateTable`, every gear x
level (level 0 the engine off, :func:`~ems.powertrains.parallel.level_control`),
and a plan is replayed by :func:`ems.simulate_parallel.run_parallel` with
:class:`~ems.simulate_parallel.ImposedParallel`.

The engine off without regeneration (``MODE_NO_REGEN``: the friction brakes
alone) is a control at braking steps, so the DP can brake with a full battery,
and with an ageing objective every gear's engine-off candidate is one (a gear
that regenerates less charges at less current). Not modelled: the engine's
minimum on/off times; partial regeneration other than the gears' own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.ageing import AgeingCostParams, AgeingParams
from ems.cycles import DriveCycle, load as load_cycle
from ems.dp.hybrid import (CandidateArrays, HybridDPSolution, HybridKind, bound_and_choice,
                           build_hybrid_problem, forward_choice, forward_layers,
                           solve_hybrid, value_at_soc)
from ems.dp.problem import DPProblem
from ems.dp.solver import FINAL_TOLERANCE, final_window
from ems.powertrains.parallel import (MODE_NO_REGEN, MODE_OFF, MODE_ON, ParallelPlant,
                                      build_parallel_plant)
from ems.result import resolve_vehicle

#: The outcome of :func:`solve_parallel` (the kind-generic solution).
ParallelDPSolution = HybridDPSolution


@dataclass(frozen=True, eq=False)
class ParallelDPProblem:
    """A P2 DP problem: the kernel's :class:`~ems.dp.problem.DPProblem` and its control map.

    Attributes
    ----------
    problem : DPProblem
        Battery power and fuel per (step, control), battery tables per SOC point.
    gear, engine_torque_nm, mode : ndarray (N, Nu)
        The P2 control behind each (step, control index).
    """

    problem: DPProblem
    gear: np.ndarray
    engine_torque_nm: np.ndarray
    mode: np.ndarray


def _candidates(plant: ParallelPlant, levels: int) -> CandidateArrays:
    """Every gear x level of the plant's candidate table, flattened gear-major."""
    t = plant.candidates(levels)
    n, n_gears, n_levels = t.battery_power_w.shape
    ok = t.code == 0
    off = ok & (t.mode == MODE_OFF)
    off[:, :, 1:] = False
    on = ok & (t.mode == MODE_ON)
    on[:, :, 0] = False
    no_regen = ok & (t.mode == MODE_NO_REGEN)
    flat = (lambda a: a.reshape(n, n_gears * n_levels))
    return CandidateArrays(flat(t.battery_power_w), flat(t.fuel_power_w), flat(off), flat(on),
                           flat(no_regen))


def _plan(plant: ParallelPlant, levels: int, index):
    """(gear, engine torque [N m], mode) of candidate columns ``index`` (N, ...) per step."""
    t = plant.candidates(levels)
    n_levels = t.n_levels
    rows = np.arange(index.shape[0]).reshape((-1,) + (1,) * (index.ndim - 1))
    g, j = index // n_levels, index % n_levels
    torque = np.where(j == 0, 0.0, t.engine_torque_nm[rows, g, j])
    mode = np.where(j == 0, MODE_OFF, t.mode[rows, g, j])
    return g + 1, torque, mode


def _replay(plant: ParallelPlant, levels: int, index, soc0):
    gear, torque, mode = _plan(plant, levels, index)
    controls = np.column_stack((gear, torque, mode)).astype(float)
    from ems.simulate_parallel import ImposedParallel, run_parallel
    return controls, run_parallel(plant, ImposedParallel(controls, name="dp"), soc0)


#: The P2 for :mod:`ems.dp.hybrid`.
KIND = HybridKind(name="P2", final_tolerance=FINAL_TOLERANCE, candidates=_candidates,
                  replay=_replay, limits="every gear and engine torque is beyond the engine's "
                                         "or the motor's limits")


def build_parallel_problem(plant: ParallelPlant, *, nx: int = 1001, levels: int = 21,
                           soc_min=None, soc_max=None, prune: bool = False) -> ParallelDPProblem:
    """The P2 DP problem of ``plant`` on a uniform SOC grid of ``nx`` points.

    Parameters
    ----------
    plant : ParallelPlant
    nx : int
        SOC grid points over [soc_min, soc_max] (default the battery's window).
    levels : int
        Engine-torque levels per gear, the engine off included
        (:func:`~ems.powertrains.parallel.level_control`).
    prune : bool
        Keep only the Pareto front of (battery power, fuel) per step: exact
        while the cost-to-go does not rise with the SOC, which the upper
        boundary line breaks for the states just below it.
    """
    problem, index = build_hybrid_problem(plant, KIND, nx=nx, levels=levels, soc_min=soc_min,
                                          soc_max=soc_max, prune=prune)
    return ParallelDPProblem(problem, *_plan(plant, levels, index))


def solve_parallel(vehicle, cycle=None, *, plant: ParallelPlant | None = None, nx: int = 1001,
                   levels: int = 21, final_soc="initial", initial_soc=None,
                   final_tolerance: float | None = None, implementation: str = "numba",
                   start_cost_kg=None, prune: bool = True, ageing_weight=0.0,
                   ageing_params: AgeingParams = AgeingParams(),
                   ageing_prices: AgeingCostParams = AgeingCostParams(),
                   threads=None) -> HybridDPSolution:
    """The DP bound of a P2 vehicle on a cycle (module docstring).

    Parameters
    ----------
    vehicle : Vehicle, str or path
        Ignored when ``plant`` is given.
    cycle : DriveCycle, str or path
    plant : ParallelPlant, optional
        A built plant (its candidate table is reused across solves).
    nx, levels : int
        SOC grid points; engine-torque levels per gear (engine off included).
    final_soc : "initial", "free", float or (low, high)
        Final SOC: the initial one (within ``final_tolerance``), free, a value
        (within ``final_tolerance``) or a window.
    final_tolerance : float, optional
        Half-width of the final window [-] (default
        :data:`ems.dp.solver.FINAL_TOLERANCE`), widened to one SOC grid spacing
        when narrower: narrower than a spacing, the window can fall between the
        landing points of the last braking steps (whose few controls all
        regenerate the same), and no grid state reaches it.
    implementation : {"numba", "numpy"}
        The compiled backward kernel or its NumPy reference (same recursion).
    start_cost_kg : float, optional
        Fuel of an engine start [kg]: the engine state becomes a second state;
        the forward pass then follows the stored policy at the nearest grid
        point of the present layer.
    prune : bool
        Keep the Pareto front of (battery power, fuel) per step
        (:func:`build_parallel_problem`): 74 of the 102 NEDC controls per step
        become 34, the bound the same to round-off on NEDC, WLTC 3b and UDDS
        (tested), 2e-8 relative with a start cost. Not applied with an ageing
        objective (:func:`~ems.dp.hybrid.build_hybrid_problem`).
    ageing_weight : float
        w >= 0 of the objective fuel + w x battery ageing as equivalent fuel [kg],
        as :func:`ems.dp.solver.solve`'s (:mod:`ems.dp.ageing`); 0 (default): the
        fuel DP, bit for bit. The bound is then fuel + w x ageing [kg].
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
        plant = build_parallel_plant(vehicle, cycle)
    return solve_hybrid(plant, KIND, nx=nx, levels=levels, final_soc=final_soc,
                        initial_soc=initial_soc, final_tolerance=final_tolerance,
                        implementation=implementation, start_cost_kg=start_cost_kg,
                        prune=prune, ageing_weight=ageing_weight, ageing_params=ageing_params,
                        ageing_prices=ageing_prices, threads=threads)


__all__ = ["KIND", "ParallelDPProblem", "ParallelDPSolution", "bound_and_choice",
           "build_parallel_problem", "final_window", "forward_choice", "forward_layers",
           "solve_parallel", "value_at_soc"]
