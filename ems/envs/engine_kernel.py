"""Compiled stepping of learning episodes of the kinds whose decision is the engine's power.

The parallel (P2) and power-split hybrids have no APU on a bus: their
decision is the engine's (brake) power [W]. This module turns that one
number into each plant's own control and steps the plant's own compiled
step (:func:`ems.powertrains.parallel.parallel_step`,
:func:`ems.powertrains.power_split.power_split_step`); it adds no physics.

* P2: the engine at power P turns at the gearbox input speed of the gear
  (idle speed while the clutch slips at launch), at torque P / speed. The
  gear is chosen inside the environment: the feasible one of least fuel (at
  P = 0, engine off: the one of least battery power, the motor's losses
  being all that differs; ranked once per episode set, :func:`p2_off_ranking`).
  P = 0 is the engine off with the clutch open.
* Power split: P > 0 is the engine on its optimal (e-CVT) line at power P
  (:func:`ems.powertrains.power_split.line_point`: the line's speed, moved
  into the range MG1 allows at the ring speed); P = 0 is the engine off.

Infeasible requests are projected onto the feasible set as the series
environment does (:func:`ems.envs.kernel.project_and_step`): clipped to
[0, P_max]; if the plant still refuses the step, the feasible power nearest
to the request is searched on a grid of candidate powers (nearest first) and
refined by bisection toward the request. For the P2 the grid spans only the
powers some gear's engine can take at that step (:func:`p2_top_power`): at
standstill none (the clutch has no traction to launch with), so the
projection is the engine off at once. When no power is feasible, the
engine off without regeneration (friction brakes alone: what a full battery
needs at a braking step) is tried, else the clipped request is applied and
its code stands.

The batch loops step a request in range themselves (the P2's first-choice
gear, with the plant step inlined: :data:`ems.powertrains.parallel.parallel_step_inlined`)
and hand only a refused one to the projection, which starts again from the
same try: a compiled call passing the plant's thirty or forty arrays costs
about as much as the step.

Episodes of several cycles read the cycles' per-step arrays concatenated
(the demand part of the plant's ``arrays``), row ``start[e] + k[e]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.envs.kernel import fill_observation
from ems.views import borrowed, keep_alive
from ems.components.interpolation import interp1
from ems.layout import ENGINE_IDLE_SPEED, N_BATTERY_OUT
from ems.powertrains import parallel as p2
from ems.powertrains import power_split as ps
from ems.powertrains import plant as series

#: Code of a requested engine power outside [0, P_max] (free in both kinds' code tables).
ENGINE_POWER_RANGE = 10
#: Candidate powers tried when a request is infeasible (then refined by bisection).
N_CANDIDATES = 33
#: Bisection steps between a feasible candidate and the next one toward the request
#: (P_max / 32 / 2**12: below 1 W on these engines).
N_BISECTION = 12

# The observation (ems.envs.kernel.fill_observation) reads the series state's SOC and
# on/off slots; these plants keep the same slots (asserted, so a change is caught here).
assert (p2.SOC, p2.ENGINE_ON) == (series.SOC, series.APU_ON)
assert (ps.SOC, ps.ENGINE_ON) == (series.SOC, series.APU_ON)
assert ENGINE_POWER_RANGE not in p2.CODE_TEXT and ENGINE_POWER_RANGE not in ps.CODE_TEXT
#: Width of the plants' scratch rows (drive, battery).
P2_WORK = max(p2.N_DRIVE_OUT, N_BATTERY_OUT)
PS_WORK = max(ps.N_DRIVE_OUT, N_BATTERY_OUT)


# ------------------------------------------------------------------ P2
@njit(cache=True, error_model="numpy")
def p2_off_ranking(dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel, elw, elt,
                   mw, mt, mtab, mlw, mlt, b0, b1, b2, b3, b4, off_rank):
    """The engine-off gear ranking of every step, once per episode set (state-free).

    The arguments before ``off_rank`` are the plant's (:func:`p2_step_batch`'s;
    ``aux`` and the battery's are not used).

    For mode ``m`` (0: ``MODE_OFF``, 1: ``MODE_NO_REGEN``) and step ``k``,
    ``off_rank[0, m, k]`` lists the gears (0-based) the plant's
    :func:`~ems.powertrains.parallel.drive_point` accepts by rising motor power
    (ties: the lower gear), then the others; ``off_rank[1, m, k, g]`` is the
    drive code of gear ``g``. What :func:`p2_try` ranks at engine power 0.
    """
    order = off_rank[0]
    codes = off_rank[1]
    n_gears = shaft_w.shape[0]
    drv = np.empty(p2.N_DRIVE_OUT)
    key = np.empty(n_gears)
    for m in range(2):
        mode = p2.MODE_OFF if m == 0 else p2.MODE_NO_REGEN
        for k in range(dt_s.size):
            for g in range(n_gears):
                codes[m, k, g] = p2.drive_point(shaft_w[g, k], shaft_dw[g, k], shaft_t[g, k],
                                                speed[k], 0.0, mode, ds, es, ew, et, efuel, elw,
                                                elt, mw, mt, mtab, mlw, mlt, drv)
                key[g] = drv[p2.O_MOTOR_POWER] if codes[m, k, g] == 0 else np.inf
            # A stable sort: ties (and the refused gears, last) keep the lower gear first.
            order[m, k, :] = np.argsort(key, kind="mergesort")


@njit(cache=True, error_model="numpy", inline="always")
def p2_rank(p, k, mode, fuel, batt, gear_code, off_rank, work, plant, ties):
    """Rank the gears for engine power ``p`` [W] in ``mode``: :func:`p2_try`'s state-free part.

    With the engine on, fills ``gear_code`` and ``fuel`` from the engine's side
    of the drive point (:func:`~ems.powertrains.parallel.engine_point`), and,
    if ``ties``, ``batt`` from the whole drive point when two feasible gears
    burn the same fuel (then the battery power decides); returns whether that
    was done. With it off, ``gear_code`` from :func:`p2_off_ranking`'s table.
    """
    (dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
     mlw, mlt, b0, b1, b2, b3, b4) = plant
    n_gears = shaft_w.shape[0]
    tied = False
    if mode != p2.MODE_ON:
        m = 0 if mode == p2.MODE_OFF else 1
        for g in range(n_gears):
            gear_code[g] = off_rank[1, m, k, g]
        return tied
    for g in range(n_gears):
        te = p / max(shaft_w[g, k], es[ENGINE_IDLE_SPEED])
        gear_code[g], _, _, _, _, fuel[g] = p2.engine_point(
            shaft_w[g, k], shaft_dw[g, k], shaft_t[g, k], te, mode, ds, es, ew, et, efuel, elw,
            elt)
        for j in range(g):
            tied = tied or (gear_code[g] == 0 and gear_code[j] == 0 and fuel[g] == fuel[j])
    tied = tied and ties
    if tied:
        drv = work[0]
        for g in range(n_gears):
            te = p / max(shaft_w[g, k], es[ENGINE_IDLE_SPEED])
            gear_code[g] = p2.drive_point(shaft_w[g, k], shaft_dw[g, k], shaft_t[g, k], speed[k],
                                          te, mode, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
                                          mlw, mlt, drv)
            fuel[g] = drv[p2.O_FUEL_W]
            batt[g] = drv[p2.O_MOTOR_POWER]
    return tied


@njit(cache=True, error_model="numpy", inline="always")
def p2_next_gear(mode, tied, i, k, fuel, batt, gear_code, off_rank):
    """The next gear (0-based) :func:`p2_try` steps, and the new position ``i`` in the
    engine-off ranking; -1 when no gear is left that the ranking accepts.

    Engine on: the untried accepted gear of least fuel (ties: battery power,
    then the lower gear); off: entry ``i`` of :func:`p2_off_ranking`'s order.
    """
    if mode == p2.MODE_ON:
        g = -1
        for j in range(gear_code.size):
            if gear_code[j] == 0 and (g < 0 or fuel[j] < fuel[g] or (
                    tied and fuel[j] == fuel[g] and batt[j] < batt[g])):
                g = j
        return g, i
    m = 0 if mode == p2.MODE_OFF else 1
    if i >= gear_code.size:
        return -1, i
    g = off_rank[0, m, k, i]
    return (g if off_rank[1, m, k, g] == 0 else -1), i + 1


@njit(cache=True, error_model="numpy", inline="always")
def p2_set_gear(u, g, p, k, shaft_w, es):
    """Put gear ``g`` (0-based) and the engine torque of power ``p`` [W] in it into ``u``."""
    u[p2.U_GEAR] = g + 1
    u[p2.U_ENGINE_TORQUE] = p / max(shaft_w[g, k], es[ENGINE_IDLE_SPEED]) if p > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def p2_try(x, p, k, mode_off, u, sig, xn, work, fuel, batt, gear_code, off_rank, plant,
           settle=True):
    """Step the P2 plant at engine power ``p`` [W] in the feasible gear of least fuel.

    ``p`` = 0 is the engine off in mode ``mode_off`` (``MODE_OFF`` or
    ``MODE_NO_REGEN``). The gears are ranked by the plant's own point
    kernels (fuel, then battery power: the state-free part, :func:`p2_rank`),
    then stepped with :func:`~ems.powertrains.parallel.parallel_step` in that
    order until one is feasible (the battery takes it). With the engine on,
    the ranking needs only the engine's side
    (:func:`~ems.powertrains.parallel.engine_point`: a gear the motor refuses
    fails its step and the next is tried); with it off, the ranking is
    :func:`p2_off_ranking`'s (``off_rank``). ``fuel``, ``batt``,
    ``gear_code`` are scratch of one entry per gear. ``plant`` is the tuple
    of the plant's per-step arrays (:func:`p2_step_batch`'s ``dt_s`` ...
    ``b4``). ``sig``, ``xn`` and ``u`` hold the step taken (with no feasible
    gear: the gear of the smallest code, stepped once more; with ``settle``
    False that last step is skipped and they hold whatever gear was tried
    last: for the projection's search, which only asks whether a power is
    feasible). Returns the code.
    """
    (dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
     mlw, mlt, b0, b1, b2, b3, b4) = plant
    mode = p2.MODE_ON if p > 0.0 else mode_off
    u[p2.U_MODE] = mode
    # Without settling only feasibility is asked: the order of the gears, and so the battery's
    # tie-break, does not change the answer (a gear the motor refuses fails its step).
    tied = p2_rank(p, k, mode, fuel, batt, gear_code, off_rank, work, plant, settle)
    i = 0
    while True:
        g, i = p2_next_gear(mode, tied, i, k, fuel, batt, gear_code, off_rank)
        last = g < 0
        if last:  # none left: the gear of the smallest code
            g = 0
            for j in range(1, gear_code.size):
                if gear_code[j] < gear_code[g]:
                    g = j
            if not settle:
                return gear_code[g]
        p2_set_gear(u, g, p, k, shaft_w, es)
        c = p2.parallel_step(x, u, k, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew,
                             et, efuel, elw, elt, mw, mt, mtab, mlw, mlt, b0, b1, b2, b3, b4, sig,
                             xn, work)
        if c == 0 or last:
            return c
        gear_code[g] = c  # the motor or the battery refused it


@njit(cache=True, error_model="numpy")
def p2_top_power(k, work, shaft_w, shaft_dw, shaft_t, speed, ds, es, ew, et, efuel, elw, elt, mw,
                 mt, mtab, mlw, mlt):
    """Largest engine power [W] any gear can take at step ``k`` (0: no gear can run it).

    Each gear's full load at its engine speed, kept where the plant's
    :func:`~ems.powertrains.parallel.drive_point` does not refuse the engine
    (speed range, launch without traction; a motor limit does not count: a
    lower power may pass it). Above it every gear refuses the engine: the
    projection searches below it.
    """
    top = 0.0
    drv = work[0]
    for g in range(shaft_w.shape[0]):
        w_e = max(shaft_w[g, k], es[ENGINE_IDLE_SPEED])
        t_full = interp1(w_e, elw, elt)
        c = p2.drive_point(shaft_w[g, k], shaft_dw[g, k], shaft_t[g, k], speed[k], t_full,
                           p2.MODE_ON, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab, mlw, mlt,
                           drv)
        if c != p2.ENGINE_SPEED_RANGE and c != p2.ENGINE_TORQUE_LIMIT:
            top = max(top, w_e * t_full)
    return top


@njit(cache=True, error_model="numpy")
def p2_project_and_step(x, action_w, p_max, k, u, sig, xn, work, fuel, batt, gear_code, off_rank,
                        plant):
    """Step the P2 plant at the feasible engine power nearest to ``action_w`` (module docstring).

    Returns (applied power [W], code of the request, code of the step taken);
    ``sig``, ``xn`` and ``u`` hold the step taken (its signals, next state and
    control: gear, engine torque, mode).
    """
    (dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
     mlw, mlt, b0, b1, b2, b3, b4) = plant
    p = min(max(action_w, 0.0), p_max)
    code = p2_try(x, p, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code, off_rank, plant)
    requested = ENGINE_POWER_RANGE if (action_w < 0.0 or action_w > p_max * (1.0 + 1e-9)) \
        else code
    if code == 0:
        return p, requested, 0
    top = min(p2_top_power(k, work, shaft_w, shaft_dw, shaft_t, speed, ds, es, ew, et, efuel, elw,
                           elt, mw, mt, mtab, mlw, mlt), p_max)
    best = -1.0
    toward = p
    if p > top:
        # Nothing above ``top`` is feasible: the nearest feasible power is at most ``top``.
        toward = top
        if top > 0.0 and p2_try(x, top, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code,
                                off_rank, plant, False) == 0:
            return top, requested, 0
    if top > 0.0:
        step = top / (N_CANDIDATES - 1)
        hi_i = min(int(np.ceil(toward / step)), N_CANDIDATES - 1)
        lo_i = hi_i - 1
        while lo_i >= 0 or hi_i < N_CANDIDATES:
            if hi_i < N_CANDIDATES and (lo_i < 0 or hi_i * step - toward <= toward - lo_i * step):
                c = hi_i * step
                hi_i += 1
            else:
                c = lo_i * step
                lo_i -= 1
            if c == toward:
                continue
            if p2_try(x, c, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code, off_rank,
                      plant, False) == 0:
                best = c
                break
    elif p > 0.0 and p2_try(x, 0.0, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code,
                            off_rank, plant, False) == 0:
        return 0.0, requested, 0  # no gear can run the engine: the engine off, if feasible
    if best < 0.0:
        # Nothing feasible: the friction brakes alone (a full battery), else the request.
        if p2_try(x, 0.0, k, p2.MODE_NO_REGEN, u, sig, xn, work, fuel, batt, gear_code, off_rank,
                  plant, False) == 0:
            return 0.0, requested, 0
        fc = p2_try(x, p, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code, off_rank, plant)
        return p, requested, fc
    # Refine between the feasible candidate and the nearer infeasible point toward the
    # request (the candidates nearer to it were all tried and refused).
    step = top / (N_CANDIDATES - 1)
    lo = best
    hi = toward if abs(toward - best) <= step else (best + step if toward > best
                                                     else best - step)
    for _ in range(N_BISECTION):
        mid = 0.5 * (lo + hi)
        if p2_try(x, mid, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code, off_rank, plant,
                  False) == 0:
            lo = mid
        else:
            hi = mid
    p2_try(x, lo, k, p2.MODE_OFF, u, sig, xn, work, fuel, batt, gear_code, off_rank, plant)
    return lo, requested, 0


@njit(cache=True, error_model="numpy")
def p2_step_batch(x, actions_w, k, start, stop, demand_w, speed_obs, accel_obs, p_max, preview,
                  obs, fuel_kg, applied_w, current_a, codes, final_codes, done, controls,
                  off_rank, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel,
                  elw, elt, mw, mt, mtab, mlw, mlt, b0, b1, b2, b3, b4):
    """Advance every P2 episode of a batch by one step (in place).

    As :func:`ems.envs.kernel.step_batch`, with ``actions_w`` the requested
    engine powers [W], ``demand_w`` the concatenated wheel power [W] the
    observation shows, ``controls`` (n_env, 3) receiving the applied control
    (gear, engine torque [N m], mode), ``off_rank`` the episodes' engine-off gear
    ranking (:func:`p2_off_ranking`, on the concatenated steps) and the plant's
    per-step arrays (``dt_s`` ... ``aux``) concatenated over the cycles.
    """
    sig = np.empty(p2.N_SIGNALS)
    xn = np.empty(p2.N_STATE)
    work = np.empty((2, P2_WORK))
    u = np.zeros(p2.N_CONTROL)
    n_gears = shaft_w.shape[0]
    fuel = np.empty(n_gears)
    batt = np.empty(n_gears)
    gear_code = np.empty(n_gears, dtype=np.int64)
    # The arguments, borrowed once for the batch (ems.views): the calls below pass some
    # thirty arrays each, whose reference counts would otherwise cost more than the step's
    # arithmetic. The caller owns them for the whole call.
    x, off_rank, dt_s, speed = borrowed(x), borrowed(off_rank), borrowed(dt_s), borrowed(speed)
    shaft_w, shaft_dw, shaft_t = borrowed(shaft_w), borrowed(shaft_dw), borrowed(shaft_t)
    aux, ds, es, ew, et = borrowed(aux), borrowed(ds), borrowed(es), borrowed(ew), borrowed(et)
    efuel, elw, elt = borrowed(efuel), borrowed(elw), borrowed(elt)
    mw, mt, mtab, mlw, mlt = borrowed(mw), borrowed(mt), borrowed(mtab), borrowed(mlw), \
        borrowed(mlt)
    b0, b1, b2, b3, b4 = borrowed(b0), borrowed(b1), borrowed(b2), borrowed(b3), borrowed(b4)
    obs, controls, demand_w = borrowed(obs), borrowed(controls), borrowed(demand_w)
    speed_obs, accel_obs = borrowed(speed_obs), borrowed(accel_obs)
    # The scratch too: numba releases a local array after its last use, so the owners are
    # kept to the end (ems.views.keep_alive).
    owners = (sig, xn, work, u, fuel, batt, gear_code)
    sig, xn, work, u = borrowed(sig), borrowed(xn), borrowed(work), borrowed(u)
    fuel, batt, gear_code = borrowed(fuel), borrowed(batt), borrowed(gear_code)
    plant = (dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel, elw, elt, mw, mt,
             mtab, mlw, mlt, b0, b1, b2, b3, b4)
    for e in range(x.shape[0]):
        idx = start[e] + k[e]
        # A request in range is stepped here in the gear p2_try would take first, the plant
        # step inlined: a call passing the plant's thirty arrays costs about as much as the
        # step itself. If that gear refuses it, the projection starts from p2_try again.
        a = actions_w[e]
        c = -1
        if 0.0 <= a <= p_max:
            mode = p2.MODE_ON if a > 0.0 else p2.MODE_OFF
            u[p2.U_MODE] = mode
            tied = p2_rank(a, idx, mode, fuel, batt, gear_code, off_rank, work, plant, True)
            g, _ = p2_next_gear(mode, tied, 0, idx, fuel, batt, gear_code, off_rank)
            if g >= 0:
                p2_set_gear(u, g, a, idx, shaft_w, es)
                c = p2.parallel_step_inlined(x[e], u, idx, dt_s, speed, shaft_w, shaft_dw,
                                             shaft_t, aux, ds, es, ew, et, efuel, elw, elt, mw,
                                             mt, mtab, mlw, mlt, b0, b1, b2, b3, b4, sig, xn,
                                             work)
        fc = 0
        if c != 0:
            a, c, fc = p2_project_and_step(x[e], actions_w[e], p_max, idx, u, sig, xn, work,
                                           fuel, batt, gear_code, off_rank, plant)
        fuel_kg[e] = sig[p2.S_FUEL] * dt_s[idx]
        applied_w[e] = a
        current_a[e] = sig[p2.S_IBATT]
        codes[e] = c
        final_codes[e] = fc
        controls[e, :] = u
        x[e, :] = xn
        k[e] += 1
        done[e] = start[e] + k[e] >= stop[e]
        fill_observation(obs[e], x[e], start[e] + k[e], stop[e], speed_obs, accel_obs, demand_w,
                         preview)
    keep_alive(owners)


# ------------------------------------------------------------------ power split
@njit(cache=True, error_model="numpy", inline="always")
def ps_control(p, w_r, mode_off, u, line_p, line_w, ds, es):
    """Fill ``u`` for engine power ``p`` [W] on the e-CVT line at ring speed ``w_r`` (0: off)."""
    if p > 0.0:
        w_e, t_e = ps.line_point(p, w_r, line_p, line_w, ds, es)
        u[ps.U_MODE] = ps.MODE_ON
        u[ps.U_ENGINE_SPEED] = w_e
        u[ps.U_ENGINE_TORQUE] = t_e
    else:
        u[ps.U_MODE] = mode_off
        u[ps.U_ENGINE_SPEED] = 0.0
        u[ps.U_ENGINE_TORQUE] = 0.0


@njit(cache=True, error_model="numpy")
def ps_try(x, p, k, mode_off, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w, ring_dw,
           ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t,
           m2tab, m2lw, m2lt, b0, b1, b2, b3, b4):
    """One power-split step at engine power ``p`` [W] on the e-CVT line (0: off, ``mode_off``)."""
    ps_control(p, ring_w[k], mode_off, u, line_p, line_w, ds, es)
    return ps.power_split_step(x, u, k, dt_s, speed, ring_w, ring_dw, ring_t, aux, ds, es, ew, et,
                               efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab,
                               m2lw, m2lt, b0, b1, b2, b3, b4, sig, xn, work)


@njit(cache=True, error_model="numpy")
def ps_project_and_step(x, action_w, p_max, k, u, sig, xn, work, line_p, line_w, dt_s, speed,
                        ring_w, ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t,
                        m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4):
    """Step the power-split plant at the feasible engine power nearest to ``action_w``.

    As :func:`p2_project_and_step`; ``sig``, ``xn`` and ``u`` hold the step taken.
    """
    p = min(max(action_w, 0.0), p_max)
    code = ps_try(x, p, k, ps.MODE_OFF, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w,
                  ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw,
                  m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4)
    requested = ENGINE_POWER_RANGE if (action_w < 0.0 or action_w > p_max * (1.0 + 1e-9)) \
        else code
    if code == 0:
        return p, requested, 0
    step = p_max / (N_CANDIDATES - 1)
    hi_i = min(int(np.ceil(p / step)), N_CANDIDATES - 1)
    lo_i = hi_i - 1
    best = -1.0
    while lo_i >= 0 or hi_i < N_CANDIDATES:
        if hi_i < N_CANDIDATES and (lo_i < 0 or hi_i * step - p <= p - lo_i * step):
            c = hi_i * step
            hi_i += 1
        else:
            c = lo_i * step
            lo_i -= 1
        if c == p:
            continue
        if ps_try(x, c, k, ps.MODE_OFF, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w,
                  ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw,
                  m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4) == 0:
            best = c
            break
    if best < 0.0:
        if ps_try(x, 0.0, k, ps.MODE_NO_REGEN, u, sig, xn, work, line_p, line_w, dt_s, speed,
                  ring_w, ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab,
                  m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4) == 0:
            return 0.0, requested, 0
        fc = ps_try(x, p, k, ps.MODE_OFF, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w,
                    ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw,
                    m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4)
        return p, requested, fc
    lo = best
    hi = p if abs(p - best) <= step else (best + step if p > best else best - step)
    for _ in range(N_BISECTION):
        mid = 0.5 * (lo + hi)
        if ps_try(x, mid, k, ps.MODE_OFF, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w,
                  ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw,
                  m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4) == 0:
            lo = mid
        else:
            hi = mid
    ps_try(x, lo, k, ps.MODE_OFF, u, sig, xn, work, line_p, line_w, dt_s, speed, ring_w, ring_dw,
           ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t,
           m2tab, m2lw, m2lt, b0, b1, b2, b3, b4)
    return lo, requested, 0


@njit(cache=True, error_model="numpy")
def ps_step_batch(x, actions_w, k, start, stop, demand_w, speed_obs, accel_obs, p_max, preview,
                  obs, fuel_kg, applied_w, current_a, codes, final_codes, done, controls, line_p,
                  line_w, dt_s, speed, ring_w, ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw,
                  elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3,
                  b4):
    """Advance every power-split episode of a batch by one step (as :func:`p2_step_batch`;
    ``controls`` receives mode, engine speed [rad/s], engine torque [N m])."""
    sig = np.empty(ps.N_SIGNALS)
    xn = np.empty(ps.N_STATE)
    work = np.empty((2, PS_WORK))
    u = np.zeros(ps.N_CONTROL)
    # The arguments borrowed once for the batch, as in p2_step_batch.
    x, line_p, line_w, dt_s = borrowed(x), borrowed(line_p), borrowed(line_w), borrowed(dt_s)
    speed, ring_w, ring_dw, ring_t = borrowed(speed), borrowed(ring_w), borrowed(ring_dw), \
        borrowed(ring_t)
    aux, ds, es, ew, et = borrowed(aux), borrowed(ds), borrowed(es), borrowed(ew), borrowed(et)
    efuel, elw, elt = borrowed(efuel), borrowed(elw), borrowed(elt)
    m1w, m1t, m1tab, m1lw, m1lt = borrowed(m1w), borrowed(m1t), borrowed(m1tab), \
        borrowed(m1lw), borrowed(m1lt)
    m2w, m2t, m2tab, m2lw, m2lt = borrowed(m2w), borrowed(m2t), borrowed(m2tab), \
        borrowed(m2lw), borrowed(m2lt)
    b0, b1, b2, b3, b4 = borrowed(b0), borrowed(b1), borrowed(b2), borrowed(b3), borrowed(b4)
    obs, controls, demand_w = borrowed(obs), borrowed(controls), borrowed(demand_w)
    speed_obs, accel_obs = borrowed(speed_obs), borrowed(accel_obs)
    owners = (sig, xn, work, u)  # kept to the end (ems.views.keep_alive)
    sig, xn, work, u = borrowed(sig), borrowed(xn), borrowed(work), borrowed(u)
    for e in range(x.shape[0]):
        idx = start[e] + k[e]
        # A request in range is stepped here, the plant step called from this loop: each
        # call level between them passes some forty arrays and costs about as much as the
        # step (1.6 against 0.6 us a step with two). The projection, for the rest, tries it
        # again.
        a = actions_w[e]
        c = -1
        if 0.0 <= a <= p_max:
            ps_control(a, ring_w[idx], ps.MODE_OFF, u, line_p, line_w, ds, es)
            c = ps.power_split_step(x[e], u, idx, dt_s, speed, ring_w, ring_dw, ring_t, aux, ds,
                                    es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w,
                                    m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4, sig, xn, work)
        fc = 0
        if c != 0:
            a, c, fc = ps_project_and_step(x[e], actions_w[e], p_max, idx, u, sig, xn, work,
                                           line_p, line_w, dt_s, speed, ring_w, ring_dw, ring_t,
                                           aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab,
                                           m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2,
                                           b3, b4)
        fuel_kg[e] = sig[ps.S_FUEL] * dt_s[idx]
        applied_w[e] = a
        current_a[e] = sig[ps.S_IBATT]
        codes[e] = c
        final_codes[e] = fc
        controls[e, :] = u
        x[e, :] = xn
        k[e] += 1
        done[e] = start[e] + k[e] >= stop[e]
        fill_observation(obs[e], x[e], start[e] + k[e], stop[e], speed_obs, accel_obs, demand_w,
                         preview)
    keep_alive(owners)
