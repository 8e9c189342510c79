"""Backward induction for the SOC-only DP: a numba kernel and the NumPy reference.

Both implement the same recursion, with the same arithmetic in the same
order, so they agree to the last bit (a test checks it):

    V_k(x_i) = min_j  F[k, j] + V_{k+1}(x_i - I(x_i, P[k, j]) dt_k / Q)

with I from ``terminal_current`` (the battery's own equation), infeasible
pairs (power beyond the peak, current, voltage or SOC limits, APU range)
excluded explicitly, and V_{k+1} interpolated linearly on the uniform SOC
grid *with the boundary lines* (Sundström & Guzzella 2009): between the
lowest (highest) SOC from which the final window is still reachable and the
first grid point inside, the cost-to-go is interpolated to the boundary
line's exact cost instead of to an infinite grid value. Without boundary
lines (the naive scheme) a grid cell that touches an infeasible node is
infeasible as a whole, which pushes the optimum away from the constraint.

References
----------
O. Sundström, D. Ambühl, L. Guzzella, "On implementation of dynamic
programming for optimal control problems with final state constraints",
Oil & Gas Sci. Technol. 65 (2010) 91-102, doi:10.2516/ogst/2009020.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ems.components.battery import terminal_current
from ems.components.interpolation import interp1_clamped
from ems.dp.ageing import add_battery_ageing
from ems.layout import (BOUND_CAPACITY_C, BOUND_I_CHARGE_MAX, BOUND_I_DISCHARGE_MAX, BOUND_SOC_MAX,
                        BOUND_SOC_MIN, BOUND_V_MAX, BOUND_V_MIN)

INF = np.inf
#: SOC tolerance for landing on a boundary line [-].
BOUNDARY_TOL = 1e-12
#: Chunks of states per stage for the parallel loop (a few per thread: balanced, and
#: each chunk walks its states' control ranges from one to the next).
_CHUNKS = 8
_MAX_KEY = np.int64(0x7FFFFFFFFFFFFFFF)
#: Runs of at most this many controls are evaluated pair by pair (:func:`_each_best`).
_FEW_CONTROLS = 4


@njit(cache=True, error_model="numpy")
def cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset):
    """V_{k+1} as one linear piece per grid cell: V(x) = slope[c] x + offset[c].

    Linear between grid values, and between a boundary line and the first
    grid point inside it (to the line's exact cost); cells outside the band
    or touching an infeasible value give inf.
    """
    nx = v_next.size
    for c in range(nx - 1):
        xl = grid0 + c * dx
        xr = xl + dx
        vl = v_next[c]
        vr = v_next[c + 1]
        if xl < lo_x:
            xl = lo_x
            vl = lo_v
        if xr > hi_x:
            xr = hi_x
            vr = hi_v
        if xr <= xl or vl == INF or vr == INF:
            slope[c] = 0.0
            offset[c] = INF
        else:
            slope[c] = (vr - vl) / (xr - xl)
            offset[c] = vl - slope[c] * xl


@njit(cache=True, error_model="numpy", inline="always")
def cell_index(f, ncell):
    """Grid cell of a point at ``f`` = (x - grid[0]) / spacing cells from the first node.

    floor(f), clipped to the grid. The cell is a function of f, not a
    search of the nodes: at a node the cell to its left or right may be
    chosen by round-off, and the linear pieces meet there, so this only
    matters for the last bit; every DP kernel (and the NumPy reference)
    uses this one rule, so they agree to that bit.
    """
    return min(max(int(f), 0), ncell - 1)


@njit(cache=True, error_model="numpy", inline="always")
def cost_to_go(x, grid0, dx, ncell, slope, offset, lo_x, hi_x):
    """V_{k+1}(x) from the cells of :func:`cost_to_go_cells`; inf outside the band."""
    if x < lo_x - BOUNDARY_TOL or x > hi_x + BOUNDARY_TOL:
        return INF
    xq = min(max(x, lo_x), hi_x)
    c = cell_index((xq - grid0) * (1.0 / dx), ncell)
    return slope[c] * xq + offset[c]


@njit(cache=True, error_model="numpy", inline="always")
def next_soc(x, e, r_dis, r_chg, p, dt, bounds):
    """SOC after one step at battery power ``p``; -2 above the SOC window, -1 otherwise infeasible.

    NaN-free: every infeasible case returns a negative flag.
    """
    xn, low, high = _landing(x, e, r_dis, r_chg, p, dt / bounds[BOUND_CAPACITY_C], bounds, -INF,
                             INF)
    if low:
        return -1.0
    if high:
        return -2.0 if xn > bounds[BOUND_SOC_MAX] + 1e-12 else -1.0
    return xn


@njit(cache=True, error_model="numpy", inline="always")
def _landing(x, e, r_dis, r_chg, p, dt_c, bounds, lo_x, hi_x):
    """Next SOC of one (state, control) pair, and which kind of limit it violates.

    ``dt_c`` is the step length over the capacity [s/C]. ``low``: a limit
    that binds at high battery power, i.e. at low APU power (peak power,
    discharge current, minimum voltage, bottom of the SOC window or of the
    band ``lo_x``); ``high``: one that binds at low battery power (charge
    current, maximum voltage, top of the window or ``hi_x``). The current,
    the voltage and the next SOC are monotone in the battery power, so the
    pairs failing a ``low`` limit are a prefix of the controls (ordered by
    rising APU power), those failing a ``high`` one a suffix, and the
    feasible controls one contiguous range.
    """
    r = r_dis if p >= 0.0 else r_chg
    current = terminal_current(e, r, p)
    voltage = e - r * current
    xn = x - current * dt_c
    low = (e * e - 4.0 * r * p < 0.0 or current > bounds[BOUND_I_DISCHARGE_MAX]
           or voltage < bounds[BOUND_V_MIN] or xn < bounds[BOUND_SOC_MIN] - 1e-12
           or xn < lo_x - BOUNDARY_TOL)
    high = (-current > bounds[BOUND_I_CHARGE_MAX] or voltage > bounds[BOUND_V_MAX]
            or xn > bounds[BOUND_SOC_MAX] + 1e-12 or xn > hi_x + BOUNDARY_TOL)
    return xn, low, high


@njit(cache=True, error_model="numpy", inline="always")
def _first_not_low(j, x, e, r_dis, r_chg, power, dt_c, bounds, lo_x, hi_x):
    """First control (from a guess ``j``) not failing a low-power limit, and its next SOC."""
    nu = power.size
    xn, low, high = _landing(x, e, r_dis, r_chg, power[j], dt_c, bounds, lo_x, hi_x)
    if low:
        while j < nu - 1:
            j += 1
            xn, low, high = _landing(x, e, r_dis, r_chg, power[j], dt_c, bounds, lo_x, hi_x)
            if not low:
                return j, xn
        return nu, xn
    while j > 0:
        xm, low, high = _landing(x, e, r_dis, r_chg, power[j - 1], dt_c, bounds, lo_x, hi_x)
        if low:
            break
        j -= 1
        xn = xm
    return j, xn


@njit(cache=True, error_model="numpy", inline="always")
def _last_not_high(j, x, e, r_dis, r_chg, power, dt_c, bounds, lo_x, hi_x):
    """Last control (from a guess ``j``) not failing a high-power limit, and its next SOC."""
    nu = power.size
    xn, low, high = _landing(x, e, r_dis, r_chg, power[j], dt_c, bounds, lo_x, hi_x)
    if high:
        while j > 0:
            j -= 1
            xn, low, high = _landing(x, e, r_dis, r_chg, power[j], dt_c, bounds, lo_x, hi_x)
            if not high:
                return j, xn
        return -1, xn
    while j < nu - 1:
        xm, low, high = _landing(x, e, r_dis, r_chg, power[j + 1], dt_c, bounds, lo_x, hi_x)
        if high:
            break
        j += 1
        xn = xm
    return j, xn


@njit(cache=True, error_model="numpy", inline="always")
def _costs_three_cells(power, fuel, cost, j0, j1, x, e, r, dt_c, lo_x, hi_x, grid0, inv_dx,
                       f1, f2, s0, o0, s1, o1, s2, o2):
    """cost[j] = fuel[j] + V(next SOC) for j0 <= j <= j1, all landing in three cells.

    Branch-free (the cell is a select: f >= f1 or f2, the next cells'
    first nodes, as :func:`cell_index` decides), one battery resistance
    ``r``: the loop vectorises (AVX2: four pairs per square root).
    """
    if j1 < j0:
        return
    # Unsigned indices: numba's wrap-around of negative indices would
    # otherwise turn every load and store into a scalar one.
    for j in range(np.uint64(j0), np.uint64(j1 + 1)):
        current = terminal_current(e, r, power[j])
        xq = min(max(x - current * dt_c, lo_x), hi_x)
        f = (xq - grid0) * inv_dx
        s = s0
        o = o0
        if f >= f1:
            s = s1
            o = o1
        if f >= f2:
            s = s2
            o = o2
        cost[j] = fuel[j] + (s * xq + o)


@njit(cache=True, error_model="numpy", inline="always")
def _next_socs(power, xq_out, j0, j1, x, e, r, dt_c, lo_x, hi_x):
    """Next SOC (clipped to the band) for j0 <= j <= j1 at one resistance; vectorises."""
    if j1 < j0:
        return
    for j in range(np.uint64(j0), np.uint64(j1 + 1)):
        current = terminal_current(e, r, power[j])
        xq_out[j] = min(max(x - current * dt_c, lo_x), hi_x)


@njit(cache=True, error_model="numpy", inline="always")
def _costs_any_cell(xq, fuel, cost, j0, j1, grid0, inv_dx, ncell, slope, offset):
    """cost[j] = fuel[j] + V(xq[j]) for j0 <= j <= j1, any cells (scalar loads of the pieces)."""
    if j1 < j0:
        return
    for j in range(np.uint64(j0), np.uint64(j1 + 1)):
        q = xq[j]
        c = cell_index((q - grid0) * inv_dx, ncell)
        cost[j] = fuel[j] + (slope[c] * q + offset[c])


@njit(cache=True, error_model="numpy")
def _add_ageing(cost, power, j0, j1, x, e, r_dis, r_chg, dt_s, dt_c, kg_per_life, temp_k,
                capacity_ah, severity):
    """:func:`ems.dp.ageing.add_battery_ageing` as a call, not inlined into the stage: ageing
    runs are the rare ones, and every inlined copy lengthens the stage's compilation."""
    add_battery_ageing(cost, power, j0, j1, x, e, r_dis, r_chg, dt_s, dt_c, kg_per_life, temp_k,
                       capacity_ah, severity)


@njit(cache=True, error_model="numpy", inline="always")
def _each_best(i, grid0, dx, ocv, r_dis, r_chg, power, fuel_ok, cost, dt, dt_c, bounds, lo_x,
               hi_x, inv_dx, ncell, slope, offset, age_kg_per_life, temp_k, capacity_ah,
               severity, bits):
    """As :func:`_state_best`, testing every pair on its own: (cost, control).

    For a run of a few controls (the off layer's one or two), where locating
    the feasible range would cost more than testing each pair; exact for any
    run (cost inf where a pair is infeasible).
    """
    nu = power.size
    x = grid0 + i * dx
    e = ocv[i]
    rd = r_dis[i]
    rc = r_chg[i]
    for j in range(nu):
        xn, low, high = _landing(x, e, rd, rc, power[j], dt_c, bounds, lo_x, hi_x)
        if low or high:
            cost[j] = INF
        else:
            q = min(max(xn, lo_x), hi_x)
            c = cell_index((q - grid0) * inv_dx, ncell)
            cost[j] = fuel_ok[j] + (slope[c] * q + offset[c])
    if age_kg_per_life > 0.0:
        _add_ageing(cost, power, 0, nu - 1, x, e, rd, rc, dt, dt_c, age_kg_per_life, temp_k,
                    capacity_ah, severity)
    best_j = _least_cost_control(cost, 0, nu - 1, bits)
    return cost[best_j], best_j


@njit(cache=True, error_model="numpy", inline="always")
def control_bits(nu):
    """Bits that hold a control index 0 .. nu - 1 (the low bits of the keys of
    :func:`_least_cost_control`)."""
    bits = 1
    while (1 << bits) < nu:
        bits += 1
    return bits


@njit(cache=True, error_model="numpy", inline="always")
def _least_cost_control(cost, j0, j1, bits):
    """The control j0 <= j <= j1 of least cost[j]: one integer reduction that vectorises.

    Float min reductions do not vectorise without fast-math (which the
    kernels cannot have: they rely on IEEE infinities); integer ones do.
    Each cost becomes an integer key with the order-preserving map of IEEE
    doubles (flip the magnitude bits of negative values) whose low ``bits``
    bits are replaced by its index, so the least key names the control.
    Costs that agree in all but those bits (relative 2^-36 for 65535
    controls, 2^-45 for 101) count as equal and the lower control wins;
    the NumPy reference uses the same keys.
    """
    if j1 < j0:
        return j0
    mask = (np.int64(1) << bits) - 1
    keys = cost.view(np.int64)
    least = _MAX_KEY
    for j in range(np.uint64(j0), np.uint64(j1 + 1)):
        b = keys[j]
        key = ((b ^ ((b >> 63) & _MAX_KEY)) & ~mask) | np.int64(j)
        least = key if key < least else least
    return least & mask


@njit(cache=True, error_model="numpy", inline="always")
def _usable_fuel(power, fuel, apu_bad, fuel_ok):
    """``fuel_ok`` = the fuel, inf where the APU refuses the control; returns the first
    charging control (battery power < 0; the controls are ordered by falling battery power)."""
    nu = power.size
    split = nu
    for j in range(nu - 1, -1, -1):
        fuel_ok[j] = INF if apu_bad[j] else fuel[j]
        if power[j] < 0.0:
            split = j
    return split


@njit(cache=True, error_model="numpy", inline="always")
def _band_rows(grid0, dx, nx, band_lo, band_hi):
    """First and last grid states inside this stage's boundary lines (i_lo > i_hi: none)."""
    margin = 1e-9
    i_lo = 0
    while i_lo < nx and grid0 + i_lo * dx < band_lo - margin:
        i_lo += 1
    i_hi = nx - 1
    while i_hi >= i_lo and grid0 + i_hi * dx > band_hi + margin:
        i_hi -= 1
    return i_lo, i_hi


@njit(cache=True, error_model="numpy", inline="always")
def _outside_band(v_out, policy_out, i_lo, i_hi):
    """V = inf (control 0) at the states outside [i_lo, i_hi]: they cannot reach the window."""
    for i in range(min(i_lo, v_out.size)):
        v_out[i] = INF
        policy_out[i] = 0
    for i in range(max(i_hi + 1, i_lo), v_out.size):
        v_out[i] = INF
        policy_out[i] = 0


@njit(cache=True, error_model="numpy", inline="always")
def _state_best(i, ja, jb, grid0, dx, ocv, r_dis, r_chg, power, fuel_ok, cost, xq, split, dt,
                dt_c, bounds, lo_x, hi_x, inv_dx, ncell, slope, offset, age_kg_per_life, temp_k,
                capacity_ah, severity, bits):
    """Least cost and control of grid state ``i`` (the inner step of :func:`layered_stage`).

    ``ja``, ``jb``: the previous state's feasible range (where this state's
    walk starts); returns (cost, control, ja, jb), the cost inf (control 0)
    where no control is feasible. ``cost`` and ``xq`` are scratch rows.
    """
    nu = power.size
    if nu <= _FEW_CONTROLS:
        best, best_j = _each_best(i, grid0, dx, ocv, r_dis, r_chg, power, fuel_ok, cost, dt,
                                  dt_c, bounds, lo_x, hi_x, inv_dx, ncell, slope, offset,
                                  age_kg_per_life, temp_k, capacity_ah, severity, bits)
        return best, best_j, ja, jb
    x = grid0 + i * dx
    e = ocv[i]
    rd = r_dis[i]
    rc = r_chg[i]
    ja, xa = _first_not_low(min(ja, nu - 1), x, e, rd, rc, power, dt_c, bounds, lo_x, hi_x)
    jb, xb = _last_not_high(max(jb, 0), x, e, rd, rc, power, dt_c, bounds, lo_x, hi_x)
    if ja > jb:
        return INF, 0, min(ja, nu - 1), max(jb, 0)
    ca = cell_index((min(max(xa, lo_x), hi_x) - grid0) * inv_dx, ncell)
    cb = cell_index((min(max(xb, lo_x), hi_x) - grid0) * inv_dx, ncell)
    d_end = min(jb, split - 1)
    c_start = max(ja, split)
    if cb - ca <= 2:
        c1 = min(ca + 1, ncell - 1)
        c2 = min(ca + 2, ncell - 1)
        # Thresholds past the last cell never switch (cell_index clips there).
        f1 = ca + 1.0 if ca + 1 <= ncell - 1 else INF
        f2 = ca + 2.0 if ca + 2 <= ncell - 1 else INF
        _costs_three_cells(power, fuel_ok, cost, ja, d_end, x, e, rd, dt_c, lo_x, hi_x, grid0,
                           inv_dx, f1, f2, slope[ca], offset[ca], slope[c1], offset[c1],
                           slope[c2], offset[c2])
        _costs_three_cells(power, fuel_ok, cost, c_start, jb, x, e, rc, dt_c, lo_x, hi_x, grid0,
                           inv_dx, f1, f2, slope[ca], offset[ca], slope[c1], offset[c1],
                           slope[c2], offset[c2])
    else:
        _next_socs(power, xq, ja, d_end, x, e, rd, dt_c, lo_x, hi_x)
        _next_socs(power, xq, c_start, jb, x, e, rc, dt_c, lo_x, hi_x)
        _costs_any_cell(xq, fuel_ok, cost, ja, jb, grid0, inv_dx, ncell, slope, offset)
    if age_kg_per_life > 0.0:
        _add_ageing(cost, power, ja, jb, x, e, rd, rc, dt, dt_c, age_kg_per_life, temp_k,
                    capacity_ah, severity)
    best_j = _least_cost_control(cost, ja, jb, bits)
    return cost[best_j], best_j, ja, jb


@njit(cache=True, error_model="numpy")
def _extreme_step(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b):
    """Next SOC and control index of the extreme feasible control at SOC x.

    side 0 (lower line): the largest APU power the battery can take;
    side 1 (upper line): the smallest APU power the battery can deliver
    with (battery alone where it can). (nan, -1) if none is feasible.
    """
    nu = power.shape[1]
    e = interp1_clamped(x, soc_grid_b, ocv_b)
    rd = interp1_clamped(x, soc_grid_b, rdis_b)
    rc = interp1_clamped(x, soc_grid_b, rchg_b)
    for step in range(nu):
        j = nu - 1 - step if side == 0 else step
        p = power[k, j]
        r = rd if p >= 0.0 else rc
        if e * e - 4.0 * r * p < 0.0:
            continue
        current = terminal_current(e, r, p)
        if current > bounds[BOUND_I_DISCHARGE_MAX] or -current > bounds[BOUND_I_CHARGE_MAX]:
            continue
        return x - current * (dt[k] / bounds[BOUND_CAPACITY_C]), j
    return np.nan, -1


@njit(cache=True, error_model="numpy")
def boundary_lines(final_lo, final_hi, power, fuel, dt, bounds, soc_grid_b, ocv_b, rdis_b,
                   rchg_b, lo_x, hi_x, lo_step, hi_step, lo_clamped, hi_clamped):
    """Lowest and highest SOC per step from which the final window is reachable.

    The lower line charges at the largest APU power the battery can take,
    the upper one at the smallest the battery can do with (off where the
    battery alone can drive); each point is found by bisection on the
    battery's own step (monotone in the starting SOC). Where a line leaves
    the SOC window it is clamped to it (``*_clamped``). ``lo_step`` and
    ``hi_step`` receive the fuel of each line's step [kg]; the backward pass
    accumulates them into the lines' costs, taking a clamped point's cost
    from the grid, so that a line that leaves the window edge again carries
    the cost of where it really continues. Returns the first step (counted
    from the end) at which the lines cross, or -1.
    """
    n = dt.size
    lo_x[n] = final_lo
    hi_x[n] = final_hi
    lo_step[n] = 0.0
    hi_step[n] = 0.0
    for k in range(n - 1, -1, -1):
        for side in range(2):
            target = lo_x[k + 1] if side == 0 else hi_x[k + 1]
            # Clamped: from the window's edge the extreme control still lands
            # inside the next band (checked directly: bisection never returns
            # the edge itself, and a line taken for unclamped there would carry
            # the cost of a landing point it does not reach).
            edge = bounds[BOUND_SOC_MIN] if side == 0 else bounds[BOUND_SOC_MAX]
            xe, je = _extreme_step(edge, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b,
                                   rchg_b)
            if je >= 0 and ((side == 0 and xe >= target) or (side == 1 and xe <= target)):
                if side == 0:
                    lo_x[k] = edge
                    lo_clamped[k] = True
                    lo_step[k] = fuel[k, je]
                else:
                    hi_x[k] = edge
                    hi_clamped[k] = True
                    hi_step[k] = fuel[k, je]
                continue
            a = bounds[BOUND_SOC_MIN]
            b = bounds[BOUND_SOC_MAX]
            j_used = -1
            for _ in range(80):
                mid = 0.5 * (a + b)
                xn, j = _extreme_step(mid, k, side, power, dt, bounds, soc_grid_b, ocv_b,
                                      rdis_b, rchg_b)
                if j < 0:
                    # Nothing feasible here: more charge (higher SOC) helps.
                    a = mid
                    continue
                j_used = j
                if xn < target:
                    a = mid
                else:
                    b = mid
            x = 0.5 * (a + b)
            if j_used < 0:
                x = bounds[BOUND_SOC_MIN] if side == 0 else bounds[BOUND_SOC_MAX]
                j_used = 0
            if side == 0:
                if x <= bounds[BOUND_SOC_MIN]:
                    x = bounds[BOUND_SOC_MIN]
                    lo_clamped[k] = True
                lo_x[k] = x
                lo_step[k] = fuel[k, j_used]
            else:
                if x >= bounds[BOUND_SOC_MAX]:
                    x = bounds[BOUND_SOC_MAX]
                    hi_clamped[k] = True
                hi_x[k] = x
                hi_step[k] = fuel[k, j_used]
        if lo_x[k] > hi_x[k] + BOUNDARY_TOL:
            return k
    return -1


@njit(cache=True)
def line_costs(k, v_lo, v_hi, lo_step, hi_step, lo_clamped, hi_clamped, lo_v, hi_v):
    """Costs of the boundary lines at step k from those at k + 1.

    A clamped line sits on the grid edge and its cost is the grid's (the
    lower line's from ``v_lo``, the upper line's from ``v_hi``: the same V
    with one layer; with the APU state the on and the off layer);
    otherwise it is its step's fuel plus its cost one step later.
    """
    lo_v[k] = v_lo[0] if lo_clamped[k] else lo_step[k] + lo_v[k + 1]
    hi_v[k] = v_hi[v_hi.size - 1] if hi_clamped[k] else hi_step[k] + hi_v[k + 1]


@njit(cache=True, error_model="numpy", inline="always")
def combine_layers(a, b, pa, pb, start_cost, stop_cost):
    """Both layers' value and control at one state (engine or APU off / on at the start of
    the step) from the best "on" move (a, pa) and "off" move (b, pb): V_off = min(B, A +
    start), V_on = min(B + stop, A); ties keep the off move for V_off, the on move for V_on
    (as :func:`backward_two_layer_numpy`). Returns (v_off, policy_off, v_on, policy_on)."""
    if b <= a + start_cost:
        v_off, p_off = b, pb
    else:
        v_off, p_off = a + start_cost, pa
    if b + stop_cost < a:
        v_on, p_on = b + stop_cost, pb
    else:
        v_on, p_on = a, pa
    return v_off, p_off, v_on, p_on


@njit(cache=True, error_model="numpy", parallel=True, inline="always")
def layered_stage(v_off, v_on, lo_x, lo_on, lo_off, hi_x, hi_on, hi_off, grid0, dx, ocv, r_dis,
                  r_chg, power, fuel, apu_bad, dt, bounds, band_lo, band_hi, off_controls,
                  start_cost, stop_cost, policy_off, policy_on, age_kg_per_life, temp_k,
                  capacity_ah, severity):
    """One stage of backward induction, parallel over the SOC grid, in place.

    ``off_controls`` = 0: one layer, V_k(x) = min_j F[k, j] + V_{k+1}(x'), in
    ``v_on`` (``v_off`` and ``policy_off`` receive the same values).
    ``off_controls`` > 0: the APU (engine) off / on layers at the start of
    the step. Controls 0 .. ``off_controls`` - 1 lead to the off layer, the
    others to the on layer: per state A, the best "on" control against
    V_on(k+1), and B, the best "off" one against V_off(k+1), each with the
    whole row's key width (so the choice is the one-pass reference's), then
    :func:`combine_layers`. ``v_off`` / ``v_on`` hold the layers at k + 1 on
    entry and at k on return; ``lo_on`` / ``hi_on`` and ``lo_off`` / ``hi_off``
    are the boundary lines' costs of each layer at k + 1.

    ``age_kg_per_life`` > 0 adds the battery ageing of every feasible pair
    (:func:`ems.dp.ageing.add_battery_ageing`, at ``temp_k``, ``capacity_ah``
    and the packed ``severity`` model); at 0 the stage is the fuel-only one.

    Every feasible (state, control) pair is evaluated; what makes it fast
    is that the evaluations are branch-free and vectorised. Exact, so the
    NumPy references (no structure used) give the identical result:

    * states outside this stage's boundary lines (``band_lo``, ``band_hi``)
      cannot reach the final window: V = inf without evaluation, and the
      parallel loop runs over the band only, in contiguous chunks;
    * the feasible controls of a state are one contiguous range
      (:func:`_landing`); its ends are walked from the previous state's,
      which are almost always the same, so the limits cost two scalar
      evaluations per state instead of one test per pair;
    * the controls are ordered by falling battery power, so they split into
      a discharging and a charging run with one resistance each, and within
      a run the reciprocal of the resistance is loop-invariant;
    * the next SOCs of one state span a cell or two of the grid (the SOC
      moves 1e-5..1e-4 per step): the cost-to-go's linear piece is then a
      select, and the loop over the controls vectorises; a state whose
      landing points span more cells takes a second, scalar pass over them;
    * the least-cost control is one integer reduction
      (:func:`_least_cost_control`);
    * the off layer's one or two controls are tested pair by pair
      (:func:`_each_best`).

    Inlined (numba IR) into :func:`backward_stages` only: each inlined copy
    of the stage costs about a minute of compilation.
    """
    nx = ocv.size
    nu = power.size
    ncell = nx - 1
    bits = control_bits(nu)
    inv_dx = 1.0 / dx
    dt_c = dt / bounds[BOUND_CAPACITY_C]
    two = off_controls > 0
    s_on = np.empty(ncell)
    o_on = np.empty(ncell)
    cost_to_go_cells(v_on, lo_x, lo_on, hi_x, hi_on, grid0, dx, s_on, o_on)
    s_off = np.empty(ncell if two else 0)
    o_off = np.empty(ncell if two else 0)
    if two:
        cost_to_go_cells(v_off, lo_x, lo_off, hi_x, hi_off, grid0, dx, s_off, o_off)
    p_on = power[off_controls:]
    p_off = power[:off_controls]
    f_on = np.empty(p_on.size)
    f_off = np.empty(p_off.size)
    split_on = _usable_fuel(p_on, fuel[off_controls:], apu_bad[off_controls:], f_on)
    _usable_fuel(p_off, fuel[:off_controls], apu_bad[:off_controls], f_off)
    i_lo, i_hi = _band_rows(grid0, dx, nx, band_lo, band_hi)
    # Outside the band every layer is inf (control 0), as combine_layers makes it of
    # two inf moves.
    _outside_band(v_off, policy_off, i_lo, i_hi)
    _outside_band(v_on, policy_on, i_lo, i_hi)
    count = i_hi + 1 - i_lo
    n_chunks = min(_CHUNKS, max(count, 1))
    # One scratch row per chunk, allocated here: numba's parallel diagnostics
    # report an np.empty in the loop body as hoisted out of the parallel loop;
    # explicit rows make each chunk's scratch its own.
    costs = np.empty((n_chunks, nu))
    socs = np.empty((n_chunks, nu))
    for chunk in prange(n_chunks):
        cost = costs[chunk]
        xq = socs[chunk]
        ja = 0
        jb = p_on.size - 1
        for i in range(i_lo + count * chunk // n_chunks, i_lo + count * (chunk + 1) // n_chunks):
            a = INF
            pa = 0
            if p_on.size > 0:
                a, j_on, ja, jb = _state_best(i, ja, jb, grid0, dx, ocv, r_dis, r_chg, p_on,
                                              f_on, cost, xq, split_on, dt, dt_c, bounds, lo_x,
                                              hi_x, inv_dx, ncell, s_on, o_on, age_kg_per_life,
                                              temp_k, capacity_ah, severity, bits)
                pa = j_on + off_controls if a < INF else 0
            if not two:
                v_on[i] = a
                policy_on[i] = pa
                v_off[i] = a
                policy_off[i] = pa
                continue
            b, j_off = _each_best(i, grid0, dx, ocv, r_dis, r_chg, p_off, f_off, cost, dt, dt_c,
                                  bounds, lo_x, hi_x, inv_dx, ncell, s_off, o_off,
                                  age_kg_per_life, temp_k, capacity_ah, severity, bits)
            pb = j_off if b < INF else 0
            v_off[i], policy_off[i], v_on[i], policy_on[i] = combine_layers(a, b, pa, pb,
                                                                            start_cost, stop_cost)


@njit(cache=True, error_model="numpy", parallel=True)
def backward_stages(power, fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis, r_chg, v_off, v_on,
                    k_stop, k_start, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped, lo_on,
                    hi_off, off_controls, start_cost, stop_cost, policy_off, policy_on, keep_all,
                    v_all, age_kg_per_life, temp_k, capacity_ah, severity):
    """Stages ``k_start - 1`` down to ``k_stop`` of the backward induction (one block).

    One layer (``off_controls`` = 0): ``v_on`` holds V at step ``k_start`` on
    entry and at ``k_stop`` on return (``v_off`` receives the same, and may be
    the same array; so may ``policy_off`` and ``policy_on``); ``lo_on`` /
    ``hi_off`` hold the boundary lines' costs from ``k_start`` on and receive
    the block's; ``keep_all`` copies each stage's V into ``v_all``.
    Two layers (``off_controls`` > 0, :func:`layered_stage`): ``v_off`` and
    ``v_on`` the layers, ``lo_on`` (the lower line runs the APU or engine) and
    ``hi_off`` (the upper line leaves it off) the lines' layer costs; the
    off layer's lower line costs a start more, the on layer's upper line a
    stop more. The caller runs the stages in blocks so that it can choose
    the thread count between them (:class:`ems.workers.ThreadChooser`);
    results do not depend on the blocks or the threads.
    :func:`layered_stage` is inlined (numba IR) into this loop, so its
    parallel loop is this function's own: a parallel kernel *called* from
    another compiled function is mislinked by numba's cache (numba issue
    #8578, a segfault when run from the cache).
    """
    n = dt.size
    nx = v_on.size
    two = off_controls > 0
    for k in range(k_start - 1, k_stop - 1, -1):
        last = k + 1 >= n
        lo_off_next = lo_on[k + 1] + (start_cost if two and not last else 0.0)
        hi_on_next = hi_off[k + 1] + (stop_cost if two and not last else 0.0)
        layered_stage(v_off, v_on, lo_x[k + 1], lo_on[k + 1], lo_off_next, hi_x[k + 1],
                      hi_on_next, hi_off[k + 1], grid0, dx, ocv, r_dis, r_chg, power[k],
                      fuel[k], apu_bad[k], dt[k], bounds, lo_x[k], hi_x[k], off_controls,
                      start_cost, stop_cost, policy_off[k], policy_on[k], age_kg_per_life,
                      temp_k, capacity_ah, severity)
        line_costs(k, v_on, v_off, lo_step, hi_step, lo_clamped, hi_clamped, lo_on, hi_off)
        if keep_all:
            for i in range(nx):
                v_all[k, i] = v_on[i]


# ------------------------------------------------------------- reference
def _pairs_numpy(grid0, dx, ocv, r_dis, r_chg, power, apu_bad, dt, bounds, lo_x, hi_x):
    """Every (state, control) pair of a stage, vectorised: (feasible, landing between the
    next stage's boundary lines, the landing clipped to them, its cell)."""
    nx = ocv.size
    x = grid0 + np.arange(nx) * dx
    p = power[None, :]
    r = np.where(p >= 0.0, r_dis[:, None], r_chg[:, None])
    e = ocv[:, None]
    disc = e * e - 4.0 * r * p
    with np.errstate(invalid="ignore", divide="ignore"):
        # terminal_current, vectorised (the same operations in the same order)
        current = (e - np.sqrt(np.maximum(disc, 0.0))) * (0.5 / r)
        voltage = e - r * current
        xn = x[:, None] - current * (dt / bounds[BOUND_CAPACITY_C])
    ok = ((disc >= 0.0) & (current <= bounds[BOUND_I_DISCHARGE_MAX])
          & (-current <= bounds[BOUND_I_CHARGE_MAX])
          & (voltage >= bounds[BOUND_V_MIN]) & (voltage <= bounds[BOUND_V_MAX])
          & (xn >= bounds[BOUND_SOC_MIN] - 1e-12) & (xn <= bounds[BOUND_SOC_MAX] + 1e-12)
          & ~apu_bad[None, :])
    inside = ok & (xn >= lo_x - BOUNDARY_TOL) & (xn <= hi_x + BOUNDARY_TOL)
    xq = np.clip(np.where(np.isfinite(xn), xn, lo_x), lo_x, hi_x)
    # cell_index, vectorised
    c = np.clip(((xq - grid0) * (1.0 / dx)).astype(np.int64), 0, nx - 2)
    return ok, inside, xq, c


def _keys_numpy(cost):
    """:func:`_least_cost_control`'s integer keys of a (states, controls) cost array, and
    the mask of their index bits."""
    nu = cost.shape[1]
    mask = (1 << int(control_bits(nu))) - 1
    b = cost.view(np.int64)
    keys = ((b ^ ((b >> 63) & int(_MAX_KEY))) & ~mask) | np.arange(nu, dtype=np.int64)[None, :]
    return keys, mask


def backward_stage_numpy(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, ocv, r_dis, r_chg, power,
                         fuel, apu_bad, dt, bounds):
    """The same stage as :func:`layered_stage` with one layer, vectorised over states x
    controls (no pruning)."""
    nx = ocv.size
    slope = np.empty(nx - 1)
    offset = np.empty(nx - 1)
    cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset)
    ok, inside, xq, c = _pairs_numpy(grid0, dx, ocv, r_dis, r_chg, power, apu_bad, dt, bounds,
                                     lo_x, hi_x)
    ctg = np.where(inside, slope[c] * xq + offset[c], np.inf)
    cost = np.where(ok, fuel[None, :] + ctg, np.inf)
    keys, mask = _keys_numpy(cost)
    policy = keys.min(axis=1) & mask
    return cost[np.arange(nx), policy], policy


def two_layer_stage_numpy(v_off, v_on, lo_x, lo_on, lo_off, hi_x, hi_on, hi_off, grid0, dx, ocv,
                          r_dis, r_chg, power, fuel, apu_bad, dt, bounds, off_controls=1):
    """One stage of the on/off recursion, vectorised over states x controls (no band, no
    structure): (a, pa) the least cost and control of the on controls against V_on,
    (b, pb) of the off controls 0 .. ``off_controls`` - 1 against V_off (control 0 and
    cost inf where none is feasible), with :func:`_least_cost_control`'s keys."""
    nx = ocv.size
    nu = power.size
    cells = []
    for v, lv, hv in ((v_on, lo_on, hi_on), (v_off, lo_off, hi_off)):
        slope = np.empty(nx - 1)
        offset = np.empty(nx - 1)
        cost_to_go_cells(v, lo_x, lv, hi_x, hv, grid0, dx, slope, offset)
        cells.append((slope, offset))
    ok, inside, xq, c = _pairs_numpy(grid0, dx, ocv, r_dis, r_chg, power, apu_bad, dt, bounds,
                                     lo_x, hi_x)
    (s_on, o_on), (s_off, o_off) = cells
    on = np.arange(nu)[None, :] >= off_controls
    ctg = np.where(inside, np.where(on, s_on[c], s_off[c]) * xq + np.where(on, o_on[c], o_off[c]),
                   np.inf)
    cost = np.where(ok, fuel[None, :] + ctg, np.inf)
    keys, mask = _keys_numpy(cost)
    rows = np.arange(nx)
    pb = keys[:, :off_controls].min(axis=1) & mask
    b = cost[rows, pb]
    pb = np.where(b < np.inf, pb, 0)
    keys[:, :off_controls] = int(_MAX_KEY)
    pa = keys.min(axis=1) & mask
    a = cost[rows, pa]
    pa = np.where(a < np.inf, pa, 0)
    return a, pa, b, pb


def backward_two_layer_numpy(problem, v_final, lines, start_cost, stop_cost=0.0):
    """The on/off recursion with :func:`two_layer_stage_numpy`: (V_off, V_on, policy_off,
    policy_on); the NumPy reference of :func:`ems.dp.solver.backward` with a start or stop
    cost. ``lines``: the boundary lines (``lo_x``, ``hi_x``, ``lo_step``, ``hi_step``,
    ``lo_clamped``, ``hi_clamped``, ``lo_v``, ``hi_v``; :func:`boundary_lines`)."""
    n, nx, nu = problem.shape
    grid = problem.soc_grid
    grid0, dx = float(grid[0]), float(grid[1] - grid[0])
    lo_x, hi_x = lines["lo_x"], lines["hi_x"]
    lo_step, hi_step = lines["lo_step"], lines["hi_step"]
    lo_on = np.empty(n + 1)
    hi_off = np.empty(n + 1)
    lo_on[n] = lines["lo_v"][n]
    hi_off[n] = lines["hi_v"][n]
    v_off = v_final.copy()
    v_on = v_final.copy()
    policy_off = np.empty((n, nx), dtype=np.int64)
    policy_on = np.empty((n, nx), dtype=np.int64)
    for k in range(n - 1, -1, -1):
        lo_off = lo_on[k + 1] + (start_cost if k + 1 < n else 0.0)
        hi_on = hi_off[k + 1] + (stop_cost if k + 1 < n else 0.0)
        a, pa, b, pb = two_layer_stage_numpy(
            v_off, v_on, lo_x[k + 1], lo_on[k + 1], lo_off, hi_x[k + 1], hi_on, hi_off[k + 1],
            grid0, dx, problem.ocv_v, problem.r_discharge_ohm, problem.r_charge_ohm,
            problem.battery_power_w[k], problem.fuel_kg[k], problem.apu_infeasible[k],
            problem.dt_s[k], problem.bounds, problem.off_controls)
        v_off = np.where(b <= a + start_cost, b, a + start_cost)
        policy_off[k] = np.where(b <= a + start_cost, pb, pa)
        v_on = np.where(b + stop_cost < a, b + stop_cost, a)
        policy_on[k] = np.where(b + stop_cost < a, pb, pa)
        line_costs(k, v_on, v_off, lo_step, hi_step, lines["lo_clamped"], lines["hi_clamped"],
                   lo_on, hi_off)
    return v_off, v_on, policy_off, policy_on


@njit(cache=True, error_model="numpy")
def extreme_control(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b):
    """The boundary line's control at SOC x of step k (side 0: lower line, 1: upper), and
    its next SOC: (next SOC, control index), (nan, -1) if none (for objective terms that
    the lines' costs carry beside the fuel)."""
    return _extreme_step(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b)
