"""ECMS and adaptive ECMS: equivalent-consumption minimisation.

At every step the supervisor picks, among the APU power levels, the one
that minimises

    P_fuel(u) + s(SOC) * P_chem(u),    s(SOC) = s * (1 - k ((SOC - SOC_ref) / w)^3)

where P_fuel is the fuel (or hydrogen) LHV power and P_chem = U_oc * I the
battery's chemical power, both evaluated by the plant's own step for each
candidate (so the battery's losses, not a constant efficiency, enter). The
cubic term pushes the SOC back toward its reference. The adaptive variant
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


from ems.errors import EmsInputError
from ems.powertrains.plant import N_SIGNALS, N_STATE, S_IBATT, S_OCV, S_PFUEL, plant_step
from ems.strategies.base import decision_code, register
from ems.strategies.parameters import Param
from ems.strategies.control import set_control

P_S, P_SOC_REF, P_GAIN, P_WIDTH, P_ADAPTIVE, P_KP, P_PERIOD, P_N = range(8)


@njit(cache=True, error_model="numpy")
def ecms_decide(time_s, x, p_bus, dt, pack, offs, shp, dc, params, memory, u):
    """Fill ``u`` with the equivalent-consumption minimiser; memory: s, s_previous, last update."""
    if params[P_ADAPTIVE] > 0.5 and time_s - memory[2] >= params[P_PERIOD]:
        s_new = 0.5 * (memory[0] + memory[1]) + params[P_KP] * (params[P_SOC_REF] - x[0])
        memory[1] = memory[0]
        memory[0] = max(s_new, 0.0)
        memory[2] = time_s
    err = (x[0] - params[P_SOC_REF]) / params[P_WIDTH]
    s_eff = memory[0] * (1.0 - params[P_GAIN] * err * err * err)
    n = int(params[P_N])
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    cand = np.zeros(3)
    work = np.empty((2, 8))
    best = np.inf
    # No feasible candidate (the plant will flag the step): the least bad is
    # full power below the SOC reference, off above it.
    best_p = params[P_N + n] if x[0] < params[P_SOC_REF] else 0.0
    for c in range(n):
        p = params[P_N + 1 + c]
        cand[0] = 1.0 if p > 0.0 else 0.0
        cand[1] = p
        code = plant_step(x, cand, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
        if code != 0:
            continue
        cost = sig[S_PFUEL] + s_eff * sig[S_OCV] * sig[S_IBATT]
        if cost < best:
            best = cost
            best_p = p
    set_control(u, 1.0 if best_p > 0.0 else 0.0, best_p, 0.0)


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
    )
    compiled_code = decision_code("ecms_decide")
    adaptive = False

    def __init__(self, equivalence_factor=3.0, soc_ref=None, penalty_gain=1.0,
                 penalty_width=0.1, n_candidates=41, kp=0.0, period_s=1.0):
        if equivalence_factor <= 0 or penalty_width <= 0 or n_candidates < 2:
            raise EmsInputError("equivalence_factor and penalty_width must be > 0 and "
                                "n_candidates >= 2", parameter="equivalence_factor")
        self.settings = (float(equivalence_factor), soc_ref, float(penalty_gain),
                         float(penalty_width), int(n_candidates), float(kp), float(period_s))
        self.params = np.zeros(P_N + 1)
        self.memory = np.zeros(3)
        self.plant = None

    def reset(self, plant, initial_soc):
        s, soc_ref, gain, width, n, kp, period = self.settings
        controls = np.linspace(0.0, plant.apu_max_power_w, n)
        head = np.array([s, initial_soc if soc_ref is None else soc_ref, gain, width,
                         1.0 if self.adaptive else 0.0, kp, period, n])
        self.params = np.concatenate((head, controls))
        self.memory = np.array([s, s, 0.0])
        self.plant = plant

    def step(self, obs):
        u = np.zeros(3)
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
    )
    compiled_code = decision_code("ecms_decide")
    adaptive = True

    def __init__(self, equivalence_factor=3.0, soc_ref=None, penalty_gain=0.0,
                 penalty_width=0.1, n_candidates=41, kp=20.0, period_s=10.0):
        super().__init__(equivalence_factor, soc_ref, penalty_gain, penalty_width,
                         n_candidates, kp, period_s)
