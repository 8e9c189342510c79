"""Compiled stepping of many learning episodes at once, on the shared plant step.

The environment's physics is :func:`ems.powertrains.plant.plant_step`, the
same step the simulator and the DP use; this module adds only what a
learning environment needs around it: the action (an APU power) projected
onto the feasible set, the reward, and the observation. One call advances
every episode of a batch by one step, so Python touches a batch, not a step.

Episodes may run on different cycles: the cycles' demands are concatenated
(``p_bus``, ``dt``, ``speed``, ``accel``) and episode ``e`` at its step
``k[e]`` reads row ``start[e] + k[e]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.powertrains.plant import (APU_ON, APU_POWER_RANGE, N_SIGNALS, N_STATE, S_FUEL, S_IBATT,
                                   S_PBATT, SOC, plant_step)
from ems.layout import APU_MODE_AT_POWER, APU_MODE_OFF, N_CONTROL, N_WORK_COLUMNS, N_WORK_ROWS
from ems.strategies.control import set_control

#: Observation layout: names and units of the entries (preview entries follow).
OBSERVATION_NAMES = ("soc", "speed_mps", "acceleration_mps2", "bus_power_w", "apu_on_previous")
N_BASE_OBS = len(OBSERVATION_NAMES)
#: Candidate levels tried when an action is infeasible (then refined by bisection).
_N_CANDIDATES = 33


@njit(cache=True, error_model="numpy")
def _try(x, p, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u):
    """One plant step at APU power ``p`` (0 = off); returns the plant's code."""
    if p > 0.0:
        set_control(u, APU_MODE_AT_POWER, p, 1.0)
    else:
        set_control(u, APU_MODE_OFF, 0.0, 0.0)
    return plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, xn, work)


@njit(cache=True, error_model="numpy")
def project_and_step(x, action_w, p_max, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u):
    """Step at the feasible APU power nearest to ``action_w``.

    The power is first clipped to [0, ``p_max``]; if the plant still calls
    the step infeasible (a battery limit), the feasible power nearest to the
    request is searched: the feasible set in APU power is an interval (more
    APU power charges the battery more), found on a grid of candidate levels
    and refined by bisection toward the request. When no power is feasible
    the clipped request is applied and its code stands.

    Returns
    -------
    applied_w : float
        APU power applied [W].
    code : int
        The plant's code for the requested action (0 = it was feasible;
        :data:`~ems.powertrains.plant.APU_POWER_RANGE` when it was outside
        [0, ``p_max``]).
    final_code : int
        The code of the step actually taken (0 unless nothing was feasible).
    """
    p = min(max(action_w, 0.0), p_max)
    code = _try(x, p, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u)
    if action_w < 0.0 or action_w > p_max * (1.0 + 1e-9):
        requested_code = APU_POWER_RANGE
    else:
        requested_code = code
    if code == 0:
        return p, requested_code, 0
    charging = sig[S_PBATT] < 0.0
    best = -1.0
    best_dist = np.inf
    step = p_max / (_N_CANDIDATES - 1)
    for i in range(_N_CANDIDATES):
        c = i * step
        if _try(x, c, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u) == 0:
            if abs(c - p) < best_dist:
                best_dist = abs(c - p)
                best = c
    if best < 0.0:
        # Nothing feasible: the least violation is no APU power when the
        # battery is overcharged (regeneration alone exceeds its limits),
        # full power when it is overdrawn.
        p = 0.0 if charging else p_max
        final = _try(x, p, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u)
        return p, requested_code, final
    # Refine between the feasible candidate and the infeasible request.
    lo, hi = best, p
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _try(x, mid, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u) == 0:
            lo = mid
        else:
            hi = mid
    _try(x, lo, p_bus, dt, pack, offs, shp, dc, sig, xn, work, u)
    return lo, requested_code, 0


@njit(cache=True, error_model="numpy")
def fill_observation(obs, x, idx, stop, speed, accel, p_bus, preview):
    """Write the observation of an episode about to take row ``idx`` of the demand.

    ``preview`` further entries hold the bus power of the next rows [W] (the
    last row repeated past the end of the episode's cycle).
    """
    j = min(idx, stop - 1)
    obs[0] = x[SOC]
    obs[1] = speed[j]
    obs[2] = accel[j]
    obs[3] = p_bus[j]
    obs[4] = x[APU_ON]
    for h in range(preview):
        obs[N_BASE_OBS + h] = p_bus[min(j + 1 + h, stop - 1)]


@njit(cache=True, error_model="numpy")
def step_batch(x, actions_w, k, start, stop, p_bus, dt, speed, accel, pack, offs, shp, dc, p_max,
               preview, obs, fuel_kg, applied_w, current_a, codes, final_codes, done):
    """Advance every episode of a batch by one step (in place).

    Parameters
    ----------
    x : ndarray (n_env, N_STATE)
        States; replaced by the states after the step.
    actions_w : ndarray (n_env,)
        Requested APU power per episode [W].
    k : ndarray of int (n_env,)
        Step index within each episode; incremented.
    start, stop : ndarray of int (n_env,)
        Each episode's rows in the concatenated demand.
    p_bus, dt, speed, accel : ndarray
        Concatenated demand: bus power [W], step [s], speed [m/s],
        acceleration [m/s^2].
    pack, offs, shp, dc : ndarray
        The plant's packed tables (:attr:`ems.powertrains.Plant.arrays`).
    p_max : float
        Largest APU power [W].
    preview : int
        Number of preview entries in the observation.
    obs : ndarray (n_env, N_BASE_OBS + preview)
        Receives the next observations.
    fuel_kg, applied_w, current_a : ndarray (n_env,)
        Receive the fuel of the step [kg], the APU power applied [W] and the
        battery current [A] (discharge positive).
    codes, final_codes : ndarray of int (n_env,)
        Receive the code of the requested and of the applied action.
    done : ndarray of bool (n_env,)
        Receives True where the episode reached the end of its cycle.
    """
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    u = np.zeros(N_CONTROL)
    for e in range(x.shape[0]):
        idx = start[e] + k[e]
        a, c, fc = project_and_step(x[e], actions_w[e], p_max, p_bus[idx], dt[idx], pack, offs,
                                    shp, dc, sig, xn, work, u)
        fuel_kg[e] = sig[S_FUEL] * dt[idx]
        applied_w[e] = a
        current_a[e] = sig[S_IBATT]
        codes[e] = c
        final_codes[e] = fc
        x[e, :] = xn
        k[e] += 1
        done[e] = start[e] + k[e] >= stop[e]
        fill_observation(obs[e], x[e], start[e] + k[e], stop[e], speed, accel, p_bus, preview)
