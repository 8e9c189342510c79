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
from ems.components.interpolation import _segment, interp1_clamped

INF = np.inf
#: SOC tolerance for landing on a boundary line [-].
BOUNDARY_TOL = 1e-12


@njit(cache=True, error_model="numpy")
def cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset):
    """V_{k+1} as one linear piece per grid cell: V(x) = slope[c] x + offset[c].

    Linear between grid values, and between a boundary line and the first
    grid point inside it (to the line's exact cost); cells outside the band
    or touching an infeasible value give inf. Returns the smallest finite
    value (a lower bound used to prune controls).
    """
    nx = v_next.size
    vmin = min(lo_v, hi_v)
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
            vmin = min(vmin, vl, vr)
    return vmin


@njit(cache=True, error_model="numpy", inline="always")
def cost_to_go(x, grid0, dx, ncell, slope, offset, lo_x, hi_x):
    """V_{k+1}(x) from the cells of :func:`cost_to_go_cells`; inf outside the band."""
    if x < lo_x - BOUNDARY_TOL or x > hi_x + BOUNDARY_TOL:
        return INF
    xq = min(max(x, lo_x), hi_x)
    c = int((xq - grid0) / dx)
    if c < 0:
        c = 0
    elif c > ncell - 1:
        c = ncell - 1
    # The same cell as the backward pass: edges[c] <= xq < edges[c + 1].
    while c > 0 and grid0 + dx * c > xq:
        c -= 1
    while c < ncell - 1 and grid0 + dx * (c + 1) <= xq:
        c += 1
    return slope[c] * xq + offset[c]


@njit(cache=True, error_model="numpy", inline="always")
def next_soc(x, e, r_dis, r_chg, p, dt, bounds):
    """SOC after one step at battery power ``p``; -2 above the SOC window, -1 otherwise infeasible.

    NaN-free: every infeasible case returns a negative flag.
    """
    r = r_dis if p >= 0.0 else r_chg
    if e * e - 4.0 * r * p < 0.0:
        return -1.0
    current = terminal_current(e, r, p)
    if current > bounds[3] or -current > bounds[4]:
        return -1.0
    voltage = e - r * current
    if voltage < bounds[5] or voltage > bounds[6]:
        return -1.0
    xn = x - current * dt / bounds[0]
    if xn > bounds[2] + 1e-12:
        return -2.0
    if xn < bounds[1] - 1e-12:
        return -1.0
    return xn


