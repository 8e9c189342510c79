"""The SOC-only DP of a hybrid whose engine is a control: candidates, problem, solve, replay.

Kind-generic: the parallel (P2, :mod:`ems.dp.parallel`) and the power-split
(:mod:`ems.dp.power_split`) DPs are this module with a :class:`HybridKind`
each, which says how to read the kind's candidate table and how to replay a
plan through its plant; a third kind with a candidate table adds one more.

What depends only on (step, control), the battery terminal power and the
fuel of every candidate, is the plant's candidate table (evaluated once per
cycle by the plant's own drive point); what depends on the state is the
battery. The problem built here (:func:`build_hybrid_problem`) is a
:class:`~ems.dp.problem.DPProblem`:

* per step, the first controls are the engine off, by falling battery power:
  for a fuel objective two (:data:`OFF_CONTROLS`), the friction brakes alone
  (at a braking step where regeneration recovers something: what a full
  battery asks for) and the engine off in the gear with the least battery
  power (electric drive or the most regeneration; the gears differ only in the
  motor's losses); with an ageing objective every distinct engine-off
  candidate (a gear that regenerates less charges at less current); missing
  ones are excluded copies. The engine-on candidates follow, sorted by
  falling battery power (the kernels' feasible controls are then one range);
  engine-on candidates that draw at least as much battery power as an
  engine-off one are dropped (more fuel and less charge: dominated while the
  cost-to-go does not rise with the SOC); infeasible candidates (any
  component's limit) are left out; optionally (fuel objective) only the
  Pareto front of (battery power, fuel) is kept; the rows are padded to one
  width with copies of their last control;
* with ``start_cost_kg`` the engine's on/off state is a second, discrete
  state (the engine-off controls lead to the off layer, any other to the on
  layer: :attr:`~ems.dp.problem.DPProblem.off_controls`);
* the final SOC window is met with the boundary lines (Sundström et al. 2010).

The backward pass is :func:`ems.dp.solver.backward` (the series DP's kernel,
or its NumPy reference). The forward pass
re-minimises at the true SOC with the cost-to-go (one step ahead), or with the
engine state follows the stored policy, and the plan is replayed through the
plant, so the reported fuel is a real trajectory.

With ``ageing_weight`` w > 0 the objective is fuel + w x the battery ageing's
fuel equivalent (:mod:`ems.dp.ageing`: the series DP's term, the life
fraction of each (step, state, control) pair from
:func:`~ems.components.ageing.battery_life_fraction_packed`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit

from ems.ageing import AgeingCostParams, AgeingParams
from ems.components.interpolation import interp1_clamped
from ems.dp.ageing import dp_ageing
from ems.dp.kernels import cost_to_go, cost_to_go_cells, next_soc
from ems.dp.problem import DPProblem
from ems.dp.solver import ageing_arguments, backward, best_control, final_window
from ems.errors import EmsInputError, checked_soc
from ems.result import Result


@dataclass(frozen=True)
class CandidateArrays:
    """A kind's candidates per step, flattened to (N, M) columns.

    Attributes
    ----------
    battery_power_w, fuel_power_w : ndarray (N, M)
        Battery terminal power [W] and fuel power [W] of each candidate.
    engine_off, engine_on : ndarray of bool (N, M)
        Feasible engine-off (with regeneration where braking) and feasible
        engine-on candidates.
    no_regen : ndarray of bool (N, M)
        Feasible engine-off candidates without regeneration (braking steps'
        friction brakes alone). A candidate in none of the three is infeasible.
    """

    battery_power_w: np.ndarray
    fuel_power_w: np.ndarray
    engine_off: np.ndarray
    engine_on: np.ndarray
    no_regen: np.ndarray


#: Engine-off controls of a fuel-objective hybrid DP's rows (without regeneration,
#: then with it): :attr:`ems.dp.problem.DPProblem.off_controls`.
OFF_CONTROLS = 2


@dataclass(frozen=True)
class HybridKind:
    """What the hybrid DP needs to know of a powertrain kind.

    Attributes
    ----------
    name : str
        For messages ("P2", "power-split").
    final_tolerance : float
        Default half-width of the final SOC window [-].
    candidates : callable
        ``(plant, levels) -> CandidateArrays``.
    replay : callable
        ``(plant, levels, index, soc0) -> (controls, Result)``: the plan of
        candidate column ``index[k]`` per step, run through the plant.
    limits : str
        The limits that make a step without a control, for the error message.
    """

    name: str
    final_tolerance: float
    candidates: Callable
    replay: Callable
    limits: str


@dataclass(frozen=True, eq=False)
class HybridDPSolution:
    """Outcome of a hybrid DP solve.

    Attributes
    ----------
    bound_kg : float
        Cost of the backward pass at the initial SOC [kg of fuel]; with an ageing
        objective fuel + w x the ageing's fuel equivalent [kg].
    result : Result
        The forward re-simulation through the plant (its KPIs are the bound's).
    final_window : tuple of float
        SOC window imposed at the end [-].
    runtime_s : float
        Wall time of the backward pass [s].
    grid : tuple of int
        (Nx, Nu): SOC points and controls per step (after pruning).
    controls : ndarray (N, 3)
        The re-simulated plan (the kind's control slots).
    ageing_weight : float
        w of the objective fuel + w x ageing (0: fuel only).
    """

    bound_kg: float
    result: Result
    final_window: tuple
    runtime_s: float
    grid: tuple
    controls: np.ndarray
    ageing_weight: float = 0.0

    @property
    def kpis(self):
        """KPIs of the forward re-simulation."""
        return self.result.kpis


@njit(cache=True)
def _least_power(battery_w, mask, k):
    """The candidate of ``mask[k]`` with the least battery power at step ``k``: (column, power)."""
    c_best = -1
    p_best = np.inf
    for c in range(battery_w.shape[1]):
        if mask[k, c] and battery_w[k, c] < p_best:
            p_best = battery_w[k, c]
            c_best = c
    return c_best, p_best


@njit(cache=True)
def _compact(battery_w, fuel_w, off_ok, no_regen_ok, on_ok, dt_s, lhv, prune, every_off, power,
             fuel, bad, index, counts):
    """Per step: the engine-off controls (the first ``n_off`` columns, the real ones last), then
    the engine-on ones; each group by falling battery power (module docstring)."""
    n, m_all = battery_w.shape
    width = power.shape[1]
    n_off = width - m_all
    cand_p = np.empty(m_all)
    cand_f = np.empty(m_all)
    cand_c = np.empty(m_all, dtype=np.int64)
    off_p = np.empty(m_all + 1)
    off_c = np.empty(m_all + 1, dtype=np.int64)
    for k in range(n):
        q = 0
        if every_off:
            for c in range(m_all):
                if off_ok[k, c] or no_regen_ok[k, c]:
                    off_p[q] = battery_w[k, c]
                    off_c[q] = c
                    q += 1
        else:
            c_off, p_off = _least_power(battery_w, off_ok, k)
            if c_off >= 0:
                off_p[q] = p_off
                off_c[q] = c_off
                q += 1
            c_off, p_off = _least_power(battery_w, no_regen_ok, k)
            if c_off >= 0:
                off_p[q] = p_off
                off_c[q] = c_off
                q += 1
        order_off = np.argsort(-off_p[:q], kind="mergesort")
        # One control per distinct battery power (where regeneration recovers nothing,
        # "without regeneration" is the same control).
        kept_off = 0
        for i in range(q):
            c = order_off[i]
            if kept_off > 0 and off_p[c] == off_p[order_off[kept_off - 1]]:
                continue
            order_off[kept_off] = c
            kept_off += 1
        q = kept_off
        p_least_off = off_p[order_off[q - 1]] if q > 0 else np.inf
        m = 0
        for c in range(m_all):
            if not on_ok[k, c] or battery_w[k, c] >= p_least_off:
                continue
            cand_p[m] = battery_w[k, c]
            cand_f[m] = fuel_w[k, c] * dt_s[k] / lhv
            cand_c[m] = c
            m += 1
        order = np.argsort(-cand_p[:m], kind="mergesort")
        if prune:
            # The Pareto front: drop a candidate when another draws no more battery
            # power for no more fuel (walk from the most charging up).
            kept = 0
            least = np.inf
            keep = np.zeros(m, dtype=np.bool_)
            for i in range(m - 1, -1, -1):
                if cand_f[order[i]] < least:
                    keep[i] = True
                    least = cand_f[order[i]]
            for i in range(m):
                if keep[i]:
                    order[kept] = order[i]
                    kept += 1
            m = kept
        counts[k] = m + n_off
        for i in range(m):
            c = order[i]
            power[k, i + n_off] = cand_p[c]
            fuel[k, i + n_off] = cand_f[c]
            bad[k, i + n_off] = False
            index[k, i + n_off] = cand_c[c]
        # The real engine-off controls end the off group; the slots before them are
        # excluded copies of the first (the kernels need falling battery power along
        # the row).
        for i in range(q):
            col = n_off - q + i
            power[k, col] = off_p[order_off[i]]
            fuel[k, col] = 0.0
            bad[k, col] = False
            index[k, col] = off_c[order_off[i]]
        head_p, head_f = 0.0, 0.0
        if q > 0:
            head_p = off_p[order_off[0]]
        elif m > 0:
            head_p, head_f = power[k, n_off], fuel[k, n_off]
        for col in range(n_off - q):
            # A copy with the copied control's fuel: the boundary lines take the
            # extreme control's fuel whether it is excluded or not.
            power[k, col] = head_p
            fuel[k, col] = head_f
            bad[k, col] = True
            index[k, col] = off_c[order_off[0]] if q > 0 else 0
        last = m + n_off - 1
        for i in range(m + n_off, width):
            power[k, i] = power[k, last]
            fuel[k, i] = fuel[k, last]
            # A copy of an engine-off control must not act as "engine on".
            bad[k, i] = True if m == 0 else bad[k, last]
            index[k, i] = index[k, last]


def build_hybrid_problem(plant, kind: HybridKind, *, nx: int = 1001, levels: int = 21,
                         soc_min=None, soc_max=None, prune: bool = False, ageing=None):
    """The DP problem of ``plant`` on a uniform SOC grid of ``nx`` points (module docstring).

    Returns
    -------
    problem : DPProblem
    index : ndarray of int (N, Nu)
        The candidate column behind each (step, control index); controls 0 ..
        ``problem.off_controls`` - 1 are the engine off.

    With an active ``ageing`` objective every distinct engine-off candidate is a
    control (each gear's regeneration, the friction brakes alone) and the engine-on
    candidates are not pruned: the battery's ageing prices the charge current, so a
    candidate that charges less for no more fuel is no longer dominated.
    """
    v = plant.vehicle
    b = v.battery
    if b.level != "rint":
        raise EmsInputError(f"the {kind.name} DP needs an internal-resistance battery (level "
                            f"'rint'); {v.name} has '{b.level}'", parameter="battery.level")
    if int(nx) != nx or nx < 3:
        raise EmsInputError(f"nx must be an integer >= 3, got {nx}", parameter="nx")
    cand = kind.candidates(plant, levels)
    n = plant.demand.n_steps
    every_off = ageing is not None
    n_off = OFF_CONTROLS
    if every_off:
        n_off = max(n_off, int((cand.engine_off | cand.no_regen).sum(axis=1).max()))
    width = cand.battery_power_w.shape[1] + n_off
    power = np.empty((n, width))
    fuel = np.empty((n, width))
    bad = np.ones((n, width), dtype=np.bool_)
    index = np.zeros((n, width), dtype=np.int64)
    counts = np.empty(n, dtype=np.int64)
    _compact(np.ascontiguousarray(cand.battery_power_w), np.ascontiguousarray(cand.fuel_power_w),
             np.ascontiguousarray(cand.engine_off), np.ascontiguousarray(cand.no_regen),
             np.ascontiguousarray(cand.engine_on),
             plant.demand.dt_s, float(v.engine.fuel_lhv_j_per_kg), bool(prune) and not every_off,
             every_off, power, fuel, bad, index, counts)
    nu = int(max(counts.max(), n_off))
    no_control = np.flatnonzero(bad.all(axis=1))
    if no_control.size:
        k = int(no_control[0])
        raise EmsInputError(f"no control of {v.name} follows the cycle at step {k + 1} "
                            f"(t = {plant.demand.time_s[k]:g} s): {kind.limits}",
                            parameter="cycle")
    lo = b.soc_min if soc_min is None else max(float(soc_min), b.soc_min)
    hi = b.soc_max if soc_max is None else min(float(soc_max), b.soc_max)
    if not hi > lo:
        raise EmsInputError(f"empty SOC band [{lo}, {hi}]", parameter="soc_band")
    grid = np.linspace(lo, hi, int(nx))
    s, bgrid, ocv, r_dis, r_chg = b.packed()
    at_grid = (lambda t: np.array([interp1_clamped(x, bgrid, t) for x in grid]))
    bounds = np.array([b.capacity_c, lo, hi, b.max_discharge_current_a, b.max_charge_current_a,
                       b.min_voltage_v, b.max_voltage_v, 0.0])
    cut = (lambda a: np.ascontiguousarray(a[:, :nu]))
    problem = DPProblem(plant, grid, np.arange(nu, dtype=float), cut(power), cut(fuel),
                        at_grid(ocv), at_grid(r_dis), at_grid(r_chg), bounds,
                        plant.demand.dt_s.copy(), cut(bad), ageing, off_controls=n_off)
    return problem, cut(index)


@njit(cache=True, error_model="numpy")
def forward_choice(x0, power, fuel, bad, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b, v_all,
                   lo_x, hi_x, lo_v, hi_v, grid0, dx, age_kg_per_life, temp_k, capacity_ah,
                   severity, choice):
    """Re-minimise at the true SOC, one step ahead on the cost-to-go; fills ``choice``.

    The control index per step of a :class:`~ems.dp.problem.DPProblem`, each
    :func:`ems.dp.solver.best_control` (with ``age_kg_per_life`` > 0 each pair's
    battery ageing after fuel + cost-to-go, as in the backward pass).
    """
    nu = power.shape[1]
    x = x0
    for k in range(power.shape[0]):
        j = best_control(x, soc_grid_b, ocv_b, rdis_b, rchg_b, power[k], fuel[k], bad[k], dt[k],
                         bounds, v_all[k + 1], lo_x[k + 1], lo_v[k + 1], hi_x[k + 1],
                         hi_v[k + 1], grid0, dx, age_kg_per_life, temp_k, capacity_ah, severity)
        if j < 0:
            # Off the feasible band (grid error near the lines): the least charge-consuming
            # control keeps the run going, the SOC where it is; the plant flags it.
            choice[k] = nu - 1
            continue
        choice[k] = j
        x = next_soc(x, interp1_clamped(x, soc_grid_b, ocv_b),
                     interp1_clamped(x, soc_grid_b, rdis_b),
                     interp1_clamped(x, soc_grid_b, rchg_b), power[k, j], dt[k], bounds)


def value_at_soc(x, v, lines, grid):
    """V_0 at the SOC x, with the boundary lines of step 0 (as the backward pass interpolates)."""
    nx = grid.size
    slope = np.empty(nx - 1)
    offset = np.empty(nx - 1)
    g0, dx = float(grid[0]), float(grid[1] - grid[0])
    cost_to_go_cells(v, lines["lo_x"][0], lines["lo_v"][0], lines["hi_x"][0], lines["hi_v"][0],
                     g0, dx, slope, offset)
    return float(cost_to_go(x, g0, dx, nx - 1, slope, offset, lines["lo_x"][0],
                            lines["hi_x"][0]))


def forward_layers(problem, battery, policy, soc0):
    """Follow the two-layer policy at the nearest grid point (engine state tracked)."""
    policy_off, policy_on = policy
    grid = problem.soc_grid
    dx = grid[1] - grid[0]
    n = problem.shape[0]
    choice = np.empty(n, dtype=np.int64)
    x = soc0
    on = False
    s, bgrid, bocv, brd, brc = battery.packed()
    for k in range(n):
        i = int(np.clip(np.rint((x - grid[0]) / dx), 0, grid.size - 1))
        j = int((policy_on if on else policy_off)[k, i])
        e = np.interp(x, bgrid, bocv)
        xn = next_soc(x, e, np.interp(x, bgrid, brd), np.interp(x, bgrid, brc),
                      problem.battery_power_w[k, j], problem.dt_s[k], problem.bounds)
        choice[k] = j
        on = j >= problem.off_controls
        if xn >= 0.0:
            x = xn
    return choice


def bound_and_choice(problem, battery, window, soc0, *, implementation="numba",
                     start_cost_kg=None):
    """Backward pass, the bound at ``soc0`` and the forward control choice of a DP problem.

    Controls 0 .. ``problem.off_controls`` - 1 are the engine off (the off layer with a
    start cost).

    Returns
    -------
    bound_kg : float
        V_0 at the initial SOC [kg].
    choice : ndarray of int (N,)
        The control index of each step.
    runtime_s : float
        Wall time of the backward pass [s].
    """
    n = problem.shape[0]
    t0 = time.perf_counter()
    with_starts = start_cost_kg is not None
    v0, policy, lines, v_all = backward(problem, window, implementation=implementation,
                                        keep_cost_to_go=not with_starts,
                                        start_cost_kg=start_cost_kg)
    runtime = time.perf_counter() - t0
    grid = problem.soc_grid
    if with_starts:
        return (float(np.interp(soc0, grid, v0)),
                forward_layers(problem, battery, policy, soc0), runtime)
    bound = value_at_soc(soc0, v0, lines, grid)
    choice = np.empty(n, dtype=np.int64)
    s, bgrid, bocv, brd, brc = battery.packed()
    forward_choice(soc0, problem.battery_power_w, problem.cost_kg, problem.apu_infeasible,
                   problem.dt_s, problem.bounds, bgrid, bocv, brd, brc, v_all, lines["lo_x"],
                   lines["hi_x"], lines["lo_v"], lines["hi_v"], float(grid[0]),
                   float(grid[1] - grid[0]), *ageing_arguments(problem), choice)
    return bound, choice, runtime


def solve_hybrid(plant, kind: HybridKind, *, nx: int = 1001, levels: int = 21,
                 final_soc="initial", initial_soc=None, final_tolerance: float | None = None,
                 implementation: str = "numba", start_cost_kg=None, prune: bool = True,
                 ageing_weight=0.0, ageing_params: AgeingParams = AgeingParams(),
                 ageing_prices: AgeingCostParams = AgeingCostParams(),
                 threads=None) -> HybridDPSolution:
    """The DP bound of a built plant of ``kind`` on its cycle (module docstring; the
    parameters are :func:`ems.dp.parallel.solve_parallel`'s)."""
    from ems.workers import numba_threads

    with numba_threads(threads):
        return _solve_hybrid(plant, kind, nx=nx, levels=levels, final_soc=final_soc,
                             initial_soc=initial_soc, final_tolerance=final_tolerance,
                             implementation=implementation, start_cost_kg=start_cost_kg,
                             prune=prune, ageing_weight=ageing_weight,
                             ageing_params=ageing_params, ageing_prices=ageing_prices)


def _solve_hybrid(plant, kind, *, nx, levels, final_soc, initial_soc, final_tolerance,
                  implementation, start_cost_kg, prune, ageing_weight, ageing_params,
                  ageing_prices) -> HybridDPSolution:
    """:func:`solve_hybrid` on the thread count already set."""
    b = plant.vehicle.battery
    soc0 = checked_soc(plant.vehicle.initial_soc if initial_soc is None else initial_soc)
    ageing = dp_ageing(plant.vehicle, ageing_weight, ageing_params, ageing_prices)
    prob, index = build_hybrid_problem(plant, kind, nx=nx, levels=levels, prune=prune,
                                       ageing=ageing if ageing.active else None)
    spacing = float(prob.soc_grid[1] - prob.soc_grid[0])
    tol = max(kind.final_tolerance if final_tolerance is None else float(final_tolerance),
              spacing)
    window = final_window(final_soc, soc0, b, tol)
    n, nx_, nu = prob.shape
    bound, choice, runtime = bound_and_choice(prob, b, window, soc0,
                                              implementation=implementation,
                                              start_cost_kg=start_cost_kg)
    if not np.isfinite(bound):
        raise EmsInputError(f"no sequence of the {nu} controls per step leads from SOC "
                            f"{soc0:.4f} into the final window [{window[0]:.4f}, "
                            f"{window[1]:.4f}] on {nx_} SOC points; widen final_tolerance "
                            f"(default {kind.final_tolerance:g}) or change nx / levels",
                            parameter="final_tolerance")
    rows = np.arange(n)
    controls, result = kind.replay(plant, levels, index[rows, choice], soc0)
    return HybridDPSolution(bound, result, window, runtime, (nx_, nu), controls, ageing.weight)


__all__ = ["OFF_CONTROLS", "CandidateArrays", "HybridDPSolution", "HybridKind", "bound_and_choice",
           "build_hybrid_problem", "forward_choice", "forward_layers",
           "solve_hybrid", "value_at_soc"]
