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
#: Runs of at most this many controls are evaluated pair by pair (:func:`_costs_each`).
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


@njit(cache=True, error_model="numpy", inline="always")
def _costs_each(power, fuel, cost, x, e, r_dis, r_chg, dt_c, bounds, lo_x, hi_x, grid0, inv_dx,
                ncell, slope, offset, bits):
    """cost[j] = fuel[j] + V(next SOC) of every control (inf where infeasible), and the
    least-cost control: for a run of a few controls (the off layer's one or two), where
    locating the feasible range would cost more than testing each pair."""
    nu = power.size
    for j in range(nu):
        xn, low, high = _landing(x, e, r_dis, r_chg, power[j], dt_c, bounds, lo_x, hi_x)
        if low or high:
            cost[j] = INF
        else:
            q = min(max(xn, lo_x), hi_x)
            c = cell_index((q - grid0) * inv_dx, ncell)
            cost[j] = fuel[j] + (slope[c] * q + offset[c])
    return _least_cost_control(cost, 0, nu - 1, bits)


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


@njit(cache=True, error_model="numpy", parallel=True, inline="always")
def backward_stage(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, ocv, r_dis, r_chg, power, fuel,
                   apu_bad, dt, bounds, v_out, policy_out, band_lo, band_hi, age_kg_per_life,
                   temp_k, capacity_ah, severity, bits, column0):
    """One stage of backward induction, parallel over the SOC grid.

    ``power``, ``fuel``, ``apu_bad`` may be a run of a row's controls that starts
    at column ``column0`` (the policy names the row's column); ``bits`` is the key
    width of the whole row's least-cost reduction (:func:`control_bits`), so a run
    picks the control the whole row's reduction would among the same columns.

    ``age_kg_per_life`` > 0 adds the battery ageing of every feasible pair
    (:func:`ems.dp.ageing.add_battery_ageing`, at ``temp_k``, ``capacity_ah``
    and the packed ``severity`` model); at 0 the stage is the fuel-only one.

    Every feasible (state, control) pair is evaluated; what makes it fast
    is that the evaluations are branch-free and vectorised. Exact, so the
    NumPy reference (no structure used) gives the identical result:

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
      (:func:`_least_cost_control`).
    """
    nx = ocv.size
    nu = power.size
    ncell = nx - 1
    slope = np.empty(ncell)
    offset = np.empty(ncell)
    cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset)
    inv_dx = 1.0 / dx
    fuel_ok = np.empty(nu)
    split = nu              # first charging control (battery power < 0)
    for j in range(nu - 1, -1, -1):
        fuel_ok[j] = INF if apu_bad[j] else fuel[j]
        if power[j] < 0.0:
            split = j
    dt_c = dt / bounds[BOUND_CAPACITY_C]
    margin = 1e-9
    i_lo = 0
    while i_lo < nx and grid0 + i_lo * dx < band_lo - margin:
        v_out[i_lo] = INF
        policy_out[i_lo] = 0
        i_lo += 1
    i_hi = nx - 1
    while i_hi >= i_lo and grid0 + i_hi * dx > band_hi + margin:
        v_out[i_hi] = INF
        policy_out[i_hi] = 0
        i_hi -= 1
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
        jb = nu - 1
        for i in range(i_lo + count * chunk // n_chunks, i_lo + count * (chunk + 1) // n_chunks):
            x = grid0 + i * dx
            e = ocv[i]
            rd = r_dis[i]
            rc = r_chg[i]
            if nu <= _FEW_CONTROLS and age_kg_per_life <= 0.0:
                best_j = _costs_each(power, fuel_ok, cost, x, e, rd, rc, dt_c, bounds, lo_x,
                                     hi_x, grid0, inv_dx, ncell, slope, offset, bits)
                best = cost[best_j]
                v_out[i] = best
                policy_out[i] = best_j + column0 if best < INF else 0
                continue
            ja, xa = _first_not_low(min(ja, nu - 1), x, e, rd, rc, power, dt_c, bounds, lo_x,
                                    hi_x)
            jb, xb = _last_not_high(max(jb, 0), x, e, rd, rc, power, dt_c, bounds, lo_x, hi_x)
            if ja > jb:
                v_out[i] = INF
                policy_out[i] = 0
                ja = min(ja, nu - 1)
                jb = max(jb, 0)
                continue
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
                _costs_three_cells(power, fuel_ok, cost, ja, d_end, x, e, rd, dt_c, lo_x, hi_x,
                                   grid0, inv_dx, f1, f2, slope[ca], offset[ca], slope[c1],
                                   offset[c1], slope[c2], offset[c2])
                _costs_three_cells(power, fuel_ok, cost, c_start, jb, x, e, rc, dt_c, lo_x,
                                   hi_x, grid0, inv_dx, f1, f2, slope[ca], offset[ca], slope[c1],
                                   offset[c1], slope[c2], offset[c2])
            else:
                _next_socs(power, xq, ja, d_end, x, e, rd, dt_c, lo_x, hi_x)
                _next_socs(power, xq, c_start, jb, x, e, rc, dt_c, lo_x, hi_x)
                _costs_any_cell(xq, fuel_ok, cost, ja, jb, grid0, inv_dx, ncell, slope, offset)
            if age_kg_per_life > 0.0:
                add_battery_ageing(cost, power, ja, jb, x, e, rd, rc, dt, dt_c,
                                   age_kg_per_life, temp_k, capacity_ah, severity)
            best_j = _least_cost_control(cost, ja, jb, bits)
            best = cost[best_j]
            v_out[i] = best
            policy_out[i] = best_j + column0 if best < INF else 0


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
def line_costs(k, v_out, lo_step, hi_step, lo_clamped, hi_clamped, lo_v, hi_v):
    """Costs of the boundary lines at step k from those at k + 1.

    A clamped line sits on the grid edge and its cost is the grid's;
    otherwise it is its step's fuel plus its cost one step later.
    """
    lo_v[k] = v_out[0] if lo_clamped[k] else lo_step[k] + lo_v[k + 1]
    hi_v[k] = v_out[v_out.size - 1] if hi_clamped[k] else hi_step[k] + hi_v[k + 1]


@njit(cache=True, error_model="numpy", parallel=True)
def backward_stages(power, fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis, r_chg, v_next,
                    v_out, k_stop, k_start, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped,
                    policy, keep_all, v_all, lo_v, hi_v, age_kg_per_life, temp_k, capacity_ah,
                    severity):
    """Stages ``k_start - 1`` down to ``k_stop`` of the backward induction (one block).

    ``v_next`` holds V at step ``k_start`` on entry and V at ``k_stop`` on
    return; ``v_out`` is scratch of the same size. ``lo_v``/``hi_v`` hold the
    boundary lines' costs from ``k_start`` on and receive the block's
    (:func:`line_costs`). The caller runs the stages in blocks so that it
    can choose the thread count between them (:class:`ems.workers.ThreadChooser`);
    results do not depend on the blocks or the threads.
    :func:`backward_stage` is inlined (numba IR) into this loop, so its
    parallel loop is this function's own: a parallel kernel *called* from
    another compiled function is mislinked by numba's cache (numba issue
    #8578, a segfault when run from the cache).
    """
    pol = np.empty(v_next.size, dtype=np.int64)
    row_bits = control_bits(power.shape[1])
    a = v_next
    b = v_out
    for k in range(k_start - 1, k_stop - 1, -1):
        backward_stage(a, lo_x[k + 1], lo_v[k + 1], hi_x[k + 1], hi_v[k + 1], grid0, dx,
                       ocv, r_dis, r_chg, power[k], fuel[k], apu_bad[k], dt[k], bounds, b,
                       pol, lo_x[k], hi_x[k], age_kg_per_life, temp_k, capacity_ah, severity,
                       row_bits, 0)
        for i in range(pol.size):
            policy[k, i] = pol[i]
        line_costs(k, b, lo_step, hi_step, lo_clamped, hi_clamped, lo_v, hi_v)
        if keep_all:
            for i in range(pol.size):
                v_all[k, i] = b[i]
        a, b = b, a
    if (k_start - k_stop) % 2 == 1:
        for i in range(v_next.size):
            v_next[i] = v_out[i]


@njit(cache=True, error_model="numpy", parallel=True)
def backward_two_layer_stages(power, fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis, r_chg,
                              v_off, v_on, k_stop, k_start, lo_x, lo_step, hi_x, hi_step,
                              lo_clamped, hi_clamped, lo_on, hi_off, start_cost, stop_cost,
                              off_controls, policy_off, policy_on, age_kg_per_life, temp_k,
                              capacity_ah, severity):
    """Stages ``k_start - 1`` down to ``k_stop`` of the two-layer (engine or APU off / on)
    recursion, one block (:func:`ems.dp.solver.backward` with a start or stop cost).

    From either layer, controls 0 .. ``off_controls`` - 1 lead to the off layer and
    any other to the on layer: V_off = min(B, A + start), V_on = min(B + stop, A),
    with B the best of the off controls against V_off(k+1) and A the best of the
    others against V_on(k+1), each one :func:`backward_stage` over its layer's
    columns with the whole row's key width (so the choice is the one-pass
    reference's, :func:`backward_two_layer_numpy`). ``v_off`` / ``v_on`` hold the
    layers at ``k_start`` on entry and at ``k_stop`` on return; ``lo_on`` (the
    lower line runs the engine) and ``hi_off`` (the upper line leaves it off) the
    lines' layer costs from ``k_start`` on, and receive the block's. Compiled as
    one loop (both stages inlined, as in :func:`backward_stages`): a Python loop
    over the stages cost about 35 us a step, a quarter of a P2 NEDC solve.
    """
    n = dt.size
    nx = v_off.size
    nu = power.shape[1]
    bits = control_bits(nu)
    a = np.empty(nx)
    b = np.empty(nx)
    pa = np.empty(nx, dtype=np.int64)
    pb = np.empty(nx, dtype=np.int64)
    for k in range(k_start - 1, k_stop - 1, -1):
        lo_off_next = lo_on[k + 1] + (start_cost if k + 1 < n else 0.0)
        hi_on_next = hi_off[k + 1] + (stop_cost if k + 1 < n else 0.0)
        if nu > off_controls:
            backward_stage(v_on, lo_x[k + 1], lo_on[k + 1], hi_x[k + 1], hi_on_next, grid0, dx,
                           ocv, r_dis, r_chg, power[k, off_controls:], fuel[k, off_controls:],
                           apu_bad[k, off_controls:], dt[k], bounds, a, pa, lo_x[k], hi_x[k],
                           age_kg_per_life, temp_k, capacity_ah, severity, bits, off_controls)
        else:
            a[:] = INF
            pa[:] = 0
        backward_stage(v_off, lo_x[k + 1], lo_off_next, hi_x[k + 1], hi_off[k + 1], grid0, dx,
                       ocv, r_dis, r_chg, power[k, :off_controls], fuel[k, :off_controls],
                       apu_bad[k, :off_controls], dt[k], bounds, b, pb, lo_x[k], hi_x[k],
                       age_kg_per_life, temp_k, capacity_ah, severity, bits, 0)
        combine_layers(a, b, pa, pb, start_cost, stop_cost, v_off, v_on, policy_off[k],
                       policy_on[k])
        lo_on[k] = v_on[0] if lo_clamped[k] else lo_step[k] + lo_on[k + 1]
        hi_off[k] = v_off[nx - 1] if hi_clamped[k] else hi_step[k] + hi_off[k + 1]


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
    """The same stage as :func:`backward_stage`, vectorised over states x controls (no pruning)."""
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
        lo_on[k] = v_on[0] if lines["lo_clamped"][k] else lo_step[k] + lo_on[k + 1]
        hi_off[k] = v_off[nx - 1] if lines["hi_clamped"][k] else hi_step[k] + hi_off[k + 1]
    return v_off, v_on, policy_off, policy_on


@njit(cache=True, error_model="numpy")
def extreme_control(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b):
    """The boundary line's control at SOC x of step k (side 0: lower line, 1: upper), and
    its next SOC: (next SOC, control index), (nan, -1) if none (for objective terms that
    the lines' costs carry beside the fuel)."""
    return _extreme_step(x, k, side, power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b)


@njit(cache=True, inline="always")
def combine_layers(a, b, pa, pb, start_cost, stop_cost, v_off, v_on, policy_off, policy_on):
    """The two layers' values and policies (engine or APU off / on) from the best "off" (b, pb)
    and "on" (a, pa) moves: the DP's start/stop layers (:func:`ems.dp.solver.backward`)."""
    for i in range(a.size):
        if b[i] <= a[i] + start_cost:
            v_off[i] = b[i]
            policy_off[i] = pb[i]
        else:
            v_off[i] = a[i] + start_cost
            policy_off[i] = pa[i]
        if b[i] + stop_cost < a[i]:
            v_on[i] = b[i] + stop_cost
            policy_on[i] = pb[i]
        else:
            v_on[i] = a[i]
            policy_on[i] = pa[i]

