"""ECMS and adaptive ECMS: equivalent-consumption minimisation.

At every step the supervisor picks, among the APU power levels, the one
that minimises

    P_fuel(u) + s(SOC) * P_chem(u),    s(SOC) = s * (1 - k ((SOC - SOC_ref) / w)^3)

where P_fuel is the fuel (or hydrogen) LHV power and P_chem = U_oc * I the
battery's chemical power, both evaluated by the plant's own step for each
candidate (so the battery's losses, not a constant efficiency, enter). The
cubic term pushes the SOC back toward its reference. With ``ageing_weight``
w > 0 the cost adds w x the ageing of the step as fuel power: the battery's
life fraction (:func:`ems.components.ageing.battery_life_fraction_packed` at
the candidate's current, mean SOC and temperature) and the fuel cell's
load-change, start, idle and high-power events
(:func:`~ems.components.ageing.fuel_cell_events_point`), priced as
equivalent fuel by :func:`ems.ageing.ageing_fuel_kg_per_life`, times the
fuel's LHV, over the step (Serrao, Onori, Rizzoni's ageing-aware ECMS with
the severity-factor model). The adaptive variant
(Musardo et al. 2005) updates s on line from the SOC error alone, with no
knowledge of the cycle ahead: every ``period_s`` seconds,
s_new = (s + s_previous) / 2 + k_p (SOC_ref - SOC).

References
----------
G. Paganelli et al., "Equivalent consumption minimization strategy for
parallel hybrid powertrains", IEEE VTC 2002, doi:10.1109/VTC.2002.1002989;
C. Musardo, G. Rizzoni, B. Staccia, "A-ECMS: an adaptive algorithm for
hybrid electric vehicle energy management", IEEE CDC 2005,
doi:10.1109/CDC.2005.1582424; L. Serrao, S. Onori, G. Rizzoni, J. Dyn. Sys.
Meas. Control 133 (2011) 031012.
"""

from __future__ import annotations

import numpy as np
from numba import njit


from ems.components.ageing import (battery_life_fraction_packed, fuel_cell_events_point,
                                   severity_packed)
from ems.errors import EmsInputError
from ems.powertrains.plant import (APU_ON, N_SIGNALS, N_STATE, S_IBATT, S_OCV, S_PFUEL, SOC,
                                   TEMP, plant_step)
from ems.strategies.base import decision_code, register
from ems.strategies.parameters import Param
from ems.layout import (APU_MODE_AT_POWER, APU_MODE_OFF, CONTROL_MODE, CONTROL_POWER, N_CONTROL,
                        N_WORK_COLUMNS, N_WORK_ROWS)
from ems.strategies.control import set_control

P_S, P_SOC_REF, P_GAIN, P_WIDTH, P_ADAPTIVE, P_KP, P_PERIOD, P_N = range(8)
# The ageing block after the controls (present only with ageing_weight > 0): fuel energy
# per battery life [J], capacity [A h], fuel energy per percent of stack decay [J], rated
# stack power [W], idle and high-power fractions, the four decay rates [%/event] in the
# order of FUEL_CELL_CAUSES, then the packed severity model.
(A_BATTERY_J_PER_LIFE, A_CAPACITY_AH, A_FC_J_PER_PERCENT, A_FC_RATED_W, A_FC_IDLE_FRACTION,
 A_FC_HIGH_FRACTION, A_FC_RATES, A_SEVERITY) = (0, 1, 2, 3, 4, 5, 6, 10)
# Memory: s, s_previous, time of the last update, APU power of the previous step [W].
M_S, M_S_PREVIOUS, M_LAST_UPDATE, M_PREVIOUS_APU_W = range(4)


@njit(cache=True, error_model="numpy", inline="always")
def battery_ageing_j(ibatt, soc, temp, dt, block):
    """w x the battery's ageing of one step as fuel energy [J] at current ``ibatt`` [A], mean
    SOC and temperature [K] over ``dt`` [s] (``block``: the ageing block); shared with the P2
    and power-split ECMS."""
    return block[A_BATTERY_J_PER_LIFE] * battery_life_fraction_packed(
        ibatt, soc, temp, dt, block[A_CAPACITY_AH], block[A_SEVERITY:])


@njit(cache=True, error_model="numpy")
def ageing_power_w(x, xn, ibatt, apu_w, dt, previous_apu_w, block, events):
    """w x ageing of one candidate step as fuel power [W] (``block``: the ageing block)."""
    soc = 0.5 * (x[SOC] + xn[SOC])
    temp = 0.5 * (x[TEMP] + xn[TEMP])
    j = battery_ageing_j(ibatt, soc, temp, dt, block)
    if block[A_FC_J_PER_PERCENT] > 0.0:
        fuel_cell_events_point(apu_w, previous_apu_w, apu_w > 0.0, x[APU_ON] > 0.5, dt,
                               block[A_FC_RATED_W], block[A_FC_IDLE_FRACTION],
                               block[A_FC_HIGH_FRACTION], events)
        for e in range(events.size):
            j += block[A_FC_J_PER_PERCENT] * block[A_FC_RATES + e] * events[e]
    return j / dt if dt > 0.0 else 0.0

