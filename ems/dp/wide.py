"""Backward induction for SOC-only DPs whose next SOCs span many grid cells.

The series DP's kernel (:func:`ems.dp.kernels.backward_stage`) walks the
controls of one state at a time and is fast when the next SOCs of a state
fall in at most three grid cells (a big pack, 1e-5..1e-4 SOC per step). The
small packs of the parallel (P2) and power-split hybrids move up to 0.008
SOC per step, 10-20 cells of a 1001-point grid, so every state of that kernel
takes its scalar pass. This kernel turns the loops round: per block of
:data:`BLOCK` grid states, the controls are the outer loop and the states the
inner one. For one control the landing cell of state ``i`` is ``i + d_i``
with ``d_i`` almost constant over a block (the SOC change of a step varies
slowly with the SOC), so the cost-to-go's linear pieces are three shifted
*contiguous* loads and a select, and the loop over the states vectorises
whatever the step's SOC change; a block whose ``d_i`` spans more than three
cells takes a gathered pass (exact either way).

It is the same recursion as the NumPy reference
(:func:`ems.dp.kernels.backward_stage_numpy`), with the same arithmetic in
the same order (the feasibility tests, :func:`~ems.dp.kernels.cell_index`'s
cell rule, the integer keys of the least-cost control), so the two agree to
the last bit (tests). Every pair of the stage's band is evaluated: the
feasibility tests are selects, not a walk.

With an engine (or APU) on/off state the stage computes both layers in one
pass (:func:`two_layer_stage`): control 0 (engine off) against the off
layer's cost-to-go, the others against the on layer's, then the start / stop
costs combine them, so the two-state recursion costs one stage, not two.
:func:`backward_two_layer_numpy` is its NumPy reference.

An ageing objective adds the battery's life used by each feasible pair
(:func:`ems.dp.ageing.pair_ageing_kg`, the series DP's term) after fuel +
cost-to-go.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ems.components.ageing import SeverityParams, severity_packed
from ems.dp.ageing import pair_ageing_kg
from ems.dp.kernels import (BOUNDARY_TOL, backward_stage_numpy, boundary_lines, combine_layers,
                            control_bits, cost_to_go_cells, extreme_control, line_costs)
from ems.errors import EmsInputError
from ems.workers import thread_chooser
from ems.layout import (BOUND_CAPACITY_C, BOUND_I_CHARGE_MAX, BOUND_I_DISCHARGE_MAX, BOUND_SOC_MAX,
                        BOUND_SOC_MIN, BOUND_V_MAX, BOUND_V_MIN)

INF = np.inf
#: Grid states per block: the inner (vectorised) loop; its scratch stays in L1.
BLOCK = 64
#: Chunks of a stage's band for the parallel loop (a few per thread).
CHUNKS = 8
#: Padding of the cost-to-go pieces below the first cell and above the last: the
#: shifted loads of the fused pass (:func:`_block_fused`) reach up to two cells
#: below the first and a block and two cells above the last.
PAD = 2
PAD_TOP = BLOCK + 2
_MAX_KEY = np.int64(0x7FFFFFFFFFFFFFFF)
#: States this far outside a stage's boundary lines are not evaluated (as the series kernel).
_BAND_MARGIN = 1e-9


@njit(cache=True, error_model="numpy", inline="always")
def _pieces_padded(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx, slope_pad, offset_pad):
    """:func:`~ems.dp.kernels.cost_to_go_cells` into arrays padded by :data:`PAD` and :data:`PAD_TOP`."""
    ncell = v_next.size - 1
    cost_to_go_cells(v_next, lo_x, lo_v, hi_x, hi_v, grid0, dx,
                     slope_pad[PAD:PAD + ncell], offset_pad[PAD:PAD + ncell])
    for q in range(PAD):
        slope_pad[q] = 0.0
        offset_pad[q] = INF
    for q in range(PAD_TOP):
        slope_pad[PAD + ncell + q] = 0.0
        offset_pad[PAD + ncell + q] = INF


@njit(cache=True, error_model="numpy", inline="always")
def _band(nx, grid0, dx, band_lo, band_hi):
    """First and last grid state inside a stage's boundary lines (the series kernel's rule)."""
    i_lo = 0
    while i_lo < nx and grid0 + i_lo * dx < band_lo - _BAND_MARGIN:
        i_lo += 1
    i_hi = nx - 1
    while i_hi >= i_lo and grid0 + i_hi * dx > band_hi + _BAND_MARGIN:
        i_hi -= 1
    return i_lo, i_hi


@njit(cache=True, error_model="numpy", inline="always")
def _low_high(x, e, r_dis, r_chg, p, dt_c, bounds, lo_x, hi_x):
    """Which limits the pair (x, p) violates: ``low``, one that binds at high battery power
    (peak power, discharge current, minimum voltage, bottom of the window or of the band),
    ``high``, one that binds at low battery power (charge current, maximum voltage, top).

    The tests of :func:`_block_control`. With the controls sorted by falling
    battery power the pairs failing a low limit are a prefix of a state's
    controls and those failing a high one a suffix (current, voltage and next
    SOC are monotone in the power), so a state's feasible controls are one
    range; this only narrows which controls a block evaluates (the exact test
    is :func:`_block_control`'s, pair by pair).
    """
    r = r_dis if p >= 0.0 else r_chg
    disc = e * e - 4.0 * r * p
    current = (e - np.sqrt(max(disc, 0.0))) * (0.5 / r)
    voltage = e - r * current
    xn = x - current * dt_c
    low = (disc < 0.0 or current > bounds[BOUND_I_DISCHARGE_MAX] or voltage < bounds[BOUND_V_MIN]
           or xn < bounds[BOUND_SOC_MIN] - 1e-12 or xn < lo_x - BOUNDARY_TOL)
    high = (-current > bounds[BOUND_I_CHARGE_MAX] or voltage > bounds[BOUND_V_MAX]
            or xn > bounds[BOUND_SOC_MAX] + 1e-12 or xn > hi_x + BOUNDARY_TOL)
    return low, high


@njit(cache=True, error_model="numpy", inline="always")
def _control_range(ja, jb, x, e, r_dis, r_chg, power, dt_c, bounds, lo_x, hi_x):
    """First control not failing a low limit and last not failing a high one at state x,
    walked from the previous state's (``ja``, ``jb``: almost always the same)."""
    nu = power.size
    ja = min(max(ja, 0), nu - 1)
    low, high = _low_high(x, e, r_dis, r_chg, power[ja], dt_c, bounds, lo_x, hi_x)
    if low:
        while ja < nu - 1:
            ja += 1
            low, high = _low_high(x, e, r_dis, r_chg, power[ja], dt_c, bounds, lo_x, hi_x)
            if not low:
                break
        if low:
            ja = nu
    else:
        while ja > 0:
            low, high = _low_high(x, e, r_dis, r_chg, power[ja - 1], dt_c, bounds, lo_x, hi_x)
            if low:
                break
            ja -= 1
    jb = min(max(jb, 0), nu - 1)
    low, high = _low_high(x, e, r_dis, r_chg, power[jb], dt_c, bounds, lo_x, hi_x)
    if high:
        while jb > 0:
            jb -= 1
            low, high = _low_high(x, e, r_dis, r_chg, power[jb], dt_c, bounds, lo_x, hi_x)
            if not high:
                break
        if high:
            jb = -1
    else:
        while jb < nu - 1:
            low, high = _low_high(x, e, r_dis, r_chg, power[jb + 1], dt_c, bounds, lo_x, hi_x)
            if high:
                break
            jb += 1
    return ja, jb


@njit(cache=True, error_model="numpy", inline="always")
def _block_control(i0, m, grid0, dx, inv_dx, ncell, ocv, r_arr, half_inv_r, p, fuel_j, dt_c,
                   bounds, lo_x, hi_x, xq, base, d, cur):
    """Landing of one control from states i0 .. i0 + m - 1: clipped next SOC, fuel or inf
    (infeasible pair), landing cell minus state index; returns that offset's range.

    Branch-free (selects, int32 cells: AVX2 has no packed double to int64), so
    the loop vectorises around the square root.
    """
    i_max = bounds[BOUND_I_DISCHARGE_MAX]
    i_chg = bounds[BOUND_I_CHARGE_MAX]
    v_min = bounds[BOUND_V_MIN]
    v_max = bounds[BOUND_V_MAX]
    s_min = bounds[BOUND_SOC_MIN] - 1e-12
    s_max = bounds[BOUND_SOC_MAX] + 1e-12
    b_lo = lo_x - BOUNDARY_TOL
    b_hi = hi_x + BOUNDARY_TOL
    f_top = ncell + 1.0
    top = np.int32(ncell - 1)
    zero = np.int32(0)
    e_b = ocv[i0:i0 + m]
    r_b = r_arr[i0:i0 + m]
    h_b = half_inv_r[i0:i0 + m]
    f0 = np.float64(i0)
    i0_32 = np.int32(i0)
    d_min = np.int32(1 << 30)
    d_max = np.int32(-(1 << 30))
    for il in range(np.uint64(0), np.uint64(m)):
        e = e_b[il]
        r = r_b[il]
        # terminal_current (ems.components.battery), its operations in its order
        disc = e * e - 4.0 * r * p
        current = (e - np.sqrt(max(disc, 0.0))) * h_b[il]
        voltage = e - r * current
        xn = (grid0 + (f0 + np.float64(il)) * dx) - current * dt_c
        ok = ((disc >= 0.0) & (current <= i_max) & (-current <= i_chg) & (voltage >= v_min)
              & (voltage <= v_max) & (xn >= s_min) & (xn <= s_max) & (xn >= b_lo)
              & (xn <= b_hi))
        q = min(max(xn, lo_x), hi_x)
        # cell_index: truncation, then clipped (the clamp of f first changes nothing)
        c = np.int32(min(max((q - grid0) * inv_dx, -1.0), f_top))
        c = min(max(c, zero), top)
        xq[il] = q
        cur[il] = current
        base[il] = fuel_j if ok else INF
        off = c - (i0_32 + np.int32(il))
        d[il] = off
        d_min = min(d_min, off)
        d_max = max(d_max, off)
    return d_min, d_max


@njit(cache=True, error_model="numpy", inline="always")
def _block_costs(i0, m, d_min, d_max, slope_pad, offset_pad, xq, base, d, cost):
    """cost = base + V(xq) on the block: three shifted contiguous loads and a select when the
    landing cells' offsets span at most three, else gathered loads (the same values)."""
    if d_max - d_min <= 2:
        first = i0 + d_min + PAD       # >= 0: every landing cell is >= 0, d_i - d_min <= 2
        s0 = slope_pad[first:]
        o0 = offset_pad[first:]
        s1 = slope_pad[first + 1:]
        o1 = offset_pad[first + 1:]
        s2 = slope_pad[first + 2:]
        o2 = offset_pad[first + 2:]
        for il in range(np.uint64(0), np.uint64(m)):
            # All three loads, then selects: conditional loads would not vectorise.
            k = d[il] - d_min
            a0 = s0[il]
            a1 = s1[il]
            a2 = s2[il]
            b0 = o0[il]
            b1 = o1[il]
            b2 = o2[il]
            s = a2 if k >= 2 else (a1 if k >= 1 else a0)
            o = b2 if k >= 2 else (b1 if k >= 1 else b0)
            cost[il] = base[il] + (s * xq[il] + o)
    else:
        for il in range(m):
            q = i0 + il + d[il] + PAD
            cost[il] = base[il] + (slope_pad[q] * xq[il] + offset_pad[q])


@njit(cache=True, error_model="numpy", inline="always")
def _block_fused(i0, m, grid0, dx, inv_dx, ncell, ocv, r_arr, half_inv_r, p, fuel_j, dt_c,
                 bounds, lo_x, hi_x, slope_pad, offset_pad, cost):
    """cost = fuel + V(next SOC) of one control from states i0 .. i0 + m - 1 in one pass.

    The landing cell of state i is taken to be i + d0 - 1, i + d0 or
    i + d0 + 1, with d0 that of the block's first state: three shifted
    contiguous loads and a select, so the loop vectorises. Returns False if a
    landing cell falls outside that window (the caller then takes the
    two-pass path, :func:`_block_control` and :func:`_block_costs`); the
    costs are then not used. The arithmetic is :func:`_block_control`'s.
    """
    i_max = bounds[BOUND_I_DISCHARGE_MAX]
    i_chg = bounds[BOUND_I_CHARGE_MAX]
    v_min = bounds[BOUND_V_MIN]
    v_max = bounds[BOUND_V_MAX]
    # xn >= both lower limits is xn >= the larger (and so for the upper ones): exact
    x_lo = max(bounds[BOUND_SOC_MIN] - 1e-12, lo_x - BOUNDARY_TOL)
    x_hi = min(bounds[BOUND_SOC_MAX] + 1e-12, hi_x + BOUNDARY_TOL)
    f_top = ncell + 1.0
    top = np.int32(ncell - 1)
    zero = np.int32(0)
    e_b = ocv[i0:i0 + m]
    r_b = r_arr[i0:i0 + m]
    h_b = half_inv_r[i0:i0 + m]
    f0 = np.float64(i0)
    # The first state's landing cell (the loop's arithmetic, once).
    e = e_b[0]
    r = r_b[0]
    disc = e * e - 4.0 * r * p
    current = (e - np.sqrt(max(disc, 0.0))) * h_b[0]
    q = min(max((grid0 + f0 * dx) - current * dt_c, lo_x), hi_x)
    c = np.int32(min(max((q - grid0) * inv_dx, -1.0), f_top))
    c0 = min(max(c, zero), top)
    # Window start: cell i + c0 - i0 - 1 for state i, at index il of the views.
    first = c0 - 1 + PAD
    s0 = slope_pad[first:]
    o0 = offset_pad[first:]
    s1 = slope_pad[first + 1:]
    o1 = offset_pad[first + 1:]
    s2 = slope_pad[first + 2:]
    o2 = offset_pad[first + 2:]
    base_cell = c0 - np.int32(1)
    miss = np.int32(0)
    for il in range(np.uint64(0), np.uint64(m)):
        e = e_b[il]
        r = r_b[il]
        disc = e * e - 4.0 * r * p
        current = (e - np.sqrt(max(disc, 0.0))) * h_b[il]
        voltage = e - r * current
        xn = (grid0 + (f0 + np.float64(il)) * dx) - current * dt_c
        ok = ((disc >= 0.0) & (current <= i_max) & (-current <= i_chg) & (voltage >= v_min)
              & (voltage <= v_max) & (xn >= x_lo) & (xn <= x_hi))
        q = min(max(xn, lo_x), hi_x)
        c = np.int32(min(max((q - grid0) * inv_dx, -1.0), f_top))
        c = min(max(c, zero), top)
        k = c - (base_cell + np.int32(il))
        miss |= (k < 0) | (k > 2)
        a0 = s0[il]
        a1 = s1[il]
        a2 = s2[il]
        b0 = o0[il]
        b1 = o1[il]
        b2 = o2[il]
        sl = a2 if k >= 2 else (a1 if k >= 1 else a0)
        of = b2 if k >= 2 else (b1 if k >= 1 else b0)
        cost[il] = (fuel_j if ok else INF) + (sl * q + of)
    return miss == 0


@njit(cache=True, error_model="numpy", inline="always")
def _block_least(j, m, mask, cost, best_key, best_cost):
    """Fold control j's costs into the block's least keys (:func:`~ems.dp.kernels.control_bits`'
    order-preserving integer keys; ties go to the lower control, as in the reference)."""
    keys = cost.view(np.int64)
    for il in range(np.uint64(0), np.uint64(m)):
        b = keys[il]
        key = ((b ^ ((b >> 63) & _MAX_KEY)) & ~mask) | np.int64(j)
        if key < best_key[il]:
            best_key[il] = key
            best_cost[il] = cost[il]


@njit(cache=True, error_model="numpy", inline="always")
def _block_ageing(m, i0, grid0, dx, dt, dt_c, cur, cost, kg_per_life, temp_k, capacity_ah,
                  severity):
    """Add the battery ageing of each feasible pair of the block (after fuel + V)."""
    for il in range(m):
        if cost[il] < INF:
            x = grid0 + (i0 + il) * dx
            cost[il] = cost[il] + pair_ageing_kg(cur[il], x, x - cur[il] * dt_c, dt,
                                                 kg_per_life, temp_k, capacity_ah, severity)


@njit(cache=True, error_model="numpy", parallel=True, inline="always")
def two_layer_stage(slope_a, offset_a, slope_b, offset_b, j_split, grid0, dx, ocv, resist,
                    power, fuel, apu_bad, dt, bounds, lo_x, hi_x,
                    band_lo, band_hi, a_out, pa_out, b_out, pb_out, age_kg_per_life, temp_k,
                    capacity_ah, severity, scratch, keys, cells):
    """One stage: controls ``j >= j_split`` against cost-to-go A, those below against B.

    ``slope_*``/``offset_*``: the pieces of V_{k+1} of each group
    (:func:`_pieces_padded`); ``a_out``/``pa_out``: least cost and control
    of group A per state (control 0 where none is feasible), ``b_out``/``pb_out``
    group B's (``j_split`` = 0: one layer, B unused; otherwise the engine-off
    controls 0 .. ``j_split`` - 1 are group B). ``resist`` (4, Nx): discharge and charge
    resistance [ohm] per grid state and 0.5 / each (:func:`resistances`; one
    argument, not four: a call of more than 30 arguments is compiled as a
    call with ``*args``, which numba cannot inline). States outside the band get inf without
    evaluation. ``scratch`` (CHUNKS, 6, BLOCK) floats, ``keys`` (CHUNKS, 2,
    BLOCK) int64 and ``cells`` (CHUNKS, BLOCK) int32 are the chunks' own rows
    (allocated by the caller: an np.empty in a parallel loop's body is hoisted
    out of it).
    """
    nx = ocv.size
    nu = power.size
    ncell = nx - 1
    inv_dx = 1.0 / dx
    dt_c = dt / bounds[BOUND_CAPACITY_C]
    mask = (np.int64(1) << control_bits(nu)) - 1
    i_lo, i_hi = _band(nx, grid0, dx, band_lo, band_hi)
    for i in range(i_lo):
        a_out[i] = INF
        pa_out[i] = 0
        b_out[i] = INF
        pb_out[i] = 0
    for i in range(max(i_hi + 1, i_lo), nx):
        a_out[i] = INF
        pa_out[i] = 0
        b_out[i] = INF
        pb_out[i] = 0
    count = i_hi + 1 - i_lo
    n_chunks = min(CHUNKS, max(count, 1))
    ageing = age_kg_per_life > 0.0
    for chunk in prange(n_chunks):
        xq = scratch[chunk, 0]
        base = scratch[chunk, 1]
        cost = scratch[chunk, 2]
        cur = scratch[chunk, 3]
        best_cost_b = scratch[chunk, 4]
        best_cost = scratch[chunk, 5]
        d = cells[chunk]
        best_key = keys[chunk, 0]
        best_key_b = keys[chunk, 1]
        ja = 0
        jb = nu - 1
        start = i_lo + count * chunk // n_chunks
        stop = i_lo + count * (chunk + 1) // n_chunks
        # Blocks of the chunk (a while loop: numba cannot inline a stepped range here).
        i0 = start
        while i0 < stop:
            m = min(BLOCK, stop - i0)
            # The controls feasible at some state of the block (a superset is enough:
            # every pair evaluated is tested exactly).
            j_first = nu
            j_last = -1
            for il in range(m):
                best_key[il] = _MAX_KEY
                best_cost[il] = INF
                best_key_b[il] = _MAX_KEY
                best_cost_b[il] = INF
                i = i0 + il
                ja, jb = _control_range(ja, jb, grid0 + i * dx, ocv[i], resist[0, i],
                                        resist[1, i], power, dt_c, bounds, lo_x, hi_x)
                if ja <= jb:
                    j_first = min(j_first, ja)
                    j_last = max(j_last, jb)
            for j in range(j_first, j_last + 1):
                p = power[j]
                charging = p < 0.0
                r_arr = resist[1] if charging else resist[0]
                h_arr = resist[3] if charging else resist[2]
                fuel_j = INF if apu_bad[j] else fuel[j]
                group_a = j >= j_split
                sl = slope_a if group_a else slope_b
                of = offset_a if group_a else offset_b
                done = False
                if not ageing:
                    done = _block_fused(i0, m, grid0, dx, inv_dx, ncell, ocv, r_arr, h_arr, p,
                                        fuel_j, dt_c, bounds, lo_x, hi_x, sl, of, cost)
                if not done:
                    d_min, d_max = _block_control(i0, m, grid0, dx, inv_dx, ncell, ocv, r_arr,
                                                  h_arr, p, fuel_j, dt_c, bounds, lo_x, hi_x,
                                                  xq, base, d, cur)
                    _block_costs(i0, m, d_min, d_max, sl, of, xq, base, d, cost)
                    if ageing:
                        _block_ageing(m, i0, grid0, dx, dt, dt_c, cur, cost, age_kg_per_life,
                                      temp_k, capacity_ah, severity)
                if group_a:
                    _block_least(j, m, mask, cost, best_key, best_cost)
                else:
                    _block_least(j, m, mask, cost, best_key_b, best_cost_b)
            for il in range(m):
                v = best_cost[il]
                a_out[i0 + il] = v
                pa_out[i0 + il] = (best_key[il] & mask) if v < INF else 0
                vb = best_cost_b[il]
                b_out[i0 + il] = vb
                pb_out[i0 + il] = (best_key_b[il] & mask) if vb < INF else 0
            i0 += BLOCK


@njit(cache=True, error_model="numpy")
def resistances(r_dis, r_chg):
    """(4, Nx): discharge and charge resistance [ohm] and 0.5 / each, the factor
    :func:`~ems.components.battery.terminal_current` multiplies by (the same
    division, done once per state instead of once per pair)."""
    out = np.empty((4, r_dis.size))
    for i in range(r_dis.size):
        out[0, i] = r_dis[i]
        out[1, i] = r_chg[i]
        out[2, i] = 0.5 / r_dis[i]
        out[3, i] = 0.5 / r_chg[i]
    return out


@njit(cache=True, error_model="numpy", parallel=True)
def wide_stages(power, fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis, r_chg, v_next, k_stop,
                k_start, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped, policy, keep_all,
                v_all, lo_v, hi_v, age_kg_per_life, temp_k, capacity_ah, severity):
    """Stages ``k_start - 1`` down to ``k_stop`` of the one-layer recursion.

    ``v_next`` holds V at ``k_start`` on entry and V at ``k_stop`` on return;
    ``lo_v``/``hi_v`` receive the boundary lines' costs
    (:func:`~ems.dp.kernels.line_costs`). The stage is inlined (numba IR), so
    its parallel loop is this function's own (numba's cache mislinks a
    parallel kernel called from compiled code, numba issue #8578).
    """
    nx = v_next.size
    resist = resistances(r_dis, r_chg)
    slope = np.empty(nx - 1 + PAD + PAD_TOP)
    offset = np.empty(nx - 1 + PAD + PAD_TOP)
    v_out = np.empty(nx)
    unused = np.empty(nx)
    pol = np.empty(nx, dtype=np.int64)
    unused_policy = np.empty(nx, dtype=np.int64)
    scratch = np.empty((CHUNKS, 6, BLOCK))
    keys = np.empty((CHUNKS, 2, BLOCK), dtype=np.int64)
    cells = np.empty((CHUNKS, BLOCK), dtype=np.int32)
    for k in range(k_start - 1, k_stop - 1, -1):
        _pieces_padded(v_next, lo_x[k + 1], lo_v[k + 1], hi_x[k + 1], hi_v[k + 1], grid0, dx,
                       slope, offset)
        two_layer_stage(slope, offset, slope, offset, 0, grid0, dx, ocv, resist,
                        power[k], fuel[k], apu_bad[k], dt[k], bounds,
                        lo_x[k + 1], hi_x[k + 1], lo_x[k], hi_x[k], v_out, pol, unused,
                        unused_policy, age_kg_per_life, temp_k, capacity_ah, severity, scratch,
                        keys, cells)
        for i in range(nx):
            policy[k, i] = pol[i]
            v_next[i] = v_out[i]
        line_costs(k, v_next, lo_step, hi_step, lo_clamped, hi_clamped, lo_v, hi_v)
        if keep_all:
            for i in range(nx):
                v_all[k, i] = v_next[i]


@njit(cache=True, error_model="numpy", parallel=True)
def two_layer_stages(power, fuel, apu_bad, dt, bounds, grid0, dx, ocv, r_dis, r_chg, v_off, v_on,
                     k_stop, k_start, n, lo_x, lo_step, hi_x, hi_step, lo_clamped, hi_clamped,
                     lo_on, hi_off, start_cost, stop_cost, policy_off, policy_on,
                     age_kg_per_life, temp_k, capacity_ah, severity, off_controls):
    """Stages ``k_start - 1`` down to ``k_stop`` of the engine on/off recursion.

    From either layer controls 0 .. ``off_controls`` - 1 (engine off) lead to
    the off layer and any other to the on layer: V_off = min(B, A + start),
    V_on = min(B + stop, A), B the least cost of the off controls against
    V_off(k+1), A the least of the others
    against V_on(k+1) (:func:`ems.dp.solver.backward`'s two-layer recursion;
    equal to it to the last bit). The lower boundary line runs the engine (on
    layer, ``lo_on``), the upper one leaves it off (``hi_off``).
    """
    nx = v_off.size
    resist = resistances(r_dis, r_chg)
    slope_a = np.empty(nx - 1 + PAD + PAD_TOP)
    offset_a = np.empty(nx - 1 + PAD + PAD_TOP)
    slope_b = np.empty(nx - 1 + PAD + PAD_TOP)
    offset_b = np.empty(nx - 1 + PAD + PAD_TOP)
    a = np.empty(nx)
    b = np.empty(nx)
    pa = np.empty(nx, dtype=np.int64)
    pb = np.empty(nx, dtype=np.int64)
    scratch = np.empty((CHUNKS, 6, BLOCK))
    keys = np.empty((CHUNKS, 2, BLOCK), dtype=np.int64)
    cells = np.empty((CHUNKS, BLOCK), dtype=np.int32)
    for k in range(k_start - 1, k_stop - 1, -1):
        lo_off_next = lo_on[k + 1] + (start_cost if k + 1 < n else 0.0)
        hi_on_next = hi_off[k + 1] + (stop_cost if k + 1 < n else 0.0)
        _pieces_padded(v_on, lo_x[k + 1], lo_on[k + 1], hi_x[k + 1], hi_on_next, grid0, dx,
                       slope_a, offset_a)
        _pieces_padded(v_off, lo_x[k + 1], lo_off_next, hi_x[k + 1], hi_off[k + 1], grid0, dx,
                       slope_b, offset_b)
        two_layer_stage(slope_a, offset_a, slope_b, offset_b, off_controls, grid0, dx, ocv,
                        resist, power[k], fuel[k], apu_bad[k], dt[k], bounds,
                        lo_x[k + 1], hi_x[k + 1], lo_x[k], hi_x[k], a, pa, b, pb,
                        age_kg_per_life, temp_k, capacity_ah, severity, scratch, keys, cells)
        combine_layers(a, b, pa, pb, start_cost, stop_cost, v_off, v_on, policy_off[k],
                       policy_on[k])
        lo_on[k] = v_on[0] if lo_clamped[k] else lo_step[k] + lo_on[k + 1]
        hi_off[k] = v_off[nx - 1] if hi_clamped[k] else hi_step[k] + hi_off[k + 1]


@njit(cache=True, error_model="numpy")
def line_ageing(power, dt, bounds, soc_grid_b, ocv_b, rdis_b, rchg_b, lo_x, hi_x, lo_clamped,
                hi_clamped, lo_step, hi_step, age_kg_per_life, temp_k, capacity_ah, severity):
    """Add the battery ageing of each boundary line's step to the line's step cost.

    A line that is not clamped to the window edge moves with its extreme
    control (:func:`~ems.dp.kernels.extreme_control`); its step then costs
    the fuel plus the ageing at that pair, as any pair of the grid.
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
            current = (x - xn) * bounds[BOUND_CAPACITY_C] / dt[k]
            extra = pair_ageing_kg(current, x, xn, dt[k], age_kg_per_life, temp_k, capacity_ah,
                                   severity)
            if side == 0:
                lo_step[k] += extra
            else:
                hi_step[k] += extra


def boundary(problem, window):
    """Boundary lines of ``problem`` toward the final window (Sundström et al. 2010), with the
    battery ageing of the lines' steps when the objective prices it: a dict of ``lo_x``,
    ``hi_x`` [-], ``lo_step``, ``hi_step`` [kg], ``lo_clamped``, ``hi_clamped`` (N + 1,) and
    ``lo_v``, ``hi_v`` (N + 1,) [kg], zero at the end (no terminal cost)."""
    n, nx, nu = problem.shape
    b = problem.plant.vehicle.battery
    _, bgrid, bocv, brd, brc = b.packed()
    lines = {name: np.empty(n + 1) for name in ("lo_x", "hi_x", "lo_step", "hi_step")}
    lines["lo_clamped"] = np.zeros(n + 1, dtype=np.bool_)
    lines["hi_clamped"] = np.zeros(n + 1, dtype=np.bool_)
    crossed = boundary_lines(window[0], window[1], problem.battery_power_w, problem.cost_kg,
                             problem.dt_s, problem.bounds, bgrid, bocv, brd, brc, lines["lo_x"],
                             lines["hi_x"], lines["lo_step"], lines["hi_step"],
                             lines["lo_clamped"], lines["hi_clamped"])
    if crossed >= 0:
        t = problem.plant.demand.time_s[crossed]
        raise EmsInputError(
            f"no trajectory meets the final SOC window [{window[0]:.4f}, {window[1]:.4f}]: "
            f"from step {crossed + 1} (t = {t:g} s) the lowest SOC from which the most "
            f"charging control still reaches it ({lines['lo_x'][crossed]:.4f}) is above the "
            f"highest from which the least charging one does ({lines['hi_x'][crossed]:.4f})",
            parameter="final_soc")
    age = problem_ageing(problem)
    if age[0] > 0.0:
        line_ageing(problem.battery_power_w, problem.dt_s, problem.bounds, bgrid, bocv, brd, brc,
                    lines["lo_x"], lines["hi_x"], lines["lo_clamped"], lines["hi_clamped"],
                    lines["lo_step"], lines["hi_step"], *age)
    lines["lo_v"] = np.zeros(n + 1)
    lines["hi_v"] = np.zeros(n + 1)
    return lines


def problem_ageing(problem):
    """The kernels' ageing arguments of ``problem`` (kg per life, temperature [K], capacity
    [A h], packed severity model); a zero factor without an active ageing objective."""
    a = problem.ageing
    b = problem.plant.vehicle.battery
    if a is None or not a.active:
        return (0.0, float(b.ambient_temp_k), float(b.capacity_ah), _NO_SEVERITY)
    return (a.battery_kg_per_life, a.temp_k, a.capacity_ah, a.severity)


_NO_SEVERITY = severity_packed(SeverityParams())


def backward(problem, window, *, implementation="numba", keep_cost_to_go=False,
             start_cost_kg=None, stop_cost_kg=None):
    """Backward induction of a SOC-only DP problem with this module's kernels.

    Returns ``(V_0, policy, lines, cost_to_go)`` as :func:`ems.dp.solver.backward`
    (one layer), or with ``start_cost_kg`` / ``stop_cost_kg`` the engine
    on/off state as a second state: ``(V_0 off layer, (policy_off,
    policy_on), lines, V_0 on layer)``.

    Parameters
    ----------
    problem : DPProblem
        Control 0 is the engine off (with the on/off state).
    window : (float, float)
        Final SOC window [-].
    implementation : {"numba", "numpy"}
        The compiled kernel or the vectorised NumPy reference of the same
        recursion (:func:`ems.dp.kernels.backward_stage_numpy`,
        :func:`backward_two_layer_numpy`; fuel objective only).
    keep_cost_to_go : bool
        Keep V_k of every step (one layer only), for a re-minimising forward pass.
    """
    if implementation not in ("numba", "numpy"):
        raise EmsInputError(f"implementation must be 'numba' or 'numpy', got {implementation!r}",
                            parameter="implementation")
    age = problem_ageing(problem)
    if age[0] > 0.0 and implementation != "numba":
        raise EmsInputError("the ageing objective is solved by the numba kernel only",
                            parameter="implementation")
    n, nx, nu = problem.shape
    grid = problem.soc_grid
    grid0, dx = float(grid[0]), float(grid[1] - grid[0])
    lines = boundary(problem, window)
    v_final = np.where((grid >= window[0] - 1e-12) & (grid <= window[1] + 1e-12), 0.0, np.inf)
    cost = problem.cost_kg
    args = (problem.battery_power_w, cost, problem.apu_infeasible, problem.dt_s,
            problem.bounds, grid0, dx, problem.ocv_v, problem.r_discharge_ohm,
            problem.r_charge_ohm)
    line_args = (lines["lo_x"], lines["lo_step"], lines["hi_x"], lines["hi_step"],
                 lines["lo_clamped"], lines["hi_clamped"])
    if start_cost_kg is not None or stop_cost_kg is not None:
        if keep_cost_to_go:
            raise EmsInputError("the on/off state keeps no cost-to-go (its forward pass "
                                "follows the policy)", parameter="keep_cost_to_go")
        start, stop = float(start_cost_kg or 0.0), float(stop_cost_kg or 0.0)
        if implementation == "numpy":
            v_off, v_on, p_off, p_on = backward_two_layer_numpy(problem, v_final, lines, start,
                                                                stop)
            return v_off, (p_off, p_on), lines, v_on
        v_off, v_on = v_final.copy(), v_final.copy()
        lo_on, hi_off = np.empty(n + 1), np.empty(n + 1)
        lo_on[n], hi_off[n] = lines["lo_v"][n], lines["hi_v"][n]
        p_off = np.empty((n, nx), dtype=np.int64)
        p_on = np.empty((n, nx), dtype=np.int64)
        _in_blocks(n, lambda k_stop, k_start: two_layer_stages(
            *args, v_off, v_on, k_stop, k_start, n, *line_args, lo_on, hi_off, start, stop,
            p_off, p_on, *age, problem.off_controls), grid, lines, nu)
        # The layers' line costs: the lower line runs the engine, the upper leaves it off.
        lines["lo_v"], lines["hi_v"] = lo_on, hi_off
        return v_off, (p_off, p_on), lines, v_on
    policy = np.empty((n, nx), dtype=np.int64)
    v_all = np.empty((n + 1, nx) if keep_cost_to_go else (1, 1))
    v = v_final.copy()
    if keep_cost_to_go:
        v_all[n] = v
    if implementation == "numpy":
        for k in range(n - 1, -1, -1):
            v, policy[k] = backward_stage_numpy(
                v, lines["lo_x"][k + 1], lines["lo_v"][k + 1], lines["hi_x"][k + 1],
                lines["hi_v"][k + 1], grid0, dx, problem.ocv_v, problem.r_discharge_ohm,
                problem.r_charge_ohm, problem.battery_power_w[k], problem.fuel_kg[k],
                problem.apu_infeasible[k], problem.dt_s[k], problem.bounds)
            line_costs(k, v, lines["lo_step"], lines["hi_step"], lines["lo_clamped"],
                       lines["hi_clamped"], lines["lo_v"], lines["hi_v"])
            if keep_cost_to_go:
                v_all[k] = v
    else:
        _in_blocks(n, lambda k_stop, k_start: wide_stages(
            *args, v, k_stop, k_start, *line_args, policy, keep_cost_to_go, v_all,
            lines["lo_v"], lines["hi_v"], *age), grid, lines, nu)
    return v, policy, lines, (v_all if keep_cost_to_go else None)


def _in_blocks(n, block, grid, lines, nu):
    """Run ``block(k_stop, k_start)`` over the stages, in blocks whose thread count
    :class:`ems.workers.ThreadChooser` picks when the solve runs in ``numba_threads``."""
    chooser = thread_chooser()
    if chooser is None:
        block(0, n)
        return
    inside = (np.searchsorted(grid, lines["hi_x"][:-1], side="right")
              - np.searchsorted(grid, lines["lo_x"][:-1], side="left"))
    chooser.run(n, block, np.maximum(inside, 0) * float(nu) + grid.size)


# ------------------------------------------------------------- reference
def two_layer_stage_numpy(v_off, v_on, lo_x, lo_on, lo_off, hi_x, hi_on, hi_off, grid0, dx, ocv,
                          r_dis, r_chg, power, fuel, apu_bad, dt, bounds, off_controls=1):
    """One stage of the on/off recursion, vectorised over states x controls (no band, no
    structure): returns (a, pa, b, pb) as :func:`two_layer_stage` with ``j_split`` =
    ``off_controls``."""
    nx = ocv.size
    nu = power.size
    cells = []
    for v, lv, hv in ((v_on, lo_on, hi_on), (v_off, lo_off, hi_off)):
        slope = np.empty(nx - 1)
        offset = np.empty(nx - 1)
        cost_to_go_cells(v, lo_x, lv, hi_x, hv, grid0, dx, slope, offset)
        cells.append((slope, offset))
    x = grid0 + np.arange(nx) * dx
    p = power[None, :]
    r = np.where(p >= 0.0, r_dis[:, None], r_chg[:, None])
    e = ocv[:, None]
    disc = e * e - 4.0 * r * p
    with np.errstate(invalid="ignore", divide="ignore"):
        current = (e - np.sqrt(np.maximum(disc, 0.0))) * (0.5 / r)
        voltage = e - r * current
        xn = x[:, None] - current * (dt / bounds[BOUND_CAPACITY_C])
    ok = ((disc >= 0.0) & (current <= bounds[BOUND_I_DISCHARGE_MAX])
          & (-current <= bounds[BOUND_I_CHARGE_MAX])
          & (voltage >= bounds[BOUND_V_MIN]) & (voltage <= bounds[BOUND_V_MAX])
          & (xn >= bounds[BOUND_SOC_MIN] - 1e-12) & (xn <= bounds[BOUND_SOC_MAX] + 1e-12)
          & ~apu_bad[None, :])
    inside = ok & (xn >= lo_x - BOUNDARY_TOL) & (xn <= hi_x + BOUNDARY_TOL)
    xq = np.clip(xn, lo_x, hi_x)
    c = np.clip(((xq - grid0) * (1.0 / dx)).astype(np.int64), 0, nx - 2)
    (s_on, o_on), (s_off, o_off) = cells
    on = np.arange(nu)[None, :] >= off_controls
    ctg = np.where(inside, np.where(on, s_on[c], s_off[c]) * xq + np.where(on, o_on[c], o_off[c]),
                   np.inf)
    cost = np.where(ok, fuel[None, :] + ctg, np.inf)
    bits = int(control_bits(nu))
    mask = (1 << bits) - 1
    bb = cost.view(np.int64)
    keys = ((bb ^ ((bb >> 63) & int(_MAX_KEY))) & ~mask) | np.arange(nu, dtype=np.int64)[None, :]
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
    policy_on); ``lines`` as :func:`boundary` returns them."""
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


__all__ = ["BLOCK", "backward", "backward_two_layer_numpy", "boundary", "problem_ageing", "combine_layers", "resistances", "line_ageing",
           "two_layer_stage", "two_layer_stage_numpy", "two_layer_stages", "wide_stages"]
