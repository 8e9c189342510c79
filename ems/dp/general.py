"""DP over two continuous states: SOC x RC voltage (or battery temperature).

For the Thevenin and electro-thermal battery levels the RC voltage (or the
temperature) is a second state, and for a fuel cell behind a step-up
converter the APU power depends on the battery voltage. This solver makes
no simplification: every (state, control) pair is advanced by the plant's
own ``plant_step``, and the cost-to-go is interpolated bilinearly
(multilinear interpolation in two states). Infeasible pairs and states
outside the final window cost a large finite penalty (DPM's "myInf"),
so that a grid cell touching one infeasible corner is not lost as a whole;
any cost above :data:`INFEASIBLE_KG` is reported as infeasible. That is the
penalty method whose distortion near constraint edges the SOC-only solver
removes with boundary lines; here it is the price of the second state. The forward pass re-minimises at the true
state with the stored cost-to-go, so the reported trajectory is the plant's.

It is slower than the SOC-only kernel (one full plant step per pair), meant
for coarse grids and short cycles, and as the reference for what the
second state changes.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, prange

from ems.cycles import DriveCycle, load as load_cycle
from ems.dp.solver import DPSolution, FINAL_TOLERANCE, _final_window
from ems.errors import EmsInputError
from ems.powertrains.plant import N_SIGNALS, N_STATE, S_FUEL, build_plant, plant_step
from ems.simulate import resolve_vehicle, run

SECOND_STATES = {"v_rc": 1, "temp": 2}
#: Cost of an infeasible step or final state [kg]; totals above INFEASIBLE_KG are infeasible.
PENALTY_KG = 1.0e4
INFEASIBLE_KG = 1.0e3


@njit(cache=True, error_model="numpy", inline="always")
def _bilinear(v, x, y, x0, dx, y0, dy):
    nx, ny = v.shape
    fx = (x - x0) / dx
    fy = (y - y0) / dy
    if fx < -1e-9 or fx > nx - 1 + 1e-9 or fy < -1e-9 or fy > ny - 1 + 1e-9:
        return np.inf
    i = min(max(int(fx), 0), nx - 2)
    j = min(max(int(fy), 0), ny - 2)
    wx = min(max(fx - i, 0.0), 1.0)
    wy = min(max(fy - j, 0.0), 1.0)
    a, b, c, d = v[i, j], v[i + 1, j], v[i, j + 1], v[i + 1, j + 1]
    return (a * (1 - wx) + b * wx) * (1 - wy) + (c * (1 - wx) + d * wx) * wy


@njit(cache=True, error_model="numpy", inline="always")
def _evaluate(x, u, p_bus, dt, pack, offs, shp, dc, v_next, second, x0, dx, y0, dy, sig, xn,
              work):
    code = plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
    if code != 0:
        return PENALTY_KG
    return min(sig[S_FUEL] * dt + _bilinear(v_next, xn[0], xn[second], x0, dx, y0, dy),
               PENALTY_KG)


@njit(cache=True, error_model="numpy", parallel=True)
def _stage(v_next, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack, offs, shp,
           dc, v_out, policy_out):
    nx = soc_grid.size
    ny = y_grid.size
    x0, dx = soc_grid[0], soc_grid[1] - soc_grid[0]
    y0, dy = y_grid[0], y_grid[1] - y_grid[0]
    for flat in prange(nx * ny):
        i = flat // ny
        j = flat % ny
        sig = np.empty(N_SIGNALS)
        xn = np.empty(N_STATE)
        work = np.empty((2, 8))
        x = base_state.copy()
        x[0] = soc_grid[i]
        x[second] = y_grid[j]
        u = np.zeros(3)
        best = np.inf
        arg = 0
        for c in range(controls.size):
            u[0] = 1.0 if controls[c] > 0.0 else 0.0
            u[1] = controls[c]
            cost = _evaluate(x, u, p_bus, dt, pack, offs, shp, dc, v_next, second, x0, dx, y0,
                             dy, sig, xn, work)
            if cost < best:
                best = cost
                arg = c
        v_out[i, j] = best
        policy_out[i, j] = arg


class _Reminimiser:
    """Forward pass: at the true state, the control minimising stage cost + V_{k+1}."""

    name = "dp_general"

    def __init__(self, plant, v_all, soc_grid, y_grid, second, controls):
        self.plant, self.v_all = plant, v_all
        self.soc_grid, self.y_grid, self.second, self.controls = soc_grid, y_grid, second, controls

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        d = self.plant.demand
        k = obs.k
        sig = np.empty(N_SIGNALS)
        xn = np.empty(N_STATE)
        g, y = self.soc_grid, self.y_grid
        best, arg = np.inf, 0.0
        for c in self.controls:
            u = np.array([1.0 if c > 0 else 0.0, c, 0.0])
            cost = _evaluate(obs.state, u, float(d.bus_power_w[k]), float(d.dt_s[k]),
                             *self.plant.arrays, self.v_all[k + 1], self.second, g[0],
                             g[1] - g[0], y[0], y[1] - y[0], sig, xn, np.empty((2, 8)))
            if cost < best:
                best, arg = cost, c
        return np.array([1.0 if arg > 0 else 0.0, arg, 0.0])


def solve_general(vehicle, cycle, *, nx=41, ny=9, nu=21, second="v_rc", second_range=None,
                  soc_range=None, final_soc="initial", initial_soc=None,
                  final_tolerance=FINAL_TOLERANCE, terminal_cost=None) -> DPSolution:
    """DP bound over SOC x a second continuous state with the full plant step.

    Parameters
    ----------
    vehicle, cycle :
        As :func:`ems.dp.solve`.
    nx, ny, nu : int
        SOC points, points of the second state, APU power levels.
    second : {"v_rc", "temp"}
        RC voltage [V] (Thevenin levels) or battery temperature [K] (thermal).
    second_range : (float, float), optional
        Grid range of the second state; default +-(R1 x the largest current)
        for the RC voltage, ambient .. ambient + 30 K for the temperature.
    soc_range : (float, float), optional
        SOC span of the grid (default the battery window). A span that just
        covers the reachable SOCs keeps the grid fine where it matters.
    final_soc, initial_soc, final_tolerance, terminal_cost :
        As :func:`ems.dp.solve`.
    """
    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    if second not in SECOND_STATES:
        raise EmsInputError(f"second state must be one of {', '.join(SECOND_STATES)}, got "
                            f"{second!r}", parameter="second")
    if not vehicle.has_apu:
        raise EmsInputError(f"the DP bound needs an APU; {vehicle.name} is {vehicle.kind}",
                            parameter="vehicle")
    plant = build_plant(vehicle, cycle)
    if plant.demand.infeasible.any():
        raise EmsInputError("the drivetrain cannot follow the cycle: "
                            + plant.demand.first_infeasible(), parameter="cycle")
    b = vehicle.battery
    axis = SECOND_STATES[second]
    if second_range is None:
        if second == "v_rc":
            i_max = min(b.max_discharge_current_a, 3 * b.capacity_ah)
            half = max(b.r1_ohm * i_max, 1e-3)
            second_range = (-half, half)
        else:
            second_range = (b.ambient_temp_k, b.ambient_temp_k + 30.0)
    soc0 = vehicle.initial_soc if initial_soc is None else float(initial_soc)
    window = _final_window(final_soc, soc0, b, final_tolerance)
    lo, hi = (b.soc_min, b.soc_max) if soc_range is None else soc_range
    soc_grid = np.linspace(max(lo, b.soc_min), min(hi, b.soc_max), nx)
    y_grid = np.linspace(second_range[0], second_range[1], ny)
    controls = np.linspace(0.0, plant.apu_max_power_w, nu)
    d = plant.demand
    n = d.n_steps
    v_all = np.empty((n + 1, nx, ny))
    inside = (soc_grid >= window[0] - 1e-12) & (soc_grid <= window[1] + 1e-12)
    if not inside.any():
        raise EmsInputError(f"no SOC grid point lies in the final window {window}; widen it "
                            "or refine nx", parameter="final_soc")
    terminal = np.zeros(nx) if terminal_cost is None else np.asarray(terminal_cost(soc_grid),
                                                                     float)
    v_all[n] = np.where(inside, terminal, PENALTY_KG)[:, None] * np.ones((1, ny))
    policy = np.empty((n, nx, ny), dtype=np.uint16)
    base = plant.initial_state(soc0)
    t0 = time.perf_counter()
    for k in range(n - 1, -1, -1):
        _stage(v_all[k + 1], soc_grid, y_grid, axis, base, controls, float(d.bus_power_w[k]),
               float(d.dt_s[k]), *plant.arrays, v_all[k], policy[k])
        if not (v_all[k] < INFEASIBLE_KG).any():
            raise EmsInputError(f"no trajectory meets the final SOC window {window}: the set of "
                                f"states that reach it is empty from step {k + 1} "
                                f"(t = {d.time_s[k]:g} s) on", parameter="final_soc")
    runtime = time.perf_counter() - t0
    y0 = base[axis]
    g = soc_grid
    bound = float(_bilinear(v_all[0], soc0, y0, g[0], g[1] - g[0], y_grid[0],
                            y_grid[1] - y_grid[0]))
    if not bound < INFEASIBLE_KG:
        raise EmsInputError(f"the initial state (SOC {soc0}) cannot reach the final window "
                            f"{window} on this grid", parameter="initial_soc")
    result = run(plant, _Reminimiser(plant, v_all, soc_grid, y_grid, axis, controls), soc0,
                 loop="python")
    return DPSolution(bound, result, window, runtime, (nx, ny, nu), "grid", policy, v_all)