@njit(cache=True, error_model="numpy")
def ecms_decide(time_s, x, p_bus, dt, pack, offs, shp, dc, params, memory, u):
    """Fill ``u`` with the equivalent-consumption minimiser; memory: s, s_previous, last update."""
    if params[P_ADAPTIVE] > 0.5 and time_s - memory[M_LAST_UPDATE] >= params[P_PERIOD]:
        s_new = 0.5 * (memory[M_S] + memory[M_S_PREVIOUS]) + params[P_KP] * (params[P_SOC_REF]
                                                                            - x[SOC])
        memory[M_S_PREVIOUS] = memory[M_S]
        memory[M_S] = max(s_new, 0.0)
        memory[M_LAST_UPDATE] = time_s
    err = (x[SOC] - params[P_SOC_REF]) / params[P_WIDTH]
    s_eff = memory[M_S] * (1.0 - params[P_GAIN] * err * err * err)
    n = int(params[P_N])
    ageing = params.size > P_N + 1 + n
    block = params[P_N + 1 + n:]
    events = np.empty(4)
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    cand = np.zeros(N_CONTROL)
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    best = np.inf
    # No feasible candidate (the plant will flag the step): the least bad is
    # full power below the SOC reference, off above it.
    best_p = params[P_N + n] if x[SOC] < params[P_SOC_REF] else 0.0
    for c in range(n):
        p = params[P_N + 1 + c]
        cand[CONTROL_MODE] = APU_MODE_AT_POWER if p > 0.0 else APU_MODE_OFF
        cand[CONTROL_POWER] = p
        code = plant_step(x, cand, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
        if code != 0:
            continue
        cost = sig[S_PFUEL] + s_eff * sig[S_OCV] * sig[S_IBATT]
        if ageing:
            cost += ageing_power_w(x, xn, sig[S_IBATT], p, dt, memory[M_PREVIOUS_APU_W], block,
                                   events)
        if cost < best:
            best = cost
            best_p = p
    if ageing:
        memory[M_PREVIOUS_APU_W] = best_p
    set_control(u, APU_MODE_AT_POWER if best_p > 0.0 else APU_MODE_OFF, best_p, 0.0)


@register
class ECMS:
    """Equivalent-consumption minimisation (series or fuel-cell hybrids).

    Parameters
    ----------
    equivalence_factor : float
        s [-]: fuel power per unit of battery chemical power. See
        :func:`ems.tuning.tune_equivalence_factor` for the charge-sustaining value.
    soc_ref : float, optional
        SOC reference of the penalty [-]; default the initial SOC.
    penalty_gain : float
        k of the cubic SOC penalty [-].
    penalty_width : float
        w: SOC deviation at which the penalty changes s by ``penalty_gain`` [-].
    n_candidates : int
        APU power levels evaluated per step (0 .. the APU's maximum).
    ageing_weight : float
        w of the cost fuel + w x ageing as equivalent fuel (:mod:`ems.ageing`,
        default model and prices) [-]; 0: fuel only, bit for bit.
    """

    name = "ecms"
    applies_to = ("series", "fuel_cell")
    PARAMETERS = (
        Param("equivalence_factor", "float", "-", "s: fuel power per unit of battery "
              "chemical power", 3.0, 0.0, low_open=True),
        Param("soc_ref", "float", "-", "SOC reference of the penalty (default the initial "
              "SOC)", None, 0.0, 1.0),
        Param("penalty_gain", "float", "-", "k of the cubic SOC penalty", 1.0, 0.0),
        Param("penalty_width", "float", "-", "SOC deviation at which the penalty changes s "
              "by penalty_gain", 0.1, 0.0, 1.0, low_open=True),
        Param("n_candidates", "int", "-", "APU power levels evaluated per step", 41, 2, 10000),
        Param("kp", "float", "1/-", "gain of the adaptation of s (0: none)", 0.0, 0.0),
        Param("period_s", "float", "s", "adaptation period", 1.0, 0.0, low_open=True),
        Param("ageing_weight", "float", "-", "w of fuel + w x ageing as equivalent fuel "
              "(ems.ageing; 0: fuel only)", 0.0, 0.0),
    )
    compiled_code = decision_code("ecms_decide")
    adaptive = False

    def __init__(self, equivalence_factor=3.0, soc_ref=None, penalty_gain=1.0,
                 penalty_width=0.1, n_candidates=41, kp=0.0, period_s=1.0, ageing_weight=0.0):
        from ems.ageing import check_ageing_weight
        if equivalence_factor <= 0 or penalty_width <= 0 or n_candidates < 2:
            raise EmsInputError("equivalence_factor and penalty_width must be > 0 and "
                                "n_candidates >= 2", parameter="equivalence_factor")
        self.settings = (float(equivalence_factor), soc_ref, float(penalty_gain),
                         float(penalty_width), int(n_candidates), float(kp), float(period_s))
        self.ageing_weight = check_ageing_weight(ageing_weight)
        self.params = np.zeros(P_N + 1)
        self.memory = np.zeros(4)
        self.plant = None

    def reset(self, plant, initial_soc):
        s, soc_ref, gain, width, n, kp, period = self.settings
        controls = np.linspace(0.0, plant.apu_max_power_w, n)
        head = np.array([s, initial_soc if soc_ref is None else soc_ref, gain, width,
                         1.0 if self.adaptive else 0.0, kp, period, n])
        self.params = np.concatenate((head, controls))
        if self.ageing_weight > 0.0:
            self.params = np.concatenate((self.params, ageing_block(plant.vehicle,
                                                                   self.ageing_weight)))
        self.memory = np.array([s, s, 0.0, 0.0])
        self.plant = plant

    def step(self, obs):
        u = np.zeros(N_CONTROL)
        d = self.plant.demand
        ecms_decide(obs.time_s, obs.state, obs.bus_power_w, float(d.dt_s[obs.k]),
                    *self.plant.arrays, self.params, self.memory, u)
        return u


@register
class AdaptiveECMS(ECMS):
    """A-ECMS (Musardo et al. 2005): s adapted every ``period_s`` from the SOC error.

    Parameters
    ----------
    equivalence_factor : float
        Initial s [-].
    kp : float
        Gain of the update [per unit of SOC error].
    period_s : float
        Update period [s] (1: continuous adaptation).
    """

    name = "aecms"
    PARAMETERS = (
        Param("equivalence_factor", "float", "-", "initial s", 3.0, 0.0, low_open=True),
        Param("soc_ref", "float", "-", "SOC reference (default the initial SOC)", None, 0.0,
              1.0),
        Param("penalty_gain", "float", "-", "k of the cubic SOC penalty", 0.0, 0.0),
        Param("penalty_width", "float", "-", "SOC deviation at which the penalty changes s "
              "by penalty_gain", 0.1, 0.0, 1.0, low_open=True),
        Param("n_candidates", "int", "-", "APU power levels evaluated per step", 41, 2, 10000),
        Param("kp", "float", "1/-", "gain of the update per unit of SOC error", 20.0, 0.0),
        Param("period_s", "float", "s", "update period", 10.0, 0.0, low_open=True),
        Param("ageing_weight", "float", "-", "w of fuel + w x ageing as equivalent fuel "
              "(ems.ageing; 0: fuel only)", 0.0, 0.0),
    )
    compiled_code = decision_code("ecms_decide")
    adaptive = True

    def __init__(self, equivalence_factor=3.0, soc_ref=None, penalty_gain=0.0,
                 penalty_width=0.1, n_candidates=41, kp=20.0, period_s=10.0,
                 ageing_weight=0.0):
        super().__init__(equivalence_factor, soc_ref, penalty_gain, penalty_width,
                         n_candidates, kp, period_s, ageing_weight)


def ageing_block(vehicle, weight, params=None, prices=None) -> np.ndarray:
    """The ageing block of the parameter vector at weight ``weight`` (see ``A_*``)."""
    from ems.ageing import (AgeingCostParams, AgeingParams, ageing_fuel_kg_per_life,
                            fuel_cell_rating)
    from ems.components.ageing import FUEL_CELL_CAUSES, fuel_cell_rates_percent
    params = AgeingParams() if params is None else params
    prices = AgeingCostParams() if prices is None else prices
    lhv = fuel_lhv_j_per_kg(vehicle)
    kg = ageing_fuel_kg_per_life(vehicle, prices)
    block = np.zeros(A_SEVERITY)
    block[A_BATTERY_J_PER_LIFE] = weight * kg["battery"] * lhv
    block[A_CAPACITY_AH] = vehicle.battery.capacity_ah
    block[A_FC_RATED_W] = 1.0
    if vehicle.fuel_cell is not None:
        fc = params.fuel_cell
        rates = fuel_cell_rates_percent(fc)
        block[A_FC_J_PER_PERCENT] = weight * kg["fuel_cell"] * lhv / fc.end_of_life_percent
        block[A_FC_RATED_W] = fuel_cell_rating(vehicle.fuel_cell)[0]
        block[A_FC_IDLE_FRACTION] = fc.idle_power_fraction
        block[A_FC_HIGH_FRACTION] = fc.high_power_fraction
        block[A_FC_RATES:A_SEVERITY] = [rates[c] for c in FUEL_CELL_CAUSES]
    return np.concatenate((block, severity_packed(params.battery)))


def fuel_lhv_j_per_kg(vehicle) -> float:
    """Lower heating value of the vehicle's fuel [J/kg] (the engine's, or hydrogen's)."""
    if vehicle.fuel == "hydrogen":
        from ems.components.fuel_cell import H2_LHV_J_PER_KG
        return H2_LHV_J_PER_KG
    engine = vehicle.engine if vehicle.genset is None else vehicle.genset.engine
    return engine.fuel_lhv_j_per_kg
