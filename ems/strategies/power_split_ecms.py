"""ECMS and A-ECMS for the power-split (THS) hybrid: minimise over engine power on its line.

At every step the supervisor evaluates the engine off and every engine-power
level on the optimal (e-CVT) line (the plant's candidate table,
:meth:`~ems.powertrains.power_split.PowerSplitPlant.candidates`: the plant's own
:func:`~ems.powertrains.power_split.drive_point` once per cycle), takes the
battery step at the present state, and picks the least

    P_fuel + s(SOC) * P_chem

with P_chem = U_oc I the battery's chemical power and s(SOC) the P2 ECMS's
(:func:`ems.strategies.parallel_ecms.equivalence_factor_now`: a constant s, a
cubic SOC penalty, or the A-ECMS adaptation of Musardo et al.). The
parameters are the P2 ECMS's (``levels``: engine-power levels, engine off included).

References
----------
G. Paganelli et al., IEEE VTC 2002, doi:10.1109/VTC.2002.1002989; C. Musardo,
G. Rizzoni, B. Staccia, IEEE CDC 2005, doi:10.1109/CDC.2005.1582424; L. Serrao,
S. Onori, G. Rizzoni, J. Dyn. Sys. Meas. Control 133 (2011) 031012.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.components.battery import battery_step
from ems.layout import BATTERY_LEVEL, BATTERY_OUT_CURRENT, BATTERY_OUT_OCV
from ems.powertrains.power_split import (ENGINE_ON, MODE_OFF, MODE_ON, SOC, TEMP, U_ENGINE_SPEED,
                                         U_ENGINE_TORQUE, U_MODE, V_RC)
from ems.strategies.base import register
from ems.strategies.parallel_ecms import (N_PARAMS, P_MIN_OFF, P_MIN_ON, ParallelAECMS,
                                          ParallelECMS, candidate_ageing_w, engine_hold,
                                          equivalence_factor_now)


@njit(cache=True, error_model="numpy")
def ps_ecms_decide(k, time_s, x, dt_s, speed, fuel_w, battery_w, engine_w, engine_t, modes, drive_code,
                   b0, b1, b2, b3, b4, params, memory, u, bout):
    """Fill ``u`` (``U_*`` slots) with the equivalent-consumption minimiser.

    ``fuel_w`` ... ``drive_code`` are the plant's
    :class:`~ems.powertrains.power_split.CandidateTable` arrays; ``bout`` is
    scratch (>= 8). With no feasible candidate, the engine off (the plant flags
    the step).
    """
    s_eff = equivalence_factor_now(time_s, x[SOC], speed[k], params, memory)
    # An internal-resistance battery's chemical power is never below its terminal
    # power (U_oc I = P + R I^2): a candidate whose bound is not below the best
    # needs no battery step.
    rint = s_eff >= 0.0 and int(b0[BATTERY_LEVEL]) == 0
    ageing = params.size > N_PARAMS  # the ageing block (ageing_weight > 0): a cost >= 0
    block = params[N_PARAMS:]
    hold = engine_hold(time_s - dt_s[k], x[ENGINE_ON] > 0.5, params[P_MIN_ON],
                       params[P_MIN_OFF], memory)
    best = np.inf
    u[U_MODE] = MODE_OFF
    u[U_ENGINE_SPEED] = 0.0
    u[U_ENGINE_TORQUE] = 0.0
    # First among the candidates the minimum on/off time allows, then (none feasible: the
    # cycle comes first) among all.
    for attempt in range(2):
        if attempt == 1 and (best < np.inf or hold == 0):
            break
        restrict = hold if attempt == 0 else 0
        for j in range(fuel_w.shape[1]):
            if drive_code[k, j] != 0:
                continue
            if restrict != 0 and (modes[k, j] == MODE_ON) != (restrict > 0):
                continue
            if rint and fuel_w[k, j] + s_eff * battery_w[k, j] >= best:
                continue
            if battery_step(battery_w[k, j], x[SOC], x[V_RC], x[TEMP], dt_s[k], b0, b1, b2, b3,
                            b4, bout) != 0:
                continue
            cost = fuel_w[k, j] + s_eff * bout[BATTERY_OUT_OCV] * bout[BATTERY_OUT_CURRENT]
            if ageing:
                cost += candidate_ageing_w(x[SOC], x[TEMP], dt_s[k], bout, block)
            if cost < best:
                best = cost
                u[U_MODE] = modes[k, j]
                u[U_ENGINE_SPEED] = engine_w[k, j]
                u[U_ENGINE_TORQUE] = engine_t[k, j]


@register
class PowerSplitECMS(ParallelECMS):
    """ECMS over engine power on the e-CVT line for the power-split hybrid (``ps_ecms``).

    Parameters as :class:`ems.strategies.parallel_ecms.ParallelECMS`; ``levels``
    counts the engine-power levels, the engine off included.
    """

    name = "ps_ecms"
    #: Its decision in the power-split loop (:func:`ems.simulate_power_split.run_power_split_steps`).
    ps_code = 2
    p2_code = 0  # not a P2 decision
    applies_to = ("power_split",)


@register
class PowerSplitAECMS(ParallelAECMS):
    """Adaptive ECMS (Musardo et al. 2005) for the power-split hybrid (``ps_aecms``)."""

    name = "ps_aecms"
    ps_code = 2
    p2_code = 0  # not a P2 decision
    applies_to = ("power_split",)
