"""ECMS and A-ECMS for the parallel (P2) hybrid: minimise over (gear x engine-torque level).

At every step the supervisor evaluates every gear and every candidate level
of :func:`ems.powertrains.parallel.level_control` (engine off, engine alone,
engine at fractions of its full-load torque): the state-free part from the
plant's candidate table (:meth:`~ems.powertrains.parallel.ParallelPlant.candidates`,
the plant's own :func:`~ems.powertrains.parallel.drive_point` once per
cycle), the battery step at the present state, and picks the one that minimises

    P_fuel + s(SOC) * P_chem,    s(SOC) = s * (1 - k ((SOC - SOC_ref) / w)^3)

with P_chem = U_oc I the battery's chemical power, as
:mod:`ems.strategies.ecms` does for the series hybrid. The adaptive variant
updates s every ``period_s`` from the SOC error alone (Musardo et al.):
s_new = (s + s_previous) / 2 + k_p (SOC_target - SOC), held in [s_min, s_max].
With ``kinetic_recovery`` eta > 0 the SOC error of the penalty and of the
adaptation is taken against SOC_target = SOC_ref - eta m_eq v^2 / (2 C U_oc):
the reference lowered by the charge that braking to rest will return
(:func:`kinetic_soc_per_speed2`). With ``ageing_weight`` w > 0 each candidate's
cost adds w x the battery's ageing of the step as fuel power (the series ECMS's
:func:`ems.strategies.ecms.battery_ageing_j`: the severity-factor life fraction
priced by :func:`ems.ageing.ageing_fuel_kg_per_life`). ``min_on_s`` /
``min_off_s`` hold the engine in a state it has had for less than that
(:func:`engine_hold`), among the candidates of that state when one is feasible.

References
----------
G. Paganelli et al., IEEE VTC 2002, doi:10.1109/VTC.2002.1002989 (ECMS for
parallel hybrids); C. Musardo, G. Rizzoni, B. Staccia, IEEE CDC 2005,
doi:10.1109/CDC.2005.1582424; L. Serrao, S. Onori, G. Rizzoni, J. Dyn. Sys.
Meas. Control 133 (2011) 031012 (a constant s is the PMP co-state while the
SOC limits are inactive).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import njit

from ems.components.battery import battery_step
from ems.layout import (BATTERY_LEVEL, BATTERY_OUT_CURRENT, BATTERY_OUT_OCV, BATTERY_OUT_SOC,
                        BATTERY_OUT_TEMP)
from ems.powertrains.parallel import (ENGINE_ON, MODE_ON, SOC, TEMP, U_ENGINE_TORQUE, U_GEAR,
                                      U_MODE, V_RC)
from ems.strategies.base import register
from ems.strategies.ecms import battery_ageing_j
from ems.strategies.parameters import Param

#: Parameter slots (P_KINETIC: SOC per (m/s)^2 of the kinetic-energy reference; P_S_MIN,
#: P_S_MAX: the band the adapted s is held in; P_MIN_ON, P_MIN_OFF: the engine's minimum
#: on and off times [s]).
(P_S, P_SOC_REF, P_GAIN, P_WIDTH, P_ADAPTIVE, P_KP, P_PERIOD, P_LEVELS, P_KINETIC, P_S_MIN,
 P_S_MAX, P_MIN_ON, P_MIN_OFF) = range(13)
N_PARAMS = 13
#: Memory slots: s, s_previous, time of the last update [s]; the engine's state seen last
#: (1 on) and the time it took that state [s] (:func:`engine_hold`).
M_S, M_S_PREVIOUS, M_UPDATED, M_ENGINE_ON, M_SWITCHED = range(5)
N_MEMORY = 5


@njit(cache=True, error_model="numpy", inline="always")
def engine_hold(start_s, engine_on, min_on_s, min_off_s, memory):
    """Whether the minimum on or off time holds the engine in its state at this step.

    ``start_s``: the step's start time [s]; ``engine_on``: the engine's state after
    the previous step; ``memory`` has ``M_ENGINE_ON`` and ``M_SWITCHED``, updated
    here (a change of state since the last call starts its clock). Returns +1 (the
    engine must stay on), -1 (it must stay off) or 0. Shared by the P2 and the
    power-split rules and ECMS; with both times 0 it is always 0.
    """
    on = 1.0 if engine_on else 0.0
    if on != memory[M_ENGINE_ON]:
        memory[M_ENGINE_ON] = on
        memory[M_SWITCHED] = start_s
    elapsed = start_s - memory[M_SWITCHED]
    if engine_on and elapsed < min_on_s:
        return 1
    if not engine_on and elapsed < min_off_s:
        return -1
    return 0


@njit(cache=True, error_model="numpy", inline="always")
def equivalence_factor_now(time_s, soc, speed_mps, params, memory):
    """s(SOC) of this step (module docstring), after the A-ECMS update when one is due.

    The SOC error is taken against the kinetic-energy reference
    SOC_ref - c v^2 (``P_KINETIC`` = c, 0: the plain reference) at the step's
    speed ``speed_mps`` [m/s]; the adapted s is held in [``P_S_MIN``,
    ``P_S_MAX``]. ``params`` and ``memory`` have the ``P_*`` and ``M_*``
    slots; shared by the P2 and the power-split ECMS.
    """
    target = params[P_SOC_REF] - params[P_KINETIC] * speed_mps * speed_mps
    if params[P_ADAPTIVE] > 0.5 and time_s - memory[M_UPDATED] >= params[P_PERIOD]:
        s_new = 0.5 * (memory[M_S] + memory[M_S_PREVIOUS]) + params[P_KP] * (target - soc)
        memory[M_S_PREVIOUS] = memory[M_S]
        memory[M_S] = min(max(s_new, params[P_S_MIN]), params[P_S_MAX])
        memory[M_UPDATED] = time_s
    err = (soc - target) / params[P_WIDTH]
    return memory[M_S] * (1.0 - params[P_GAIN] * err * err * err)


@njit(cache=True, error_model="numpy", inline="always")
def candidate_ageing_w(soc, temp_k, dt_s, bout, block):
    """w x the battery's ageing of a candidate step as fuel power [W], from the step's start
    SOC and temperature and its battery-step outputs ``bout`` (mean SOC and temperature)."""
    if dt_s <= 0.0:
        return 0.0
    return battery_ageing_j(bout[BATTERY_OUT_CURRENT], 0.5 * (soc + bout[BATTERY_OUT_SOC]),
                            0.5 * (temp_k + bout[BATTERY_OUT_TEMP]), dt_s, block) / dt_s


@njit(cache=True, error_model="numpy")
def p2_ecms_decide(k, time_s, x, dt_s, speed, fuel_w, battery_w, torque, modes, drive_code, b0, b1,
                   b2, b3, b4, params, memory, u, bout):
    """Fill ``u`` (gear, engine torque, on) with the equivalent-consumption minimiser.

    ``fuel_w``, ``battery_w``, ``torque``, ``modes``, ``drive_code`` are the plant's
    :class:`~ems.powertrains.parallel.CandidateTable` arrays (the maps are
    evaluated once per cycle); the battery step is taken here for each
    candidate at the present state. ``bout`` is scratch (>= 8). With no
    feasible candidate, gear 1 with the engine off (the plant flags the step).
    """
    s_eff = equivalence_factor_now(time_s, x[SOC], speed[k], params, memory)
    rint = s_eff >= 0.0 and int(b0[BATTERY_LEVEL]) == 0
    # The ageing block after the parameters (ageing_weight > 0 only): its cost is >= 0,
    # so the pruning bound below stays a bound.
    ageing = params.size > N_PARAMS
    block = params[N_PARAMS:]
    hold = engine_hold(time_s - dt_s[k], x[ENGINE_ON] > 0.5, params[P_MIN_ON],
                       params[P_MIN_OFF], memory)
    n_gears = fuel_w.shape[1]
    n_levels = fuel_w.shape[2]
    best = np.inf
    u[U_GEAR] = 1.0
    u[U_ENGINE_TORQUE] = 0.0
    u[U_MODE] = 0.0
    # First among the candidates the minimum on/off time allows, then (none feasible: the
    # cycle comes first) among all.
    for attempt in range(2):
        if attempt == 1 and (best < np.inf or hold == 0):
            break
        restrict = hold if attempt == 0 else 0
        for g in range(n_gears):
            for j in range(n_levels):
                if drive_code[k, g, j] != 0:
                    continue
                if restrict != 0 and (modes[k, g, j] == MODE_ON) != (restrict > 0):
                    continue
                # An internal-resistance battery's chemical power is never below its
                # terminal power (U_oc I = P + R I^2): a candidate whose bound is not
                # below the best needs no battery step.
                if rint and fuel_w[k, g, j] + s_eff * battery_w[k, g, j] >= best:
                    continue
                if battery_step(battery_w[k, g, j], x[SOC], x[V_RC], x[TEMP], dt_s[k], b0, b1,
                                b2, b3, b4, bout) != 0:
                    continue
                cost = (fuel_w[k, g, j]
                        + s_eff * bout[BATTERY_OUT_OCV] * bout[BATTERY_OUT_CURRENT])
                if ageing:
                    cost += candidate_ageing_w(x[SOC], x[TEMP], dt_s[k], bout, block)
                if cost < best:
                    best = cost
                    u[U_GEAR] = g + 1
                    u[U_ENGINE_TORQUE] = torque[k, g, j]
                    u[U_MODE] = modes[k, g, j]


def check_min_times(min_on_s, min_off_s) -> tuple[float, float]:
    """The engine's minimum on and off times [s] as floats, refused unless finite and >= 0."""
    from ems.errors import EmsInputError
    out = []
    for name, value in (("min_on_s", min_on_s), ("min_off_s", min_off_s)):
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = float("nan")
        if not (np.isfinite(v) and v >= 0.0):
            raise EmsInputError(f"{name} must be a finite number of seconds >= 0, got "
                                f"{value!r}", parameter=name)
        out.append(v)
    return out[0], out[1]


