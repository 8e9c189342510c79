"""DP over two continuous states: SOC x RC voltage (or battery temperature).

For the Thevenin and electro-thermal battery levels the RC voltage (or the
temperature) is a second state, and for a fuel cell behind a step-up
converter the APU power depends on the battery voltage. This solver makes
no simplification: every (state, control) pair is advanced by the plant's
own ``plant_step``, and the cost-to-go is interpolated bilinearly
(multilinear interpolation in two states). Infeasible pairs cost a large
finite penalty (DPM's "myInf"), so that a grid cell touching one infeasible
corner is not lost as a whole; any cost above :data:`INFEASIBLE_KG` is
reported as infeasible. The final SOC window is not such a penalty: it is
an exact L1 penalty, evaluated at the true next SOC on the last step, so no
grid node needs to lie in a narrow window. The SOC grid spans a band around
the optimum of a pilot SOC-only solve. The forward pass re-minimises at
the true state with the stored cost-to-go, so the reported trajectory is
the plant's.

It is slower than the SOC-only kernel (one full plant step per pair, about
0.4 us), and its backward value is a reference rather than a certified bound
(``docs/validation.md``). The default ``kernel="fast"`` computes the same
numbers with less work: with a bypassed step-up converter the tied stack
point (a bisection, 60 battery steps) depends on the state and not on the
control, so it is found once per state and step instead of once per pair
(a memo in the plant step's scratch array); and a pair's plant step depends
on the step only through the demand, so a stage whose bus power and step
length equal the previous stage's reuses its plant steps and only
interpolates the new cost-to-go (the AGV cycle holds its demand on 90 % of
its steps). ``kernel="reference"`` runs one independent plant step per pair
(``benchmarks/bench_general_dp.py`` compares them).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from numba import get_num_threads, njit, prange, set_num_threads

from ems.components.fuel_cell import H2_LHV_J_PER_KG
from ems.cycles import DriveCycle, load as load_cycle
from ems.layout import N_WORK_COLUMNS, N_WORK_MEMO_ROWS, N_WORK_ROWS, WORK_TIED
from ems.layout import (APU_MODE_AT_POWER, APU_MODE_OFF, CONTROL_MODE, CONTROL_POWER,
                        N_CONTROL)
from ems.dp.solver import (BAND_MIN_MARGIN, DPSolution, FINAL_TOLERANCE, final_window,
                           policy_dtype, solve)
from ems.errors import EmsInputError
from ems.components.ageing import battery_life_fraction_packed
from ems.dp.ageing import fuel_cell_event_costs
from ems.strategies.control import set_control
from ems.powertrains.plant import (N_SIGNALS, N_STATE, S_FUEL, S_IBATT, SOC, TEMP, build_plant,
                                   plant_step)
from ems.simulate import resolve_vehicle, run
from ems.strategies.imposed import Imposed
from ems.workers import thread_chooser

SECOND_STATES = {"v_rc": 1, "temp": 2}
KERNELS = ("fast", "reference")
#: Cost of an infeasible step or final state [kg]; totals above INFEASIBLE_KG are infeasible.
PENALTY_KG = 1.0e4
INFEASIBLE_KG = 1.0e3
_NOT_FINAL = np.zeros(4)
#: Layout of the ageing array of the kernels: w x equivalent fuel per battery life [kg] (0:
#: fuel only), pack capacity [A h], then the packed severity model (ems.dp.ageing).
AGE_KG_PER_LIFE, AGE_CAPACITY_AH, AGE_SEVERITY = 0, 1, 2
_NO_AGEING = np.zeros(AGE_SEVERITY)


@njit(cache=True, error_model="numpy", inline="always")
def _stage_rate(fuel_kg_s, current_a, x, xn, dt, age):
    """Stage cost rate of a pair [kg/s]: the fuel, plus w x the battery life it uses (at the
    mean SOC and temperature of the step) as equivalent fuel per second."""
    if age[AGE_KG_PER_LIFE] == 0.0:
        return fuel_kg_s
    life = battery_life_fraction_packed(current_a, 0.5 * (x[SOC] + xn[SOC]),
                                        0.5 * (x[TEMP] + xn[TEMP]), dt, age[AGE_CAPACITY_AH],
                                        age[AGE_SEVERITY:])
    return fuel_kg_s + age[AGE_KG_PER_LIFE] * life / dt


@njit(cache=True, error_model="numpy", inline="always")
def _bilinear(v, x, y, x0, dx, y0, dy):
    nx, ny = v.shape
    # The grid spans a band chosen around the optimum, not a limit of the
    # plant (the plant step flags those). Above the band's top and outside
    # the second state's range a state takes the edge's value (more charge
    # valued as less: it overstates the cost, never creates free charge);
    # below the band's bottom it is infeasible, since the edge's value would
    # make discharging free.
    fx = (x - x0) / dx
    if fx < -1e-9:
        return np.inf
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max((y - y0) / dy, 0.0), ny - 1.0)
    i = min(max(int(fx), 0), nx - 2)
    j = min(max(int(fy), 0), ny - 2)
    wx = min(max(fx - i, 0.0), 1.0)
    wy = min(max(fy - j, 0.0), 1.0)
    a, b, c, d = v[i, j], v[i + 1, j], v[i, j + 1], v[i + 1, j + 1]
    return (a * (1 - wx) + b * wx) * (1 - wy) + (c * (1 - wx) + d * wx) * wy


@njit(cache=True, error_model="numpy", inline="always")
def _evaluate(x, u, p_bus, dt, pack, offs, shp, dc, v_next, second, x0, dx, y0, dy, sig, xn,
              work, final, age):
    """Stage cost + cost-to-go of one (state, control) pair.

    ``final`` = (flag, window low, window high, penalty slope): at the last
    step the exact terminal penalty of the true next SOC replaces the
    interpolated one (a window narrower than a cell is not smeared).
    """
    code = plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
    rate = sig[S_FUEL] if code != 0 else 0.0
    if code == 0:
        rate = _stage_rate(sig[S_FUEL], sig[S_IBATT], x, xn, dt, age)
    return _pair_cost(code, rate, xn[SOC], xn[second], dt, v_next, x0, dx, y0, dy, final)


@njit(cache=True, error_model="numpy", inline="always")
def _pair_cost(code, fuel_kg_s, soc_next, y_next, dt, v_next, x0, dx, y0, dy, final):
    """The cost of :func:`_evaluate` from what its plant step returned."""
    if code != 0:
        return PENALTY_KG
    if final[0] > 0.5:
        outside = max(final[1] - soc_next, soc_next - final[2], 0.0)
        return min(fuel_kg_s * dt + final[3] * outside, PENALTY_KG)
    return min(fuel_kg_s * dt + _bilinear(v_next, soc_next, y_next, x0, dx, y0, dy),
               PENALTY_KG)


@njit(cache=True, error_model="numpy", parallel=True)
def _stage(v_next, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack, offs, shp,
           dc, final, v_out, policy_out, age):
    nx = soc_grid.size
    ny = y_grid.size
    x0, dx = soc_grid[0], soc_grid[1] - soc_grid[0]
    y0, dy = y_grid[0], y_grid[1] - y_grid[0]
    for flat in prange(nx * ny):
        i = flat // ny
        j = flat % ny
        sig = np.empty(N_SIGNALS)
        xn = np.empty(N_STATE)
        work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
        x = base_state.copy()
        x[SOC] = soc_grid[i]
        x[second] = y_grid[j]
        u = np.zeros(N_CONTROL)
        best = np.inf
        arg = 0
        for c in range(controls.size):
            u[CONTROL_MODE] = APU_MODE_AT_POWER if controls[c] > 0.0 else APU_MODE_OFF
            u[CONTROL_POWER] = controls[c]
            cost = _evaluate(x, u, p_bus, dt, pack, offs, shp, dc, v_next, second, x0, dx, y0,
                             dy, sig, xn, work, final, age)
            if cost < best:
                best = cost
                arg = c
        v_out[i, j] = best
        policy_out[i, j] = arg


@njit(cache=True, error_model="numpy", inline="always")
def _cell(x, y, x0, dx, y0, dy, nx, ny):
    """(inside, i, j, wx, wy): the cell and weights :func:`_bilinear` uses at (x, y).

    ``inside`` is False below the band. The same operations in the same
    order as :func:`_bilinear`, so interpolating with them gives its value
    to the bit.
    """
    fx = (x - x0) / dx
    if fx < -1e-9:
        return False, 0, 0, 0.0, 0.0
    fx = min(max(fx, 0.0), nx - 1.0)
    fy = min(max((y - y0) / dy, 0.0), ny - 1.0)
    i = min(max(int(fx), 0), nx - 2)
    j = min(max(int(fy), 0), ny - 2)
    return True, i, j, min(max(fx - i, 0.0), 1.0), min(max(fy - j, 0.0), 1.0)


@njit(cache=True, error_model="numpy", parallel=True, inline="always")
def _stage_fast(v_next, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack, offs,
                shp, dc, final, v_out, policy_out, n_blocks, table_f, table_i, fill, age):
    """:func:`_stage` with the same arithmetic per pair, fewer repeats of it.

    The states are split into ``n_blocks`` contiguous blocks, each with its
    scratch arrays allocated once (not per state), and the plant step gets
    a four-row ``work``: the tied fuel-cell point of a bypassed step-up
    converter depends on the state and the demand, not on the control, so
    it is found once per state instead of once per (state, control) pair.
    A pair's plant step depends on the step only through the demand (bus
    power and step length), and so does where its next state falls on the
    grid: with ``fill`` the stage runs the plant steps and keeps, per pair,
    the stage cost and the cell and weights of the next state
    (``table_f[flat, c]`` = (fuel x dt, wx, wy), ``table_i[flat, c]`` = (i,
    j), i = -1 for an infeasible step, -2 below the band); without, a
    stage of the same demand reads them and only interpolates its
    cost-to-go. The values and the policy are those of :func:`_stage`, bit
    for bit (the same operations on the same numbers).
    """
    nx = soc_grid.size
    ny = y_grid.size
    total = nx * ny
    x0, dx = soc_grid[0], soc_grid[1] - soc_grid[0]
    y0, dy = y_grid[0], y_grid[1] - y_grid[0]
    last = final[0] > 0.5
    for b in prange(n_blocks):
        sig = np.empty(N_SIGNALS)
        xn = np.empty(N_STATE)
        work = np.empty((N_WORK_MEMO_ROWS, N_WORK_COLUMNS))
        work[WORK_TIED, :] = np.nan
        x = base_state.copy()
        u = np.zeros(N_CONTROL)
        for flat in range(b * total // n_blocks, (b + 1) * total // n_blocks):
            i = flat // ny
            j = flat % ny
            best = np.inf
            arg = 0
            if fill:
                x[SOC] = soc_grid[i]
                x[second] = y_grid[j]
            for c in range(controls.size):
                if fill:
                    u[CONTROL_MODE] = APU_MODE_AT_POWER if controls[c] > 0.0 else APU_MODE_OFF
                    u[CONTROL_POWER] = controls[c]
                    code = plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
                    rate = sig[S_FUEL] if code != 0 else _stage_rate(
                        sig[S_FUEL], sig[S_IBATT], x, xn, dt, age)
                    table_f[flat, c, 0] = rate * dt
                    inside, ci, cj, wx, wy = _cell(xn[SOC], xn[second], x0, dx, y0, dy, nx, ny)
                    table_i[flat, c, 0] = -1 if code != 0 else (ci if inside else -2)
                    table_i[flat, c, 1] = cj
                    table_f[flat, c, 1] = wx
                    table_f[flat, c, 2] = wy
                    if last:
                        cost = _pair_cost(code, rate, xn[SOC], xn[second], dt, v_next,
                                          x0, dx, y0, dy, final)
                        if cost < best:
                            best = cost
                            arg = c
                        continue
                ci = table_i[flat, c, 0]
                if ci == -1:
                    cost = PENALTY_KG
                elif ci == -2:
                    cost = min(table_f[flat, c, 0] + np.inf, PENALTY_KG)
                else:
                    cj = table_i[flat, c, 1]
                    wx = table_f[flat, c, 1]
                    wy = table_f[flat, c, 2]
                    va = v_next[ci, cj]
                    vb = v_next[ci + 1, cj]
                    vc = v_next[ci, cj + 1]
                    vd = v_next[ci + 1, cj + 1]
                    cost = min(table_f[flat, c, 0] + ((va * (1 - wx) + vb * wx) * (1 - wy)
                                                      + (vc * (1 - wx) + vd * wx) * wy),
                               PENALTY_KG)
                if cost < best:
                    best = cost
                    arg = c
            v_out[i, j] = best
            policy_out[i, j] = arg


@njit(cache=True, error_model="numpy", parallel=True)
def _stages_fast(v_all, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack, offs,
                 shp, dc, final, policy, n_blocks, table_f, table_i, slot, fill, k_stop,
                 k_start, age):
    """Stages ``k_start - 1`` down to ``k_stop`` of :func:`_stage_fast` in one call (a block).

    Stage k uses the tables of slot ``slot[k]``, filling them first where
    ``fill[k]`` (:func:`_demand_slots`). ``final`` is the last step's
    terminal data. Returns the first step (from the end) at which no state
    stays below :data:`INFEASIBLE_KG`, or -1. :func:`_stage_fast` is
    inlined (numba IR), so its parallel loop is this function's own (numba
    issue #8578, see :func:`ems.dp.kernels.backward_stages`); one call per
    block instead of one per stage, so the caller can choose the thread
    count between blocks.
    """
    n = p_bus.size
    not_final = np.zeros(4)
    for k in range(k_start - 1, k_stop - 1, -1):
        fin = final if k == n - 1 else not_final
        _stage_fast(v_all[k + 1], soc_grid, y_grid, second, base_state, controls, p_bus[k],
                    dt[k], pack, offs, shp, dc, fin, v_all[k], policy[k], n_blocks,
                    table_f[slot[k]], table_i[slot[k]], fill[k], age)
        alive = False
        vk = v_all[k]
        for i in range(vk.shape[0]):
            for j in range(vk.shape[1]):
                if vk[i, j] < INFEASIBLE_KG:
                    alive = True
        if not alive:
            return k
    return -1


@njit(cache=True, error_model="numpy", parallel=True, inline="always")
def _stage_events(v_next, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack,
                  offs, shp, dc, final, v_out, policy_out, n_blocks, table_f, table_i, fill,
                  age, event_kg):
    """:func:`_stage_fast` with the previous APU level as a third, discrete state.

    ``v_next`` and ``v_out`` are (SOC, second state, previous level); a pair
    (state, level c) goes to the next state at level c, and the state's
    value at previous level l is min over c of (stage cost + V_next(., ., c)
    + ``event_kg[c, l]``), the fuel cell's degradation of the move from l to
    c (:func:`ems.dp.ageing.fuel_cell_event_costs`). The plant step of a
    pair does not depend on the previous level: run (or read from the
    tables) once per (state, control), as in :func:`_stage_fast`.
    """
    nx = soc_grid.size
    ny = y_grid.size
    nu = controls.size
    total = nx * ny
    x0, dx = soc_grid[0], soc_grid[1] - soc_grid[0]
    y0, dy = y_grid[0], y_grid[1] - y_grid[0]
    last = final[0] > 0.5
    for b in prange(n_blocks):
        sig = np.empty(N_SIGNALS)
        xn = np.empty(N_STATE)
        work = np.empty((N_WORK_MEMO_ROWS, N_WORK_COLUMNS))
        work[WORK_TIED, :] = np.nan
        x = base_state.copy()
        u = np.zeros(3)
        pair = np.empty(nu)
        for flat in range(b * total // n_blocks, (b + 1) * total // n_blocks):
            i = flat // ny
            j = flat % ny
            if fill:
                x[SOC] = soc_grid[i]
                x[second] = y_grid[j]
            for c in range(nu):
                if fill:
                    set_control(u, 1.0 if controls[c] > 0.0 else 0.0, controls[c], 0.0)
                    code = plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
                    rate = sig[S_FUEL] if code != 0 else _stage_rate(
                        sig[S_FUEL], sig[S_IBATT], x, xn, dt, age)
                    table_f[flat, c, 0] = rate * dt
                    inside, ci, cj, wx, wy = _cell(xn[SOC], xn[second], x0, dx, y0, dy, nx, ny)
                    table_i[flat, c, 0] = -1 if code != 0 else (ci if inside else -2)
                    table_i[flat, c, 1] = cj
                    table_f[flat, c, 1] = wx
                    table_f[flat, c, 2] = wy
                    if last:
                        pair[c] = _pair_cost(code, rate, xn[SOC], xn[second], dt,
                                             v_next[:, :, c], x0, dx, y0, dy, final)
                        continue
                ci = table_i[flat, c, 0]
                if ci < 0:
                    pair[c] = PENALTY_KG  # infeasible step, or below the band
                else:
                    cj = table_i[flat, c, 1]
                    wx = table_f[flat, c, 1]
                    wy = table_f[flat, c, 2]
                    va = v_next[ci, cj, c]
                    vb = v_next[ci + 1, cj, c]
                    vc = v_next[ci, cj + 1, c]
                    vd = v_next[ci + 1, cj + 1, c]
                    pair[c] = min(table_f[flat, c, 0] + ((va * (1 - wx) + vb * wx) * (1 - wy)
                                                         + (vc * (1 - wx) + vd * wx) * wy),
                                  PENALTY_KG)
            for level in range(nu):
                best = np.inf
                arg = 0
                for c in range(nu):
                    cost = min(pair[c] + event_kg[c, level], PENALTY_KG)
                    if cost < best:
                        best = cost
                        arg = c
                v_out[i, j, level] = best
                policy_out[i, j, level] = arg


@njit(cache=True, error_model="numpy", parallel=True)
def _stages_events(v_all, soc_grid, y_grid, second, base_state, controls, p_bus, dt, pack, offs,
                   shp, dc, final, policy, n_blocks, table_f, table_i, slot, fill, k_stop,
                   k_start, age, fc):
    """:func:`_stages_fast` over :func:`_stage_events` (the fuel cell's events priced with
    ``fc``, :func:`ems.dp.ageing.fuel_cell_event_array`)."""
    n = p_bus.size
    not_final = np.zeros(4)
    event_kg = np.empty((controls.size, controls.size))
    for k in range(k_start - 1, k_stop - 1, -1):
        fin = final if k == n - 1 else not_final
        fuel_cell_event_costs(controls, dt[k], fc, event_kg)
        _stage_events(v_all[k + 1], soc_grid, y_grid, second, base_state, controls, p_bus[k],
                      dt[k], pack, offs, shp, dc, fin, v_all[k], policy[k], n_blocks,
                      table_f[slot[k]], table_i[slot[k]], fill[k], age, event_kg)
        alive = False
        vk = v_all[k]
        for i in range(vk.shape[0]):
            for j in range(vk.shape[1]):
                for m in range(vk.shape[2]):
                    if vk[i, j, m] < INFEASIBLE_KG:
                        alive = True
        if not alive:
            return k
    return -1


@njit(cache=True, error_model="numpy")
def _forward_events(x0_state, v_all, soc_grid, y_grid, second, controls, p_bus, dt, pack, offs,
                    shp, dc, finals, age, fc):
    """:func:`_forward_controls` with the previous APU level as a state (starting off):
    every step adds the fuel cell's events of the move to the pair's cost."""
    n = p_bus.size
    nu = controls.size
    out = np.empty(n)
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    work = np.empty((N_WORK_MEMO_ROWS, N_WORK_COLUMNS))
    work[WORK_TIED, :] = np.nan
    x = x0_state.copy()
    u = np.zeros(3)
    event_kg = np.empty((nu, nu))
    g, y = soc_grid, y_grid
    level = 0
    for k in range(n):
        fuel_cell_event_costs(controls, dt[k], fc, event_kg)
        best = np.inf
        arg = 0
        for c in range(nu):
            set_control(u, 1.0 if controls[c] > 0.0 else 0.0, controls[c], 0.0)
            cost = min(_evaluate(x, u, p_bus[k], dt[k], pack, offs, shp, dc,
                                 v_all[k + 1][:, :, c], second, g[0], g[1] - g[0], y[0],
                                 y[1] - y[0], sig, xn, work, finals[k], age)
                       + event_kg[c, level], PENALTY_KG)
            if cost < best:
                best = cost
                arg = c
        out[k] = controls[arg]
        level = arg
        set_control(u, 1.0 if controls[arg] > 0.0 else 0.0, controls[arg], 0.0)
        plant_step(x, u, p_bus[k], dt[k], pack, offs, shp, dc, sig, xn, work)
        x[:] = xn
    return out


#: Bytes of the stage tables per (state, control) pair and demand slot.
TABLE_BYTES_PER_PAIR = 40
#: Memory the stage tables of distinct demands may take [bytes].
TABLE_MEMORY_BYTES = 64e6
#: Work of a stage that fills its tables relative to one that reuses them (for the thread
#: count chosen per block of stages).
FILL_WORK = 60.0


def _demand_slots(p_bus, dt, slots):
    """Table slot of every step and whether it fills it, in backward order (LRU over ``slots``).

    Stages of one demand (bus power, step length) share a slot: the AGV
    cycle's 2268 steps have 18 demands, so 18 stages run plant steps and the
    others only interpolate. With more demands than slots the least recently
    used slot is refilled (a held demand always reuses).
    """
    from collections import OrderedDict
    n = p_bus.size
    slot = np.zeros(n, dtype=np.int64)
    fill = np.zeros(n, dtype=np.bool_)
    held = OrderedDict()
    free = list(range(slots - 1, -1, -1))
    for k in range(n - 1, -1, -1):
        key = (float(p_bus[k]), float(dt[k]))
        if key in held:
            held.move_to_end(key)
            slot[k] = held[key]
            continue
        if free:
            s = free.pop()
        else:
            _, s = held.popitem(last=False)
        held[key] = s
        slot[k] = s
        fill[k] = True
    return slot, fill


@njit(cache=True, error_model="numpy")
def _forward_controls(x0_state, v_all, soc_grid, y_grid, second, controls, p_bus, dt, pack, offs,
                      shp, dc, finals, age):
    """The forward pass of :class:`_Reminimiser`, compiled: the APU power of every step [W].

    From ``x0_state``, at every step the control minimising stage cost +
    V_{k+1} at the true state (first minimum in control order, as the
    Python pass), then the plant step to the next state.
    """
    n = p_bus.size
    out = np.empty(n)
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    work = np.empty((N_WORK_MEMO_ROWS, N_WORK_COLUMNS))
    work[WORK_TIED, :] = np.nan
    x = x0_state.copy()
    u = np.zeros(N_CONTROL)
    g, y = soc_grid, y_grid
    for k in range(n):
        best = np.inf
        arg = 0.0
        for c in range(controls.size):
            u[CONTROL_MODE] = APU_MODE_AT_POWER if controls[c] > 0.0 else APU_MODE_OFF
            u[CONTROL_POWER] = controls[c]
            cost = _evaluate(x, u, p_bus[k], dt[k], pack, offs, shp, dc, v_all[k + 1], second,
                             g[0], g[1] - g[0], y[0], y[1] - y[0], sig, xn, work, finals[k],
                             age)
            if cost < best:
                best = cost
                arg = controls[c]
        out[k] = arg
        u[CONTROL_MODE] = APU_MODE_AT_POWER if arg > 0.0 else APU_MODE_OFF
        u[CONTROL_POWER] = arg
        plant_step(x, u, p_bus[k], dt[k], pack, offs, shp, dc, sig, xn, work)
        x[:] = xn
    return out


class _Reminimiser:
    """Forward pass: at the true state, the control minimising stage cost + V_{k+1}."""

    name = "dp_general"

    def __init__(self, plant, v_all, soc_grid, y_grid, second, controls, finals,
                 age=_NO_AGEING):
        self.plant, self.v_all, self.finals, self.age = plant, v_all, finals, age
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
                             g[1] - g[0], y[0], y[1] - y[0], sig, xn,
                             np.empty((N_WORK_ROWS, N_WORK_COLUMNS)), self.finals[k], self.age)
            if cost < best:
                best, arg = cost, c
        return np.array([1.0 if arg > 0 else 0.0, arg, 0.0])


def _rint_surrogate(vehicle):
    """The vehicle with a quasi-steady internal-resistance battery (R0 + R1) and an ideal DC/DC.

    Only for locating the SOC band of the optimum (a pilot solve), never
    for a reported figure.
    """
    b = vehicle.battery
    battery = replace(b, level="rint", r_discharge_ohm=b.r_discharge_ohm + b.r1_ohm,
                      r_charge_ohm=b.r_charge_ohm + b.r1_ohm)
    dcdc = vehicle.dcdc
    if dcdc is not None and dcdc.may_tie_stack:
        dcdc = replace(dcdc, step_up_bypass=False, present=True)
    return replace(vehicle, battery=battery, dcdc=dcdc)


def _pilot_band(vehicle, cycle, window, soc0):
    """SOC band around the optimum of the R0 + R1 surrogate, with a margin."""
    b = vehicle.battery
    # One thread: a stage of 201 x 51 pairs is shorter than the barrier of a
    # parallel launch, and on a loaded machine that barrier waits for a
    # descheduled thread at every step (AGV, shared machine: 16-22 s on two
    # threads, 0.2 s on one). The thread count does not change the result.
    threads = get_num_threads()
    set_num_threads(1)
    try:
        pilot = solve(_rint_surrogate(vehicle), cycle, nx=201, nu=51, final_soc=window,
                      initial_soc=soc0, soc_band="battery")
        soc = pilot.result.soc
        lo, hi = min(float(soc.min()), window[0], soc0), max(float(soc.max()), window[1], soc0)
    except EmsInputError:
        return b.soc_min, b.soc_max
    finally:
        set_num_threads(threads)
    margin = max(0.5 * (hi - lo), BAND_MIN_MARGIN)
    return max(lo - margin, b.soc_min), min(hi + margin, b.soc_max)


def _exact_penalty_kg_per_soc(vehicle) -> float:
    """Slope of the terminal penalty outside the final window [kg per unit SOC].

    An L1 penalty steeper than the marginal value of charge is *exact*: the
    penalised optimum meets the window whenever a trajectory can (the
    multiplier theorem of exact penalties), and it is evaluated at the
    true SOC on the last step, without the smearing of a "myInf" value on
    the grid. But a steep penalty makes the
    cost-to-go steep near the edge of the set that can still reach the
    window, and the coarse two-state grid interpolates that edge badly; the
    slope therefore prices a unit of SOC at twice its energy made at 30 %
    APU efficiency (the marginal value of charge is its energy at the APU's
    efficiency at the margin, 40-60 % for these APUs, below this slope).
    """
    b = vehicle.battery
    energy_j = b.capacity_ah * 3600.0 * float(np.max(b.ocv_v))
    heating_value = (H2_LHV_J_PER_KG if vehicle.kind == "fuel_cell"
                     else vehicle.genset.engine.fuel_lhv_j_per_kg)
    return 2.0 * energy_j / (0.3 * heating_value)


def solve_general(vehicle, cycle, *, nx=201, ny=3, nu=21, second="v_rc", second_range=None,
                  soc_range="auto", final_soc="initial", initial_soc=None,
                  final_tolerance=FINAL_TOLERANCE, terminal_cost=None,
                  kernel="fast", threads=None, max_memory_bytes=None, ageing_weight=0.0,
                  ageing_params=None, ageing_prices=None,
                  fuel_cell_events=True) -> DPSolution:
    """DP bound over SOC x a second continuous state with the full plant step.

    Parameters
    ----------
    vehicle, cycle :
        As :func:`ems.dp.solve`.
    nx, ny, nu : int
        SOC points, points of the second state, APU power levels. The SOC
        spacing matters most (the interpolation "spread" of the SOC-only
        DP, ``docs/validation.md``); the cost-to-go is nearly linear in the
        RC voltage, so three points suffice there: 41 x 9 x 21 was 9 %
        above a tuned ECMS on the Microcab's Artemis urban run, 201 x 3 x 21
        is below it in less time.
    second : {"v_rc", "temp"}
        RC voltage [V] (Thevenin levels) or battery temperature [K] (thermal).
    second_range : (float, float), optional
        Grid range of the second state; default +-(R1 x the largest current)
        for the RC voltage, ambient .. ambient + 30 K for the temperature.
    soc_range : "auto", "battery" or (float, float)
        SOC span of the grid. ``"auto"`` (default): around the optimum of a
        pilot SOC-only solve of the vehicle with an R0 + R1 battery and an
        ideal converter, with a margin (as :func:`ems.dp.solve` does), so
        the few SOC points sit where the optimum lives; ``"battery"``: the
        window.
    final_soc, initial_soc, final_tolerance, terminal_cost :
        As :func:`ems.dp.solve`.
    kernel : {"fast", "reference"}
        ``"fast"`` (default): the bypassed fuel-cell point found once per
        state and step, a stage's plant steps reused while the demand
        holds, scratch arrays per block of states, a compiled forward pass;
        ``"reference"``: one independent plant step per pair and the
        forward pass in Python. Both compute the same values, policy and
        trajectory (tested); the reference is kept to check it.
    threads : int, optional
        As :func:`ems.dp.solve`: default the cores free when the solve starts.
    max_memory_bytes : float, optional
        Refuse a grid whose estimated memory is above this (default
        :data:`ems.limits.DP_MEMORY_BYTES`), before allocating it.
    ageing_weight : float
        w of the objective fuel + w x battery ageing as equivalent fuel
        (:mod:`ems.objective`): each pair adds the life fraction of its
        current at the mean SOC and temperature of its plant step (so the
        thermal level's temperature enters). With a fuel cell the previous
        APU level becomes a third, discrete state (the grid is Nx x Ny x Nu,
        starting off) and every move adds the stack's load-change, start,
        idle and high-power decay (Pei et al. rates, :mod:`ems.ageing`) of
        going from the previous level to the new one (``kernel="fast"``
        only). 0 (default): the fuel DP bit for bit.
    ageing_params, ageing_prices : AgeingParams, AgeingCostParams, optional
        Ageing model and prices (default :mod:`ems.ageing`'s).
    fuel_cell_events : bool
        Price the fuel cell's events when ``ageing_weight`` > 0 (default);
        False: the battery's ageing alone on the Nx x Ny grid.
    """
    from ems.workers import numba_threads

    with numba_threads(threads):
        return _solve_general(vehicle, cycle, nx=nx, ny=ny, nu=nu, second=second,
                              second_range=second_range, soc_range=soc_range,
                              final_soc=final_soc, initial_soc=initial_soc,
                              final_tolerance=final_tolerance, terminal_cost=terminal_cost,
                              kernel=kernel, max_memory_bytes=max_memory_bytes,
                              ageing_weight=ageing_weight, ageing_params=ageing_params,
                              ageing_prices=ageing_prices, fuel_cell_events=fuel_cell_events)


def check_two_state_memory(n_steps, nx, ny, nu, max_memory_bytes=None, levels=1) -> None:
    """Refuse a two-state grid whose memory estimate passes the limit, before allocating it.

    Cost-to-go ((N+1) x Nx x Ny x levels doubles), policy (N x Nx x Ny x
    levels, 2 or 4 bytes) and the stage tables of the distinct demands (at
    most :data:`TABLE_MEMORY_BYTES`); ``levels``: previous APU levels (1
    without the fuel cell's events).
    """
    from ems import limits
    width = np.dtype(policy_dtype(nu)).itemsize
    estimate = ((n_steps + 1) * nx * ny * levels * 8 + n_steps * nx * ny * levels * width
                + min(nx * ny * nu * TABLE_BYTES_PER_PAIR * n_steps, TABLE_MEMORY_BYTES))
    limits.check(estimate, limits.DP_MEMORY_BYTES if max_memory_bytes is None
                 else max_memory_bytes,
                 what=f"memory of the two-state DP grid ({n_steps} steps x {nx} SOC x {ny} "
                      f"second-state points x {nu} controls)", unit="bytes",
                 flag="--max-memory-gb", hint="use a coarser grid or a shorter cycle")


def _solve_general(vehicle, cycle, *, nx, ny, nu, second, second_range, soc_range, final_soc,
                   initial_soc, final_tolerance, terminal_cost, kernel,
                   max_memory_bytes, ageing_weight=0.0, ageing_params=None,
                   ageing_prices=None, fuel_cell_events=True) -> DPSolution:
    """:func:`solve_general` on the thread count already set."""
    from ems.ageing import AgeingCostParams, AgeingParams
    from ems.dp.ageing import dp_ageing, fuel_cell_event_array
    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    if kernel not in KERNELS:
        raise EmsInputError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}",
                            parameter="kernel")
    if second not in SECOND_STATES:
        raise EmsInputError(f"second state must be one of {', '.join(SECOND_STATES)}, got "
                            f"{second!r}", parameter="second")
    if not vehicle.has_apu:
        raise EmsInputError(f"the DP bound needs an APU; {vehicle.name} is {vehicle.kind}",
                            parameter="vehicle")
    terms = dp_ageing(vehicle, ageing_weight, ageing_params or AgeingParams(),
                      ageing_prices or AgeingCostParams())
    age = _NO_AGEING if not terms.active else np.concatenate(
        ([terms.battery_kg_per_life, terms.capacity_ah], terms.severity))
    # The fuel cell's events need the previous APU level as a state (None: not priced).
    fc = fuel_cell_event_array(vehicle, ageing_weight, ageing_params or AgeingParams(),
                               ageing_prices or AgeingCostParams()) if fuel_cell_events else None
    if fc is not None and kernel != "fast":
        raise EmsInputError("the fuel cell's degradation events (previous APU level as a "
                            "state) are solved by kernel='fast' only", parameter="kernel")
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
    window = final_window(final_soc, soc0, b, final_tolerance)
    if isinstance(soc_range, str):
        if soc_range not in ("auto", "battery"):
            raise EmsInputError(f"soc_range must be 'auto', 'battery' or (low, high), got "
                                f"{soc_range!r}", parameter="soc_range")
        lo, hi = (_pilot_band(vehicle, cycle, window, soc0) if soc_range == "auto"
                  else (b.soc_min, b.soc_max))
    else:
        lo, hi = (float(v) for v in soc_range)
    lo, hi = max(lo, b.soc_min), min(hi, b.soc_max)
    # Uniform, with the final window's centre on a grid point.
    dx = (hi - lo) / (nx - 1)
    centre = 0.5 * (window[0] + window[1])
    start = centre - np.floor((centre - lo) / dx + 1e-9) * dx
    soc_grid = start + dx * np.arange(nx)
    soc_grid = soc_grid[soc_grid <= hi + 1e-12]
    y_grid = np.linspace(second_range[0], second_range[1], ny)
    controls = np.linspace(0.0, plant.apu_max_power_w, nu)
    d = plant.demand
    n = d.n_steps
    nx = soc_grid.size
    levels = () if fc is None else (controls.size,)  # previous APU level
    check_two_state_memory(n, nx, ny, controls.size, max_memory_bytes,
                           levels=controls.size if levels else 1)
    v_all = np.empty((n + 1, nx, ny) + levels)
    terminal = np.zeros(nx) if terminal_cost is None else np.asarray(terminal_cost(soc_grid),
                                                                     float)
    outside = np.maximum.reduce([window[0] - soc_grid, soc_grid - window[1], np.zeros(nx)])
    end = (terminal + _exact_penalty_kg_per_soc(vehicle) * outside)[:, None] * np.ones((1, ny))
    v_all[n] = end[:, :, None] if levels else end
    policy = np.empty((n, nx, ny) + levels, dtype=policy_dtype(controls.size))
    base = plant.initial_state(soc0)
    # The last step lands on the exact penalty unless a terminal cost is given.
    final = np.array([0.0 if terminal_cost is not None else 1.0, window[0], window[1],
                      _exact_penalty_kg_per_soc(vehicle)])
    finals = [final if k == n - 1 else _NOT_FINAL for k in range(n)]
    # A few blocks per thread balance the load; their count does not change the result.
    n_blocks = min(4 * get_num_threads(), nx * ny)
    p_bus = np.ascontiguousarray(d.bus_power_w, dtype=float)
    dts = np.ascontiguousarray(d.dt_s, dtype=float)
    if kernel == "fast":
        per_slot = nx * ny * controls.size * TABLE_BYTES_PER_PAIR
        distinct = len(set(zip(p_bus.tolist(), dts.tolist())))
        slots = int(max(1, min(distinct, TABLE_MEMORY_BYTES // per_slot)))
        slot, fill = _demand_slots(p_bus, dts, slots)
        table_f = np.empty((slots, nx * ny, controls.size, 3))
        table_i = np.empty((slots, nx * ny, controls.size, 2), dtype=np.int64)
    t0 = time.perf_counter()
    if kernel == "fast":
        empty = [-1]

        def block(k_stop, k_start):
            if empty[0] >= 0:
                return
            if fc is None:
                empty[0] = _stages_fast(v_all, soc_grid, y_grid, axis, base, controls, p_bus,
                                        dts, *plant.arrays, final, policy, n_blocks, table_f,
                                        table_i, slot, fill, k_stop, k_start, age)
            else:
                empty[0] = _stages_events(v_all, soc_grid, y_grid, axis, base, controls,
                                          p_bus, dts, *plant.arrays, final, policy, n_blocks,
                                          table_f, table_i, slot, fill, k_stop, k_start, age,
                                          fc)
        chooser = thread_chooser()
        if chooser is None:
            block(0, n)
        else:
            # A stage that fills its tables runs a plant step per pair (about 0.4 us),
            # one that reuses them interpolates (a few ns).
            chooser.run(n, block, np.where(fill, FILL_WORK, 1.0))
        if empty[0] >= 0:
            k = empty[0]
            raise EmsInputError(f"no trajectory meets the final SOC window {window}: the set of "
                                f"states that reach it is empty from step {k + 1} "
                                f"(t = {d.time_s[k]:g} s) on", parameter="final_soc")
    for k in range(n - 1, -1, -1) if kernel != "fast" else ():
        _stage(v_all[k + 1], soc_grid, y_grid, axis, base, controls,
               float(d.bus_power_w[k]), float(d.dt_s[k]), *plant.arrays, finals[k],
               v_all[k], policy[k], age)
        if not (v_all[k] < INFEASIBLE_KG).any():
            raise EmsInputError(f"no trajectory meets the final SOC window {window}: the set of "
                                f"states that reach it is empty from step {k + 1} "
                                f"(t = {d.time_s[k]:g} s) on", parameter="final_soc")
    runtime = time.perf_counter() - t0
    y0 = base[axis]
    g = soc_grid
    # With the previous APU level as a state the episode starts with the APU off (level 0).
    bound = float(_bilinear(v_all[0] if fc is None else v_all[0][:, :, 0], soc0, y0, g[0],
                            g[1] - g[0], y_grid[0], y_grid[1] - y_grid[0]))
    if not bound < INFEASIBLE_KG:
        raise EmsInputError(f"the initial state (SOC {soc0}) cannot reach the final window "
                            f"{window} on this grid", parameter="initial_soc")
    if kernel == "fast" and fc is not None:
        power_w = _forward_events(base, v_all, soc_grid, y_grid, axis, controls, p_bus, dts,
                                  *plant.arrays, np.array(finals), age, fc)
        supervisor = Imposed.from_power(power_w, name="dp_general")
    elif kernel == "fast":
        power_w = _forward_controls(base, v_all, soc_grid, y_grid, axis, controls, p_bus, dts,
                                    *plant.arrays, np.array(finals), age)
        supervisor = Imposed.from_power(power_w, name="dp_general")
    else:
        supervisor = _Reminimiser(plant, v_all, soc_grid, y_grid, axis, controls, finals, age)
    result = run(plant, supervisor, soc0, loop="python" if kernel != "fast" else "auto")
    return DPSolution(bound, result, window, runtime, (nx, ny, nu), "exact-penalty", policy,
                      v_all, (float(soc_grid[0]), float(soc_grid[-1])), terms.weight)
