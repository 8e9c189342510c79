"""The DP solver: backward induction, then a forward re-simulation on the true state.

``solve(vehicle, cycle)`` returns the cycle-optimal fuel (the lower bound
every supervisor is measured against) together with a real trajectory of
the plant: the forward pass applies the optimal policy, interpolated at the
true (not snapped) SOC, through the same ``plant_step`` the simulator uses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numba import njit

from ems.cycles import DriveCycle, load as load_cycle
from ems.components.interpolation import interp1_clamped
from ems.ageing import AgeingCostParams, AgeingParams
from ems.components.ageing import SeverityParams, severity_packed
from ems.components.battery import terminal_current
from ems.dp.ageing import dp_ageing, pair_ageing_kg
from ems.dp.kernels import (backward_stage_numpy, backward_stages, backward_two_layer_numpy,
                            boundary_lines, cost_to_go, cost_to_go_cells, extreme_control,
                            line_costs, next_soc)
from ems.dp.problem import DPProblem, build_problem
from ems.errors import EmsInputError, checked_soc
from ems.layout import (APU_MODE_AT_POWER, APU_MODE_OFF, CONTROL_KEEP_ON, CONTROL_MODE,
                        CONTROL_POWER, N_CONTROL, N_WORK_COLUMNS, N_WORK_ROWS, ApuMode,
                        apu_control)
from ems.powertrains.plant import SOC, N_SIGNALS, N_STATE, Plant, build_plant, plant_step
from ems.simulate import Result, resolve_vehicle, result_from_arrays, run
from ems.workers import thread_chooser
# The policy's integer type sizes the memory estimate: defined in ems.limits, importable here.
from ems.limits import UINT16_CONTROLS, policy_dtype  # noqa: F401

#: Half-width of the final SOC window for an exact target [-]: 0.02 % SOC,
#: about 4 Wh on the 18 kWh seed 003 pack (about 1 g of fuel, 0.3 % of an
#: NEDC bound), so that "charge sustaining" does not lend the optimum charge.
FINAL_TOLERANCE = 2e-4
#: Grid points of the first, coarse pass that locates the optimal SOC band.
BAND_PILOT_NX = 201
#: Least margin of the SOC band around the pilot trajectory [-].
BAND_MIN_MARGIN = 0.02
#: The band counts as active when the trajectory comes this close to an edge
#: that is not the battery's own limit (fraction of the band's width).
BAND_ACTIVE_FRACTION = 0.05


def check_grid(n_steps: int, nx: int, nu: int, max_memory_bytes: float | None = None) -> None:
    """Refuse a grid too small to solve or one whose memory estimate passes the limit.

    Raises
    ------
    EmsInputError
        For ``nx`` below 3 or ``nu`` below 2 (:func:`ems.dp.problem.build_problem`
        needs them).
    EmsResourceError
        When :func:`ems.limits.dp_memory_bytes` is above ``max_memory_bytes``
        (default :data:`ems.limits.DP_MEMORY_BYTES`).
    """
    from ems import limits
    for name, value, low in (("nx", nx, 3), ("nu", nu, 2)):
        if int(value) != value or value < low:
            raise EmsInputError(f"{name} must be an integer >= {low}, got {value}",
                                parameter=f"--{name}")
    limits.check(limits.dp_memory_bytes(n_steps, nx, nu),
                 limits.DP_MEMORY_BYTES if max_memory_bytes is None else max_memory_bytes,
                 what=f"memory of the DP grid ({n_steps} steps x {nx} SOC points x {nu} "
                      "controls)", unit="bytes", flag="--max-memory-gb",
                 hint="use a smaller --nx/--nu")


@dataclass(frozen=True, eq=False)
class DPSolution:
    """Outcome of a DP solve.

    Attributes
    ----------
    bound_kg : float
        Optimal cost of the backward pass at the initial SOC [kg of fuel]; with
        an ageing objective, fuel plus w x the ageing's fuel equivalent [kg]
        (the fuel alone is the forward run's KPI).
    result : Result
        The forward re-simulation (a real plant trajectory); its KPIs are
        the reported bound (fuel, final SOC, APU on-time).
    final_window : tuple of float
        SOC window imposed at the end [-].
    runtime_s : float
        Wall time of the backward pass [s].
    grid : tuple of int
        (Nx, Nu).
    policy : ndarray (N, Nx) of uint16 (uint32 above 65536 controls)
        Optimal control index per step and grid point.
    soc_band : (float, float) or None
        SOC band the grid spans [-] (None: the battery's window).
    ageing_weight : float
        w of the objective fuel + w x ageing (0: fuel only).
    """

    bound_kg: float
    result: Result
    final_window: tuple
    runtime_s: float
    grid: tuple
    method: str
    policy: np.ndarray = field(repr=False)
    cost_to_go: np.ndarray | None = field(default=None, repr=False)
    soc_band: tuple | None = None
    ageing_weight: float = 0.0

    @property
    def kpis(self) -> Mapping:
        """KPIs of the forward re-simulation."""
        return self.result.kpis


def final_window(final_soc, soc0, battery, tol=FINAL_TOLERANCE) -> tuple[float, float]:
    """The final SOC window [-] of ``final_soc``: "initial" (``soc0`` +- ``tol``), "free"
    (the battery's window), a SOC (+- ``tol``, within the battery's window) or (low, high);
    a clear error for anything else or a window outside the battery's."""
    if isinstance(final_soc, str):
        if final_soc == "initial":
            return (soc0 - tol, soc0 + tol)
        if final_soc == "free":
            return (battery.soc_min, battery.soc_max)
        try:
            final_soc = float(final_soc)
        except ValueError:
            raise EmsInputError(f"final SOC must be 'initial', 'free', a number or a (low, "
                                f"high) window, got {final_soc!r}",
                                parameter="final_soc") from None
    if np.ndim(final_soc) == 0:
        x = float(final_soc)
        if not battery.soc_min <= x <= battery.soc_max:
            raise EmsInputError(f"final SOC {x} is outside the battery's window "
                                f"[{battery.soc_min}, {battery.soc_max}]", parameter="final_soc")
        window = (max(x - tol, battery.soc_min), min(x + tol, battery.soc_max))
    else:
        window = tuple(float(v) for v in final_soc)
        if len(window) != 2 or not window[0] <= window[1]:
            raise EmsInputError(f"final SOC window must be (low, high), got {final_soc!r}",
                                parameter="final_soc")
    if window[0] < battery.soc_min - 1e-12 or window[1] > battery.soc_max + 1e-12:
        raise EmsInputError(f"final SOC window {window} leaves the battery's window "
                            f"[{battery.soc_min}, {battery.soc_max}]", parameter="final_soc")
    return window


def _backward_all_onoff(prob_power, prob_fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis,
                        r_chg, v_final, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped,
                        lo_final, hi_final, start_cost, stop_cost, policy_off, policy_on, age,
                        off_controls=1):
    """Two layers (APU off / on at the start of the step) with start and stop costs
    (:func:`~ems.dp.kernels.backward_stages` with ``off_controls`` > 0), in blocks of
    stages between which the thread count is re-chosen as for one layer; (V_off, V_on)
    at step 0."""
    if off_controls < 1:
        raise EmsInputError(f"the APU (engine) state needs at least one off control, got "
                            f"off_controls={off_controls}", parameter="off_controls")
    n = dt.size
    nx = v_final.size
    nu = prob_power.shape[1]
    v_off = v_final.copy()
    v_on = v_final.copy()
    # Layer values along the boundary lines: the lower line runs the APU
    # (on layer), the upper line leaves it off.
    lo_on = np.empty(n + 1)
    hi_off = np.empty(n + 1)
    lo_on[n] = lo_final
    hi_off[n] = hi_final

    def block(k_stop, k_start):
        backward_stages(prob_power, prob_fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis,
                        r_chg, v_off, v_on, k_stop, k_start, lo_x, lo_step, hi_x, hi_step,
                        lo_clamped, hi_clamped, lo_on, hi_off, off_controls, start_cost,
                        stop_cost, policy_off, policy_on, False, np.empty((1, 1)), *age)
    chooser = thread_chooser()
    if chooser is None:
        block(0, n)
    else:
        grid = grid0 + dx * np.arange(nx)
        chooser.run(n, block, stage_work(grid, lo_x, hi_x, nu))
    return v_off, v_on


def stage_work(grid, lo_x, hi_x, nu):
    """Work of each backward stage, for :class:`ems.workers.ThreadChooser`: the grid states
    between its boundary lines (those evaluated) times the controls, plus a fixed part."""
    inside = (np.searchsorted(grid, hi_x[:-1], side="right")
              - np.searchsorted(grid, lo_x[:-1], side="left"))
    return np.maximum(inside, 0) * float(nu) + grid.size


def ageing_arguments(problem: DPProblem) -> tuple:
    """The kernels' ageing arguments (kg per life, temperature, capacity, packed model);
    a zero factor (fuel only) without an active ageing objective."""
    a = problem.ageing
    if a is None or not a.active:
        b = problem.plant.vehicle.battery
        return (0.0, float(b.ambient_temp_k), float(b.capacity_ah), _NO_SEVERITY)
    return (a.battery_kg_per_life, a.temp_k, a.capacity_ah, a.severity)


_NO_SEVERITY = severity_packed(SeverityParams())


@njit(cache=True, error_model="numpy")
def _line_ageing(power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b, lo_x, hi_x, lo_clamped,
                 hi_clamped, lo_step, hi_step, age_kg_per_life, temp_k, capacity_ah, severity):
    """Add the battery ageing of each boundary line's step to the line's step cost.

    A line that is not clamped to the window edge moves with its extreme
    control (:func:`~ems.dp.kernels.extreme_control`); its step then costs
    the stage cost plus the ageing at that pair, as any pair of the grid.
    """
    for k in range(dt.size):
        for side in range(2):
            clamped = lo_clamped[k] if side == 0 else hi_clamped[k]
            if clamped:
                continue
            x = lo_x[k] if side == 0 else hi_x[k]
            xn, j = extreme_control(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b,
                                    rchg_b)
            if j < 0:
                continue
            current = (x - xn) * (3600.0 * capacity_ah) / dt[k]
            extra = pair_ageing_kg(current, x, xn, dt[k], age_kg_per_life, temp_k, capacity_ah,
                                   severity)
            if side == 0:
                lo_step[k] += extra
            else:
                hi_step[k] += extra


def backward(problem: DPProblem, window, *, terminal_cost=None, method="boundary",
             implementation="numba", keep_cost_to_go=False, start_cost_kg=None,
             stop_cost_kg=None):
    """Backward induction; returns (V_0, policy, boundary data, cost-to-go or None).

    Parameters
    ----------
    problem : DPProblem
    window : (float, float)
        Final SOC window [-].
    terminal_cost : callable, optional
        Cost [kg] of ending at SOC x, for a free final SOC.
    method : {"boundary", "naive"}
        Boundary-line interpolation near the final constraint, or the plain
        grid interpolation (infeasible grid values spread to whole cells).
    implementation : {"numba", "numpy"}
        The compiled kernel or the vectorised NumPy reference.
    start_cost_kg, stop_cost_kg : float, optional
        Cost of starting / stopping the APU [kg of fuel]; when given, the
        APU state (off/on) becomes a discrete state (controls 0 ..
        ``problem.off_controls`` - 1 lead to the off layer) and the policy is
        returned as a pair (off layer, on layer). The NumPy reference of it is
        :func:`ems.dp.kernels.backward_two_layer_numpy`.
    """
    if method not in ("boundary", "naive"):
        raise EmsInputError(f"method must be 'boundary' or 'naive', got {method!r}",
                            parameter="method")
    if implementation not in ("numba", "numpy"):
        raise EmsInputError(f"implementation must be 'numba' or 'numpy', got {implementation!r}",
                            parameter="implementation")
    n, nx, nu = problem.shape
    grid = problem.soc_grid
    grid0, dx = float(grid[0]), float(grid[1] - grid[0])
    b = problem.plant.vehicle.battery
    s, bgrid, bocv, brd, brc = b.packed()
    lo_x = np.empty(n + 1)
    hi_x = np.empty(n + 1)
    lo_step = np.empty(n + 1)
    hi_step = np.empty(n + 1)
    lo_clamped = np.zeros(n + 1, dtype=np.bool_)
    hi_clamped = np.zeros(n + 1, dtype=np.bool_)
    if problem.ageing_active and implementation != "numba":
        raise EmsInputError("the ageing objective is solved by the numba kernel only (its "
                            "NumPy reference is the test's)", parameter="implementation")
    stage_cost = problem.cost_kg
    age = ageing_arguments(problem)
    crossed = boundary_lines(window[0], window[1], problem.battery_power_w, stage_cost,
                             problem.dt_s, problem.bounds, bgrid, bocv, brd, brc, lo_x, hi_x,
                             lo_step, hi_step, lo_clamped, hi_clamped)
    if crossed >= 0:
        t = problem.plant.demand.time_s[crossed]
        raise EmsInputError(
            f"no trajectory meets the final SOC window {window}: from step {crossed + 1} "
            f"(t = {t:g} s) the lowest SOC that full APU power ({problem.control_w[-1]:.0f} W) "
            f"brings back into the window ({lo_x[crossed]:.4f}) is above the highest that "
            f"battery-only driving brings down into it ({hi_x[crossed]:.4f}); the APU "
            "cannot make up the charge the rest of the cycle draws, or the window is too "
            "narrow", parameter="final_soc")
    if problem.ageing_active:
        _line_ageing(problem.battery_power_w, problem.dt_s, problem.bounds, bgrid, bocv, brd,
                     brc, lo_x, hi_x, lo_clamped, hi_clamped, lo_step, hi_step, *age)
    terminal = np.zeros(nx) if terminal_cost is None else np.asarray(terminal_cost(grid), float)
    v_final = np.where((grid >= window[0] - 1e-12) & (grid <= window[1] + 1e-12), terminal,
                       np.inf)
    # Line costs at the end: the terminal cost at the window's edges.
    lo_v = np.zeros(n + 1)
    hi_v = np.zeros(n + 1)
    if terminal_cost is not None:
        lo_v[n] = float(terminal_cost(np.array([window[0]]))[0])
        hi_v[n] = float(terminal_cost(np.array([window[1]]))[0])
    if method == "naive":
        # Plain grid: the "boundary" is the grid edge, valued by the grid.
        lo_x[:] = grid[0]
        hi_x[:] = grid[-1]
        lo_clamped[:] = True
        hi_clamped[:] = True
        lo_v[n] = v_final[0]
        hi_v[n] = v_final[-1]
    policy = np.empty((n, nx), dtype=policy_dtype(nu))
    v_all = np.empty((n + 1, nx) if keep_cost_to_go else (1, 1))
    if start_cost_kg is not None or stop_cost_kg is not None:
        if keep_cost_to_go:
            raise EmsInputError("the on/off state keeps no cost-to-go (its forward pass "
                                "follows the policy)", parameter="keep_cost_to_go")
        if implementation == "numpy":
            lines = dict(lo_x=lo_x, hi_x=hi_x, lo_step=lo_step, hi_step=hi_step,
                         lo_clamped=lo_clamped, hi_clamped=hi_clamped, lo_v=lo_v, hi_v=hi_v)
            v_off, v_on, p_off, p_on = backward_two_layer_numpy(
                problem, v_final, lines, float(start_cost_kg or 0.0), float(stop_cost_kg or 0.0))
            return v_off, (p_off, p_on), dict(lo_x=lo_x, hi_x=hi_x), v_on
        policy_on = np.empty((n, nx), dtype=policy_dtype(nu))
        if problem.ageing_active:
            start_cost_kg = float(start_cost_kg or 0.0) + problem.ageing.fc_start_kg
        v_off, v_on = _backward_all_onoff(
            problem.battery_power_w, stage_cost, problem.apu_infeasible, problem.dt_s,
            problem.bounds, grid0, dx, problem.ocv_v, problem.r_discharge_ohm,
            problem.r_charge_ohm, v_final, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped,
            lo_v[n], hi_v[n], float(start_cost_kg or 0.0), float(stop_cost_kg or 0.0), policy,
            policy_on, age, problem.off_controls)
        lines = dict(lo_x=lo_x, hi_x=hi_x)
        return v_off, (policy, policy_on), lines, v_on
    if implementation == "numba":
        v0 = v_final.copy()
        if keep_cost_to_go:
            v_all[n] = v0

        def block(k_stop, k_start):
            # One layer: off_controls 0, V in v0 (the "off" outputs the same arrays).
            backward_stages(problem.battery_power_w, stage_cost, problem.apu_infeasible,
                            problem.dt_s, problem.bounds, grid0, dx, problem.ocv_v,
                            problem.r_discharge_ohm, problem.r_charge_ohm, v0, v0, k_stop,
                            k_start, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped, lo_v,
                            hi_v, 0, 0.0, 0.0, policy, policy, keep_cost_to_go, v_all, *age)
        chooser = thread_chooser()
        if chooser is None:
            block(0, n)
        else:
            chooser.run(n, block, stage_work(grid, lo_x, hi_x, nu))
    else:
        v_next = v_final.copy()
        if keep_cost_to_go:
            v_all[n] = v_next
        for k in range(n - 1, -1, -1):
            v_out, pol = backward_stage_numpy(
                v_next, lo_x[k + 1], lo_v[k + 1], hi_x[k + 1], hi_v[k + 1], grid0, dx,
                problem.ocv_v, problem.r_discharge_ohm, problem.r_charge_ohm,
                problem.battery_power_w[k], problem.fuel_kg[k], problem.apu_infeasible[k],
                problem.dt_s[k], problem.bounds)
            policy[k] = pol
            line_costs(k, v_out, v_out, lo_step, hi_step, lo_clamped, hi_clamped, lo_v, hi_v)
            if keep_cost_to_go:
                v_all[k] = v_out
            v_next = v_out
        v0 = v_next
    lines = dict(lo_x=lo_x, hi_x=hi_x, lo_v=lo_v, hi_v=hi_v)
    return v0, policy, lines, (v_all if keep_cost_to_go else None)


@njit(cache=True, error_model="numpy")
def best_control(x, soc_grid_b, ocv_b, rdis_b, rchg_b, power, fuel, apu_bad, dt, bounds,
                 v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, age_kg_per_life, temp_k,
                 capacity_ah, severity):
    """Bellman minimisation at a true (off-grid) SOC; -1 when nothing is feasible.

    ``fuel`` is the stage cost; ``age_kg_per_life`` > 0 adds the battery
    ageing of each pair, in the backward stage's order (after the cost-to-go).
    """
    e = interp1_clamped(x, soc_grid_b, ocv_b)
    rd = interp1_clamped(x, soc_grid_b, rdis_b)
    rc = interp1_clamped(x, soc_grid_b, rchg_b)
    ncell = v_next.size - 1
    slope = np.empty(ncell)
    offset = np.empty(ncell)
    cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset)
    best = np.inf
    best_j = -1
    for j in range(power.size):
        if apu_bad[j]:
            continue
        xn = next_soc(x, e, rd, rc, power[j], dt, bounds)
        if xn < 0.0:
            continue
        c = fuel[j] + cost_to_go(xn, grid0, dx, ncell, slope, offset, lo_x, hi_x)
        if age_kg_per_life > 0.0:
            p = power[j]
            current = terminal_current(e, rd if p >= 0.0 else rc, p)
            c += pair_ageing_kg(current, x, xn, dt, age_kg_per_life, temp_k, capacity_ah,
                                severity)
        if c < best:
            best = c
            best_j = j
    return best_j


class DPReminimiser:
    """Forward pass that re-minimises the Bellman equation at the true SOC.

    Uses the stored cost-to-go of every stage (N x Nx values); the control
    is always one of the grid's APU levels and the state is never snapped,
    so the trajectory is the plant's own.
    """

    name = "dp"

    def __init__(self, problem: DPProblem, v_all, lines):
        self.problem, self.v_all, self.lines = problem, v_all, lines
        b = problem.plant.vehicle.battery
        _, self.bgrid, self.bocv, self.brd, self.brc = b.packed()

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        p, k, lines = self.problem, obs.k, self.lines
        g = p.soc_grid
        j = best_control(obs.soc, self.bgrid, self.bocv, self.brd, self.brc,
                         p.battery_power_w[k], p.cost_kg[k], p.apu_infeasible[k], p.dt_s[k],
                         p.bounds, self.v_all[k + 1], lines["lo_x"][k + 1],
                         lines["lo_v"][k + 1], lines["hi_x"][k + 1], lines["hi_v"][k + 1],
                         g[0], g[1] - g[0], *ageing_arguments(p))
        if j < 0:
            # Off the feasible band (round-off at its edge): steer back to it.
            j = p.control_w.size - 1 if obs.soc < lines["lo_x"][k] else 0
        power = p.control_w[j]
        return apu_control(ApuMode.AT_POWER if power > 0 else ApuMode.OFF, power)


@njit(cache=True, error_model="numpy")
def _forward_reminimise(x0, p_bus, dt_plant, pack, offs, shp, dc, soc_grid_b, ocv_b, rdis_b,
                        rchg_b, power, fuel, apu_bad, dt, bounds, v_all, lo_x, lo_v, hi_x, hi_v,
                        grid0, dx, control_w, sig_out, x_out, codes, age_kg_per_life, temp_k,
                        capacity_ah, severity):
    """:class:`DPReminimiser` run through the plant in one compiled loop.

    The same decisions (:func:`best_control` at the true SOC, the same
    fallback off the band) and the same ``plant_step`` calls as
    ``run(plant, DPReminimiser(...), soc0, loop="python")``, so the two give
    identical arrays (a test checks it); on a 3 h cycle the Python loop
    took about as long as the backward pass.
    """
    n = p_bus.size
    x = x0.copy()
    u = np.zeros(N_CONTROL)
    sig = np.empty(sig_out.shape[1])
    xn = np.empty(x0.size)
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    x_out[0] = x
    nu = control_w.size
    for k in range(n):
        j = best_control(x[SOC], soc_grid_b, ocv_b, rdis_b, rchg_b, power[k], fuel[k],
                         apu_bad[k], dt[k], bounds, v_all[k + 1], lo_x[k + 1], lo_v[k + 1],
                         hi_x[k + 1], hi_v[k + 1], grid0, dx, age_kg_per_life, temp_k,
                         capacity_ah, severity)
        if j < 0:
            j = nu - 1 if x[SOC] < lo_x[k] else 0
        p = control_w[j]
        u[CONTROL_MODE] = APU_MODE_AT_POWER if p > 0 else APU_MODE_OFF
        u[CONTROL_POWER] = p
        u[CONTROL_KEEP_ON] = 0.0
        codes[k] = plant_step(x, u, p_bus[k], dt_plant[k], pack, offs, shp, dc, sig, xn, work)
        sig_out[k] = sig
        x[:] = xn
        x_out[k + 1] = x


def forward_reminimise(problem: DPProblem, v_all, lines, soc0: float) -> Result:
    """The re-minimising forward pass (:class:`DPReminimiser`) as one compiled loop."""
    plant = problem.plant
    d = plant.demand
    n = d.n_steps
    b = plant.vehicle.battery
    _, bgrid, bocv, brd, brc = b.packed()
    sig = np.empty((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    g = problem.soc_grid
    _forward_reminimise(plant.initial_state(soc0), d.bus_power_w, d.dt_s, *plant.arrays, bgrid,
                        bocv, brd, brc, problem.battery_power_w, problem.cost_kg,
                        problem.apu_infeasible, problem.dt_s, problem.bounds, v_all,
                        lines["lo_x"], lines["lo_v"], lines["hi_x"], lines["hi_v"], float(g[0]),
                        float(g[1] - g[0]), problem.control_w, sig, states, codes,
                        *ageing_arguments(problem))
    return result_from_arrays(plant, DPReminimiser.name, sig, states, codes)


class DPPolicy:
    """The optimal policy as a supervisor: interpolated at the true SOC.

    Between two grid points the APU power is interpolated linearly; between
    a boundary line and the first grid point inside, toward the line's
    control (full APU power on the lower line, off on the upper).
    """

    name = "dp"

    def __init__(self, problem: DPProblem, policy, lines):
        self.problem = problem
        # One policy, or (off layer, on layer) with the APU state as a state.
        self.layers = policy if isinstance(policy, tuple) else (policy, policy)
        self.lines = lines

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        p = self.problem
        k = obs.k
        grid = p.soc_grid
        control = p.control_w
        lo, hi = self.lines["lo_x"][k], self.lines["hi_x"][k]
        x = min(max(obs.soc, lo), hi)
        dx = grid[1] - grid[0]
        i = int(np.clip(np.floor((x - grid[0]) / dx), 0, grid.size - 2))
        xl, xr = grid[i], grid[i + 1]
        policy = self.layers[1 if obs.state[3] > 0.5 else 0]
        ul, ur = control[policy[k, i]], control[policy[k, i + 1]]
        if xl < lo:
            xl, ul = lo, control[-1]
        if xr > hi:
            xr, ur = hi, 0.0
        w = 0.0 if xr <= xl else (x - xl) / (xr - xl)
        power = ul + w * (ur - ul)
        # Snap tiny interpolated powers to off: a genset or stack is either off
        # or delivering at least its smallest grid level.
        if power < 0.5 * control[1]:
            return apu_control()
        return apu_control(ApuMode.AT_POWER, power)


def solve(vehicle, cycle, *, nx: int = 1001, nu: int = 101, final_soc="initial",
          initial_soc=None, terminal_cost=None, method="boundary", implementation="numba",
          keep_cost_to_go=None, start_cost_kg=None, stop_cost_kg=None,
          final_tolerance=FINAL_TOLERANCE, forward="reminimise", soc_band="auto",
          plant: Plant | None = None, max_memory_bytes: float | None = None,
          threads=None, ageing_weight=0.0, ageing_params: AgeingParams = AgeingParams(),
          ageing_prices: AgeingCostParams = AgeingCostParams()) -> DPSolution:
    """The cycle-optimal fuel of a series or fuel-cell hybrid (DP lower bound).

    Parameters
    ----------
    vehicle : Vehicle, str or path
    cycle : DriveCycle, str or path
    nx, nu : int
        SOC grid points and APU power levels.
    final_soc : "initial", "free", float or (low, high)
        Charge-sustaining (initial SOC +- ``final_tolerance``), free within the
        battery window (add ``terminal_cost``), a target SOC (+- the same)
        or a window.
    initial_soc : float, optional
        Default: the vehicle's.
    terminal_cost : callable, optional
        Cost [kg] of a final SOC (array -> array), for ``final_soc="free"``.
    method : {"boundary", "naive"}
        Final-constraint handling (see :func:`backward`).
    implementation : {"numba", "numpy"}
    keep_cost_to_go : bool, optional
        Keep V_k for every step (memory N x Nx x 8 bytes, 9 MB for NEDC at
        Nx = 1001); default: when the forward pass needs it.
    forward : {"reminimise", "policy"}
        Forward pass: re-minimise the Bellman equation at the true SOC with
        the stored cost-to-go (default; exact controls of the grid), or
        interpolate the stored policy (needs only the N x Nx integer policy;
        used with APU start costs).
    start_cost_kg, stop_cost_kg : float, optional
        APU start and stop costs [kg]; make the APU state a discrete state.
    final_tolerance : float
        Half-width of the final window for an exact target [-].
    soc_band : "auto", "battery" or (low, high)
        SOC span of the grid. ``"auto"`` (default): a coarse pilot solve
        (:data:`BAND_PILOT_NX` points over the battery window) locates the
        optimal trajectory, the grid then spans it with a margin, and the
        solve is repeated with a wider band whenever its trajectory comes
        near a band edge that is not the battery's limit (the band is then
        a constraint that binds). The point: linear interpolation of the
        cost-to-go charges a "spread" of about V'' dx per unit of SOC moved
        up and down, an error of first order in the spacing that sums over
        every step; on NEDC a band 17 times narrower than the window takes
        the default grid from 1.1 % to within 0.05 % of the converged bound
        (``docs/validation.md``). ``"battery"``: the whole window.
    max_memory_bytes : float, optional
        Refuse a grid whose estimated memory is above this (default
        :data:`ems.limits.DP_MEMORY_BYTES`), before allocating it.
    threads : int, optional
        numba threads of the backward pass. Default: the cores free when the
        solve starts (:class:`ems.workers.numba_threads`), then one thread or
        all of them per block of stages, whichever the blocks run faster on
        (:class:`ems.workers.ThreadChooser`), so a busy machine, or a job
        that starts during the solve, does not stall every stage on a
        descheduled thread. An int fixes the count. Results do not depend on it.
    ageing_weight : float
        w >= 0 of the objective fuel + w x ageing cost as equivalent fuel [kg]
        (:func:`ems.ageing.ageing_cost_kg`; :mod:`ems.dp.ageing` lists the
        terms). 0 (default): the fuel DP, bit for bit.
    ageing_params, ageing_prices : AgeingParams, AgeingCostParams
        Ageing model and prices of the objective (:mod:`ems.ageing`).
    """
    from ems.workers import numba_threads

    with numba_threads(threads):
        return _solve(vehicle, cycle, nx=nx, nu=nu, final_soc=final_soc,
                      initial_soc=initial_soc, terminal_cost=terminal_cost, method=method,
                      implementation=implementation, keep_cost_to_go=keep_cost_to_go,
                      start_cost_kg=start_cost_kg, stop_cost_kg=stop_cost_kg,
                      final_tolerance=final_tolerance, forward=forward, soc_band=soc_band,
                      plant=plant, max_memory_bytes=max_memory_bytes,
                      ageing_weight=ageing_weight, ageing_params=ageing_params,
                      ageing_prices=ageing_prices)


def _solve(vehicle, cycle, *, nx, nu, final_soc, initial_soc, terminal_cost, method,
           implementation, keep_cost_to_go, start_cost_kg, stop_cost_kg, final_tolerance,
           forward, soc_band, plant, max_memory_bytes, ageing_weight=0.0,
           ageing_params=AgeingParams(), ageing_prices=AgeingCostParams()) -> DPSolution:
    """:func:`solve` on the thread count already set."""
    vehicle = resolve_vehicle(vehicle)
    if plant is None:
        cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
        plant = build_plant(vehicle, cycle)
    check_grid(plant.demand.n_steps, nx, nu, max_memory_bytes)
    soc0 = checked_soc(vehicle.initial_soc if initial_soc is None else initial_soc)
    b = vehicle.battery
    window = final_window(final_soc, soc0, b, final_tolerance)
    if forward not in ("reminimise", "policy"):
        raise EmsInputError(f"forward must be 'reminimise' or 'policy', got {forward!r}",
                            parameter="forward")
    ageing = dp_ageing(vehicle, ageing_weight, ageing_params, ageing_prices)
    options = dict(window=window, soc0=soc0, terminal_cost=terminal_cost, method=method,
                   implementation=implementation, keep_cost_to_go=keep_cost_to_go,
                   start_cost_kg=start_cost_kg, stop_cost_kg=stop_cost_kg, forward=forward,
                   ageing=(ageing, ageing_params, ageing_prices))
    if isinstance(soc_band, str):
        if soc_band == "battery":
            return _solve_on(plant, nx, nu, None, **options)
        if soc_band != "auto":
            raise EmsInputError(f"soc_band must be 'auto', 'battery' or (low, high), got "
                                f"{soc_band!r}", parameter="soc_band")
    else:
        try:
            lo, hi = (float(v) for v in soc_band)
        except (TypeError, ValueError):
            raise EmsInputError(f"soc_band must be 'auto', 'battery' or (low, high), got "
                                f"{soc_band!r}", parameter="soc_band") from None
        return _solve_on(plant, nx, nu, (lo, hi), **options)
    if nx <= BAND_PILOT_NX or method == "naive":
        return _solve_on(plant, nx, nu, None, **options)
    pilot = _solve_on(plant, BAND_PILOT_NX, nu, None, **options)
    soc = pilot.result.soc
    lo = min(float(soc.min()), window[0], soc0)
    hi = max(float(soc.max()), window[1], soc0)
    margin = max(0.5 * (hi - lo), BAND_MIN_MARGIN)
    while True:
        band = (max(lo - margin, b.soc_min), min(hi + margin, b.soc_max))
        whole = band[0] <= b.soc_min and band[1] >= b.soc_max
        try:
            sol = _solve_on(plant, nx, nu, None if whole else band, **options)
        except EmsInputError:
            if whole:
                raise
            margin *= 2.0  # the band itself may make the window unreachable
            continue
        if whole or not _band_active(sol.result.soc, band, b):
            return sol
        lo, hi = min(lo, float(sol.result.soc.min())), max(hi, float(sol.result.soc.max()))
        margin *= 2.0


def _band_active(soc, band, battery) -> bool:
    """Whether a trajectory comes near an edge of the band that is not the battery's own."""
    edge = BAND_ACTIVE_FRACTION * (band[1] - band[0])
    low = band[0] > battery.soc_min and soc.min() < band[0] + edge
    high = band[1] < battery.soc_max and soc.max() > band[1] - edge
    return bool(low or high)


def _solve_on(plant, nx, nu, band, *, window, soc0, terminal_cost, method, implementation,
              keep_cost_to_go, start_cost_kg, stop_cost_kg, forward, ageing) -> DPSolution:
    """One backward pass and forward re-simulation on a grid over ``band`` (None: the window)."""
    lo, hi = (None, None) if band is None else band
    terms, ageing_params, ageing_prices = ageing
    problem = build_problem(plant, nx=nx, nu=nu, soc_min=lo, soc_max=hi, align_to=soc0,
                            ageing=terms, ageing_params=ageing_params,
                            ageing_prices=ageing_prices)
    layered = start_cost_kg is not None or stop_cost_kg is not None
    if layered:
        forward = "policy"
    if keep_cost_to_go is None:
        keep_cost_to_go = forward == "reminimise"
    if forward == "reminimise" and not keep_cost_to_go:
        raise EmsInputError("the re-minimising forward pass needs keep_cost_to_go=True",
                            parameter="keep_cost_to_go")
    t0 = time.perf_counter()
    v0, policy, lines, v_all = backward(problem, window, terminal_cost=terminal_cost,
                                        method=method, implementation=implementation,
                                        keep_cost_to_go=keep_cost_to_go,
                                        start_cost_kg=start_cost_kg, stop_cost_kg=stop_cost_kg)
    runtime = time.perf_counter() - t0
    grid = problem.soc_grid
    if soc0 < lines["lo_x"][0] - 1e-12:
        raise EmsInputError(f"no trajectory meets the final SOC window {window}: from step 1 "
                            f"(t = {plant.demand.time_s[0]:g} s) even the APU at full power "
                            f"({problem.control_w[-1]:.0f} W) all along cannot bring SOC "
                            f"{soc0} there; it needs at least {lines['lo_x'][0]:.4f} at the "
                            "start", parameter="final_soc")
    if soc0 > lines["hi_x"][0] + 1e-12:
        raise EmsInputError(f"no trajectory meets the final SOC window {window}: from step 1 "
                            f"driving on the battery alone (APU off) cannot bring SOC {soc0} "
                            f"down there; it needs at most {lines['hi_x'][0]:.4f} at the start",
                            parameter="final_soc")
    bound = float(np.interp(soc0, grid, v0))
    if not np.isfinite(bound):
        raise EmsInputError(f"no feasible trajectory from SOC {soc0} to the window {window} "
                            "on this grid (battery current, voltage or SOC limits); try a finer "
                            "SOC grid", parameter="nx")
    if forward == "reminimise":
        result = forward_reminimise(problem, v_all, lines, soc0)
    else:
        result = run(plant, DPPolicy(problem, policy, lines), soc0, loop="python")
    if isinstance(policy, tuple):
        policy = np.stack(policy)
    return DPSolution(bound, result, window, runtime, (nx, nu), method, policy, v_all,
                      None if band is None else (float(grid[0]), float(grid[-1])),
                      terms.weight)