@njit(cache=True, error_model="numpy", parallel=True)
def backward_stage(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, ocv, r_dis, r_chg, power, fuel,
                   apu_bad, dt, bounds, v_out, policy_out, band_lo=-INF, band_hi=INF):
    """One stage of backward induction, parallel over the SOC grid.

    Exact prunings, which change the work but never the result:

    * states outside this stage's boundary lines (``band_lo``, ``band_hi``)
      cannot reach the final window: V = inf without evaluation, and the
      parallel loop runs over the band only (balanced between threads);
    * the next SOC rises with the APU power (less battery discharge), so the
      controls landing inside the next band are one contiguous range: its
      start is found by bisection, the scan stops past its end, and the
      grid cell of the next SOC is tracked upward instead of searched;
    * controls come in order of non-decreasing fuel: once the remaining
      fuel plus the smallest cost-to-go cannot beat the best found, stop.
    """
    nx = ocv.size
    nu = power.size
    ncell = nx - 1
    slope = np.empty(ncell)
    offset = np.empty(ncell)
    vmin = cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset)
    edges = grid0 + dx * np.arange(nx)
    fuel_rest = np.empty(nu)
    running = INF
    for j in range(nu - 1, -1, -1):
        if not apu_bad[j]:
            running = min(running, fuel[j])
        fuel_rest[j] = running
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
    for i in prange(i_lo, i_hi + 1):
        x = grid0 + i * dx
        best = INF
        best_j = 0
        e = ocv[i]
        # First control whose next SOC reaches the band (bisection).
        a = 0
        b = nu - 1
        xb = next_soc_unbounded(x, e, r_dis[i], r_chg[i], power[b], dt, bounds)
        if not (xb < lo_x - BOUNDARY_TOL):
            while b - a > 1:
                m = (a + b) >> 1
                xm = next_soc_unbounded(x, e, r_dis[i], r_chg[i], power[m], dt, bounds)
                if xm < lo_x - BOUNDARY_TOL:
                    a = m
                else:
                    b = m
            xa = next_soc_unbounded(x, e, r_dis[i], r_chg[i], power[a], dt, bounds)
            start = a if xa >= lo_x - BOUNDARY_TOL else b
            c = -1
            for j in range(start, nu):
                if fuel_rest[j] + vmin >= best:
                    break
                if apu_bad[j]:
                    continue
                xn = next_soc(x, e, r_dis[i], r_chg[i], power[j], dt, bounds)
                if xn < 0.0:
                    if xn == -2.0:
                        break
                    continue
                if xn > hi_x + BOUNDARY_TOL:
                    break
                if xn < lo_x - BOUNDARY_TOL:
                    continue
                xq = min(max(xn, lo_x), hi_x)
                if c < 0:
                    c = _segment(xq, edges)
                while c < ncell - 1 and edges[c + 1] <= xq:
                    c += 1
                cost = fuel[j] + (slope[c] * xq + offset[c])
                if cost < best:
                    best = cost
                    best_j = j
        v_out[i] = best
        policy_out[i] = best_j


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
        if current > bounds[3] or -current > bounds[4]:
            continue
        return x - current * dt[k] / bounds[0], j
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
            edge = bounds[1] if side == 0 else bounds[2]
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
            a = bounds[1]
            b = bounds[2]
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
                x = bounds[1] if side == 0 else bounds[2]
                j_used = 0
            if side == 0:
                if x <= bounds[1]:
                    x = bounds[1]
                    lo_clamped[k] = True
                lo_x[k] = x
                lo_step[k] = fuel[k, j_used]
            else:
                if x >= bounds[2]:
                    x = bounds[2]
                    hi_clamped[k] = True
                hi_x[k] = x
                hi_step[k] = fuel[k, j_used]
        if lo_x[k] > hi_x[k] + BOUNDARY_TOL:
            return k
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def next_soc_unbounded(x, e, r_dis, r_chg, p, dt, bounds):
    """SOC after one step ignoring the SOC window (nan if the battery cannot deliver)."""
    r = r_dis if p >= 0.0 else r_chg
    if e * e - 4.0 * r * p < 0.0:
        return np.nan
    current = terminal_current(e, r, p)
    return x - current * dt / bounds[0]


# ------------------------------------------------------------- reference
def backward_stage_numpy(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, ocv, r_dis, r_chg, power,
                         fuel, apu_bad, dt, bounds):
    """The same stage as :func:`backward_stage`, vectorised over states x controls (no pruning)."""
    nx = ocv.size
    slope = np.empty(nx - 1)
    offset = np.empty(nx - 1)
    cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope, offset)
    x = grid0 + np.arange(nx) * dx
    p = power[None, :]
    r = np.where(p >= 0.0, r_dis[:, None], r_chg[:, None])
    e = ocv[:, None]
    disc = e * e - 4.0 * r * p
    with np.errstate(invalid="ignore", divide="ignore"):
        current = (e - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * r)
        voltage = e - r * current
        xn = x[:, None] - current * dt / bounds[0]
    ok = ((disc >= 0.0) & (current <= bounds[3]) & (-current <= bounds[4])
          & (voltage >= bounds[5]) & (voltage <= bounds[6])
          & (xn >= bounds[1] - 1e-12) & (xn <= bounds[2] + 1e-12) & ~apu_bad[None, :])
    inside = ok & (xn >= lo_x - BOUNDARY_TOL) & (xn <= hi_x + BOUNDARY_TOL)
    xq = np.clip(np.where(np.isfinite(xn), xn, lo_x), lo_x, hi_x)
    edges = grid0 + dx * np.arange(nx)
    c = np.clip(np.searchsorted(edges, xq, side="right") - 1, 0, nx - 2)
    ctg = np.where(inside, slope[c] * xq + offset[c], np.inf)
    cost = np.where(ok, fuel[None, :] + ctg, np.inf)
    policy = np.argmin(cost, axis=1)
    return cost[np.arange(nx), policy], policy