def kinetic_soc_per_speed2(vehicle, soc_ref, recovery) -> float:
    """c of the kinetic-energy reference SOC_ref - c v^2 [1/(m/s)^2].

    c = recovery x m_eq / 2 / (C U_oc(SOC_ref)): the SOC that braking from
    speed v to rest will bring back, at ``recovery`` of the kinetic energy
    (equivalent mass m_eq of the body, rotating parts included) reaching the
    battery's chemical store of capacity C [A s] at its open-circuit voltage.
    A supervisor that holds the SOC at this reference ends a cycle (at rest)
    at SOC_ref instead of SOC_ref plus the last deceleration's charge.
    """
    if recovery == 0.0:
        return 0.0
    battery = vehicle.battery
    energy_per_soc_j = battery.capacity_c * float(battery.ocv(soc_ref))
    return recovery * 0.5 * vehicle.body.equivalent_mass_kg / energy_per_soc_j


@register
class ParallelECMS:
    """ECMS over (gear x engine-torque level) for the P2 hybrid (``p2_ecms``).

    Parameters
    ----------
    equivalence_factor : float
        s [-]: fuel power per unit of battery chemical power.
    soc_ref : float, optional
        Reference SOC of the penalty and of the adaptation [-]; default the run's initial SOC.
    penalty_gain : float
        k of the cubic SOC penalty (0: a constant s, the PMP form).
    penalty_width : float
        w of the penalty [-].
    levels : int
        Engine-torque candidates per gear (>= 3, :func:`~ems.powertrains.parallel.level_control`).
    adaptation_gain, period_s : float
        k_p [-] and the period [s] of the A-ECMS update (``p2_aecms``).
    kinetic_recovery : float
        eta [-] of the kinetic-energy reference (0: the plain reference).
    s_min, s_max : float
        Band of the adapted s [-] (default none).
    ageing_weight : float
        w of fuel + w x battery ageing as equivalent fuel (:mod:`ems.ageing`) [-]; 0:
        fuel only, bit for bit.
    min_on_s, min_off_s : float
        The engine's minimum on and off times [s] (0: none, bit for bit).
    """

    name = "p2_ecms"
    #: Its decision in the P2 loop (:func:`ems.simulate_parallel.run_parallel_steps`).
    p2_code = 2
    applies_to = ("parallel",)
    adaptive = False
    PARAMETERS = (
        Param("equivalence_factor", "float", "-", "s: fuel power per unit of battery chemical "
              "power", 2.5, 0.0),
        Param("soc_ref", "float", "-", "SOC reference (default the initial SOC)", None, 0.0,
              1.0),
        Param("penalty_gain", "float", "-", "k of the cubic SOC penalty (0: constant s)", 0.0,
              0.0),
        Param("penalty_width", "float", "-", "SOC deviation at which the penalty changes s by "
              "penalty_gain", 0.1, 0.0, 1.0, low_open=True),
        Param("levels", "int", "-", "engine-torque candidates per gear, engine off included",
              21, 3, 1000),
        Param("adaptation_gain", "float", "1/-", "k_p of the adaptation of s (p2_aecms)", 0.0,
              0.0),
        Param("period_s", "float", "s", "adaptation period", 60.0, 0.0, low_open=True),
        Param("kinetic_recovery", "float", "-", "share of the kinetic energy braking returns "
              "to the battery: the SOC reference is lowered by it (0: the plain reference)",
              0.0, 0.0, 1.0),
        Param("s_min", "float", "-", "least adapted s", 0.0, 0.0),
        Param("s_max", "float", "-", "largest adapted s", float("inf"), 0.0, allow_inf=True),
        Param("ageing_weight", "float", "-", "w of fuel + w x battery ageing as equivalent "
              "fuel (ems.ageing; 0: fuel only)", 0.0, 0.0),
        Param("min_on_s", "float", "s", "engine's minimum on time (0: none)", 0.0, 0.0),
        Param("min_off_s", "float", "s", "engine's minimum off time (0: none)", 0.0, 0.0),
    )

    def __init__(self, equivalence_factor=2.5, soc_ref=None, penalty_gain=0.0,
                 penalty_width=0.1, levels=21, adaptation_gain=0.0, period_s=60.0,
                 kinetic_recovery=0.0, s_min=0.0, s_max=float("inf"), ageing_weight=0.0,
                 min_on_s=0.0, min_off_s=0.0):
        from ems.ageing import check_ageing_weight
        from ems.errors import EmsInputError
        if not equivalence_factor >= 0:
            raise EmsInputError(f"equivalence_factor must be >= 0, got {equivalence_factor}",
                                parameter="equivalence_factor")
        if int(levels) != levels or levels < 3:
            raise EmsInputError(f"levels must be an integer >= 3, got {levels}",
                                parameter="levels")
        if not penalty_width > 0 or not period_s > 0:
            raise EmsInputError("penalty_width and period_s must be > 0",
                                parameter="penalty_width")
        self.equivalence_factor = float(equivalence_factor)
        self.soc_ref = soc_ref
        self.penalty_gain = float(penalty_gain)
        self.penalty_width = float(penalty_width)
        self.levels = int(levels)
        self.adaptation_gain = float(adaptation_gain)
        self.period_s = float(period_s)
        if not 0.0 <= kinetic_recovery <= 1.0:
            raise EmsInputError(f"kinetic_recovery must be in [0, 1], got {kinetic_recovery}",
                                parameter="kinetic_recovery")
        if not 0.0 <= s_min <= s_max:
            raise EmsInputError(f"need 0 <= s_min <= s_max, got {s_min}, {s_max}",
                                parameter="s_min")
        self.kinetic_recovery = float(kinetic_recovery)
        self.s_min = float(s_min)
        self.s_max = float(s_max)
        self.ageing_weight = check_ageing_weight(ageing_weight)
        self.min_on_s, self.min_off_s = check_min_times(min_on_s, min_off_s)
        self.params = np.zeros(N_PARAMS)
        self.memory = np.zeros(N_MEMORY)

    def reset(self, plant, initial_soc):
        """Set the parameters and the memory for a run."""
        p = self.params
        p[P_S] = self.equivalence_factor
        p[P_SOC_REF] = initial_soc if self.soc_ref is None else self.soc_ref
        p[P_GAIN] = self.penalty_gain
        p[P_WIDTH] = self.penalty_width
        p[P_ADAPTIVE] = 1.0 if self.adaptive else 0.0
        p[P_KP] = self.adaptation_gain
        p[P_PERIOD] = self.period_s
        p[P_LEVELS] = self.levels
        p[P_KINETIC] = kinetic_soc_per_speed2(plant.vehicle, p[P_SOC_REF],
                                              self.kinetic_recovery)
        p[P_S_MIN] = self.s_min
        p[P_S_MAX] = self.s_max
        p[P_MIN_ON] = self.min_on_s
        p[P_MIN_OFF] = self.min_off_s
        if self.ageing_weight > 0.0:
            from ems.strategies.ecms import ageing_block
            self.params = np.concatenate((p, ageing_block(plant.vehicle, self.ageing_weight)))
        self.memory[:] = (self.equivalence_factor, self.equivalence_factor, 0.0,
                          plant.initial_state(initial_soc)[ENGINE_ON], -np.inf)


