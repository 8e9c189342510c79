"""Batched summary runs: many supervisor settings on one plant in one compiled call.

A sweep needs the headline KPIs of each run (``run(..., summary=True)``),
not its time series. :func:`run_summaries` runs a batch of settings of one
compiled supervisor on one plant (vehicle x cycle) in a single compiled
loop (:func:`summary_runs`): each run calls the same decision and the same
:func:`ems.powertrains.plant.plant_step_values` (the core of the one-by-one
loop's ``plant_step``), but records no signals or states; it keeps only
what the summary reads, the fuel per step and the APU on-time per step,
and sums them the way NumPy
does (:func:`numpy_sum`, NumPy's pairwise summation), so that each run's
KPIs equal the one-by-one path's bit for bit
(``tests/unit/test_batch.py``).

Python touches the batch: it builds each supervisor and its arrays
(``reset``, the strategy's own code) and each row; the step loop of every
run is compiled. A supervisor without a compiled form, or with KPIs of its
own (``run_kpis``, the MPC), runs one by one through :func:`ems.simulate.run`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit

from ems.layout import N_CONTROL, N_WORK_COLUMNS, N_WORK_ROWS
from ems.powertrains.plant import S_APU_ON, S_FUEL, S_UBATT, SOC, plant_step_values
from ems.strategies.dispatch import decide, literal_code
from ems.views import borrowed

#: Columns of the float totals of :func:`summary_runs`: fuel [kg], APU on-time [s], final SOC.
TOTAL_FUEL_KG, TOTAL_APU_ON_S, TOTAL_FINAL_SOC = range(3)
N_TOTALS = 3
#: Columns of its integer counts: APU starts, infeasible steps, first of them (-1: none),
#: the plant code there (0 when the demand alone was infeasible there).
COUNT_STARTS, COUNT_BAD, COUNT_FIRST_BAD, COUNT_FIRST_CODE = range(4)
N_COUNTS = 4

#: NumPy's pairwise-summation block (``PW_BLOCKSIZE`` in its source).
_PAIRWISE_BLOCK = 128


@njit(cache=True, error_model="numpy", inline="always")
def _pairwise_block(a, lo, n):
    # NumPy's pairwise_sum for n <= its block (numpy/_core/src/umath/loops_utils.h.src).
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, error_model="numpy")
def numpy_sum(a, n):
    """``np.sum(a[:n])`` of a contiguous float array, bit for bit (NumPy's pairwise sum).

    The summary KPIs are NumPy sums over a run's steps; a compiled run that
    sums the same products in the same order reports the same bits. NumPy
    splits a range longer than its block in two (the first part a multiple
    of 8 long) and adds the two sums; the split runs here on an explicit
    stack (numba cannot load a recursive function from its cache).
    """
    if n <= _PAIRWISE_BLOCK:
        return 0.0 + _pairwise_block(a, 0, n)
    # Frames: start, length, stage (0: split, 1: left sum pending, 2: right sum pending).
    starts = np.empty(64, dtype=np.int64)
    lengths = np.empty(64, dtype=np.int64)
    stages = np.empty(64, dtype=np.int64)
    lefts = np.empty(64)
    depth = 0
    starts[0], lengths[0], stages[0] = 0, n, 0
    value = 0.0
    returned = False
    while True:
        lo, m = starts[depth], lengths[depth]
        half = m // 2
        half -= half % 8
        if returned:
            returned = False
            if stages[depth] == 1:
                lefts[depth] = value
                stages[depth] = 2
                depth += 1
                starts[depth], lengths[depth], stages[depth] = lo + half, m - half, 0
                continue
            value = lefts[depth] + value
        elif m <= _PAIRWISE_BLOCK:
            value = _pairwise_block(a, lo, m)
        else:
            stages[depth] = 1
            depth += 1
            starts[depth], lengths[depth], stages[depth] = lo, half, 0
            continue
        if depth == 0:
            return 0.0 + value
        depth -= 1
        returned = True


@njit(cache=True, error_model="numpy")
def summary_runs(code, params, n_params, memory, n_memory, x0, p_bus, dt, t_end,
                 demand_infeasible, pack, offs, shp, dc, totals, counts, x, xn, u, work, fuel,
                 on_dt):
    """Run every row of ``params`` with the compiled decision ``code`` on one plant.

    Parameters
    ----------
    code : int (literal)
        The supervisors' ``compiled_code`` (one decision for the batch).
    params, memory : ndarray (R, P), (R, M)
        Each run's parameters and initial memory in its first ``n_params[r]``,
        ``n_memory[r]`` places (the rest is padding).
    n_params, n_memory : ndarray of int (R,)
    x0 : ndarray (R, 4)
        Each run's initial state.
    p_bus, dt, t_end : ndarray (n,)
        DC-bus demand [W], step length [s], time at the end of each step [s].
    demand_infeasible : ndarray of bool (n,)
        Steps the vehicle cannot follow whatever the APU does (the demand's).
    pack, offs, shp, dc : ndarray
        The plant arrays (:mod:`ems.layout`).
    totals : ndarray (R, N_TOTALS)
        Receives fuel [kg] (NumPy's sum of fuel rate x step), APU on-time [s]
        (its sum of the steps with the APU on) and the final SOC.
    counts : ndarray of int (R, N_COUNTS)
        Receives APU starts, infeasible steps, the first of them and its code.
    x, xn, u, work, fuel, on_dt : ndarray
        Scratch: state and next state (4,), control (N_CONTROL,), the plant
        step's work (2, 8), per-step fuel and on-times (n,). Given by the
        caller, which keeps them alive: the loop borrows them (:mod:`ems.views`).

    ``code`` is compiled as a literal, one specialisation per decision
    (:func:`ems.strategies.dispatch.decide`; pass
    :func:`~ems.strategies.dispatch.literal_code`).
    """
    numba.literally(code)
    n = p_bus.size
    # Views without reference counts for the plant step (ems.views): the arguments hold
    # the data for the whole call.
    xb, xnb, ub, workb = borrowed(x), borrowed(xn), borrowed(u), borrowed(work)
    packb, offsb, shpb, dcb = borrowed(pack), borrowed(offs), borrowed(shp), borrowed(dc)
    for r in range(params.shape[0]):
        p = params[r, :n_params[r]]
        m = memory[r, :n_memory[r]].copy()
        x[:] = x0[r]
        u[:] = 0.0
        u_batt = 0.0
        n_on = 0
        starts = 0
        was_on = False
        bad = 0
        first_bad = -1
        first_code = 0
        for k in range(n):
            decide(code, t_end[k], x, p_bus[k], dt[k], u_batt, pack, offs, shp, dc, p, m, u)
            # The step without its signal row: only three signals are read.
            step_code, sig = plant_step_values(xb, ub, p_bus[k], dt[k], packb, offsb, shpb, dcb,
                                               xnb, workb)
            u_batt = sig[S_UBATT]
            fuel[k] = sig[S_FUEL] * dt[k]
            on = sig[S_APU_ON] > 0.5
            if on:
                on_dt[n_on] = dt[k]
                n_on += 1
                if not was_on:
                    starts += 1
            was_on = on
            if step_code != 0 or demand_infeasible[k]:
                if bad == 0:
                    first_bad = k
                    first_code = step_code
                bad += 1
            for i in range(x.size):
                x[i] = xn[i]
        totals[r, TOTAL_FUEL_KG] = numpy_sum(fuel, n)
        totals[r, TOTAL_APU_ON_S] = numpy_sum(on_dt, n_on)
        totals[r, TOTAL_FINAL_SOC] = x[SOC]
        counts[r, COUNT_STARTS] = starts
        counts[r, COUNT_BAD] = bad
        counts[r, COUNT_FIRST_BAD] = first_bad
        counts[r, COUNT_FIRST_CODE] = first_code


def run_summaries(plant, supervisors, initial_soc) -> list[dict]:
    """The summary KPIs of each supervisor on ``plant``, as ``run(..., summary=True)`` gives them.

    Parameters
    ----------
    plant : Plant
    supervisors : sequence of Supervisor
        Compiled supervisors of one decision, without figures of their own
        (``run_kpis``); each is reset here. Others (or a mix of decisions)
        run one by one.
    initial_soc : float or sequence of float
        Initial SOC [-], one for all or one per supervisor.

    Returns
    -------
    list of dict
        Per supervisor, :data:`ems.kpis.SUMMARY_KEYS` (the same values, bit
        for bit, as :func:`ems.simulate.run` with ``summary=True``).
    """
    from ems.kpis import summary_kpis
    from ems.simulate import run
    from ems.strategies.dispatch import check_compiled

    supervisors = list(supervisors)
    socs = np.broadcast_to(np.asarray(initial_soc, dtype=float), (len(supervisors),))
    if not supervisors:
        return []
    # One decision for the batch, and no figures of the supervisors' own (by class: the
    # arrays are checked after reset, as run() checks them).
    kinds = {type(s) for s in supervisors}
    codes = {getattr(s, "compiled_code", None) for s in supervisors}
    if len(codes) != 1 or None in codes or \
            any(callable(getattr(k, "run_kpis", None)) for k in kinds):
        return [run(plant, s, float(soc), summary=True) for s, soc in zip(supervisors, socs)]
    x0 = np.empty((len(supervisors), plant.initial_state().size))
    states = {}
    for r, (s, soc) in enumerate(zip(supervisors, socs)):
        soc = float(soc)
        if soc not in states:
            states[soc] = plant.initial_state(soc)
        x0[r] = states[soc]
        s.reset(plant, soc)
        code = check_compiled(s)
    n_params = np.array([s.params.size for s in supervisors], dtype=np.int64)
    n_memory = np.array([s.memory.size for s in supervisors], dtype=np.int64)
    params = np.zeros((len(supervisors), max(1, int(n_params.max()))))
    memory = np.zeros((len(supervisors), max(1, int(n_memory.max()))))
    for r, s in enumerate(supervisors):
        params[r, :s.params.size] = s.params
        memory[r, :s.memory.size] = s.memory
    d = plant.demand
    totals = np.empty((len(supervisors), N_TOTALS))
    counts = np.empty((len(supervisors), N_COUNTS), dtype=np.int64)
    n = d.n_steps
    summary_runs(literal_code(code), params, n_params, memory, n_memory, x0, d.bus_power_w,
                 d.dt_s, d.time_s, np.ascontiguousarray(d.infeasible, dtype=np.bool_),
                 *plant.arrays, totals, counts, np.empty(x0.shape[1]), np.empty(x0.shape[1]),
                 np.zeros(N_CONTROL), np.empty((N_WORK_ROWS, N_WORK_COLUMNS)),
                 np.empty(max(n, 1)), np.empty(max(n, 1)))
    duration_s = float(np.sum(d.dt_s))
    out = []
    for r in range(len(supervisors)):
        c = counts[r]
        out.append(summary_kpis(plant, float(totals[r, TOTAL_FUEL_KG]), float(x0[r, SOC]),
                                float(totals[r, TOTAL_FINAL_SOC]),
                                float(totals[r, TOTAL_APU_ON_S]), int(c[COUNT_STARTS]),
                                int(c[COUNT_BAD]), int(c[COUNT_FIRST_BAD]),
                                int(c[COUNT_FIRST_CODE]), duration_s))
    return out