#: The A-ECMS defaults that differ from the ECMS's (:class:`ParallelAECMS`).
AECMS_DEFAULTS = {"adaptation_gain": 1.0, "kinetic_recovery": 0.6, "penalty_gain": 1.0}


@register
class ParallelAECMS(ParallelECMS):
    """Adaptive ECMS (Musardo et al. 2005) over (gear x level) for the P2 hybrid (``p2_aecms``).

    Parameters as :class:`ParallelECMS`, plus ``adaptation_gain`` (k_p [-])
    and ``period_s`` (update period [s]). Defaults: k_p = 1 every 60 s, the SOC
    error against the kinetic-energy reference (``kinetic_recovery`` 0.6) and
    the cubic penalty on (gain 1, width 0.1). Musardo's law alone (k_p = 2 and
    no penalty, the earlier default) is an integral action on a pack of
    0.5-1.3 kWh: it winds up while the SOC swings with the cycle (an urban
    drain, the charge of a final deceleration from 120 km/h, 0.1-0.2 SOC on
    these packs) and ends NEDC at SOC 0.80 from 0.5-0.6. The penalty is the
    proportional action that keeps the loop from winding up, and the kinetic
    reference stops it from fighting the charge the next stop brings back
    (``docs/validation.md``, "A-ECMS").
    """

    name = "p2_aecms"
    adaptive = True
    PARAMETERS = tuple(replace(p, default=AECMS_DEFAULTS[p.name]) if p.name in AECMS_DEFAULTS
                       else p for p in ParallelECMS.PARAMETERS)

    def __init__(self, equivalence_factor=2.5, soc_ref=None, penalty_gain=1.0,
                 penalty_width=0.1, levels=21, adaptation_gain=1.0, period_s=60.0,
                 kinetic_recovery=0.6, s_min=0.0, s_max=float("inf"), ageing_weight=0.0,
                 min_on_s=0.0, min_off_s=0.0):
        super().__init__(equivalence_factor, soc_ref, penalty_gain, penalty_width, levels,
                         adaptation_gain, period_s, kinetic_recovery, s_min, s_max,
                         ageing_weight, min_on_s, min_off_s)
