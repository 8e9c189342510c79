"""Rule-based supervisor of the power-split (THS) hybrid.

* **Regeneration** while braking, unless the battery is within ``FULL_MARGIN``
  of its top (then the friction brakes alone).
* **Electric drive** below ``electric_speed_mps`` and ``electric_power_w`` of
  ring power while the SOC is above ``soc_low``, and at any speed while the
  SOC is more than ``charge_width`` above its reference; the engine also stays
  off while braking or standing.
* **Engine on** above either threshold, on its optimal (e-CVT) line
  (:func:`ems.powertrains.power_split.line_point`) at the power the wheels and
  the auxiliaries need plus an **SOC-dependent charge term**:
  P_e = P_ring + P_aux + P_chg clip((SOC_ref - SOC) / width, -1, 1), held
  within [``min_engine_power_w``, the line's largest power]; MG1 and MG2 carry
  the difference, so the battery charges below the reference and assists above it.
* A command the plant cannot follow (engine, MG1, MG2 or battery limits, checked
  with the plant's own drive point and battery step) falls back to the feasible
  engine power nearest to it (40 levels on the line), then to electric drive
  (the plant step flags what still fails).
* **Minimum on and off times** (``min_on_s``, ``min_off_s``; 0: none): an engine
  that has been on (off) for less keeps running (stays off) where the plant can
  follow that (:func:`ems.strategies.parallel_ecms.engine_hold`).

The decision is one numba function, run by the compiled loop of
:mod:`ems.simulate_power_split`. The logic is the textbook THS supervisor
(as described by Liu & Peng 2008: engine off at low power, on its optimal line
otherwise, with an SOC correction).

References
----------
J. Liu, H. Peng, IEEE Trans. Control Syst. Technol. 16 (2008) 1242,
doi:10.1109/TCST.2008.919447.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.errors import EmsInputError
from ems.components.battery import battery_step
from ems.powertrains.power_split import (D_J_MG2, D_MG2_RATIO, ENGINE_ON, MODE_NO_REGEN,
                                         MODE_OFF, MODE_ON, O_MG1_POWER, O_MG2_POWER, SOC, TEMP, U_ENGINE_SPEED,
                                         U_ENGINE_TORQUE, U_MODE, V_RC, drive_point, line_point)
from ems.strategies.base import register
from ems.strategies.parallel_ecms import (M_ENGINE_ON, M_SWITCHED, N_MEMORY, check_min_times,
                                          engine_hold)
from ems.strategies.parameters import Param

(P_V_ELECTRIC, P_P_ELECTRIC, P_SOC_REF, P_SOC_LOW, P_CHARGE_POWER, P_WIDTH,
 P_MIN_ENGINE_POWER, P_SOC_FULL, P_MIN_ON, P_MIN_OFF) = range(10)
N_PARAMS = 10
#: SOC below the battery's top above which braking leaves regeneration out [-].
FULL_MARGIN = 0.002


@njit(cache=True, error_model="numpy")
def _feasible(k, x, dt_s, speed, ring_w, ring_dw, ring_t, aux, mode, w_e, t_e, ds, es, ew, et,
              efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1,
              b2, b3, b4, drv, bout):
    """Whether the plant follows this control at step ``k`` and state ``x`` (drive and battery)."""
    if drive_point(ring_w[k], ring_dw[k], ring_t[k], speed[k], mode, w_e, t_e, ds, es, ew, et,
                   efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt,
                   drv) != 0:
        return False
    p_batt = drv[O_MG1_POWER] + drv[O_MG2_POWER] + aux[k]
    return battery_step(p_batt, x[SOC], x[V_RC], x[TEMP], dt_s[k], b0, b1, b2, b3, b4,
                        bout) == 0


@njit(cache=True, error_model="numpy")
def ps_rules_decide(k, start_s, x, dt_s, speed, ring_w, ring_dw, ring_t, aux, line_p, line_w, ds,
                    es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab,
                    m2lw, m2lt, b0, b1, b2, b3, b4, params, memory, u, drv, bout):
    """Fill ``u`` (``U_*`` slots) by the rules of the module docstring.

    ``start_s``: the step's start time [s]; ``memory``: the ``M_ENGINE_ON`` and
    ``M_SWITCHED`` slots of :func:`ems.strategies.parallel_ecms.engine_hold` (the
    minimum on and off times); ``drv`` and ``bout`` are scratch rows (drive point,
    battery step).
    """
    hold = engine_hold(start_s, x[ENGINE_ON] > 0.5, params[P_MIN_ON], params[P_MIN_OFF],
                       memory)
    u[U_MODE] = MODE_OFF
    u[U_ENGINE_SPEED] = 0.0
    u[U_ENGINE_TORQUE] = 0.0
    w_r = ring_w[k]
    t_req = ring_t[k] + ds[D_J_MG2] * ds[D_MG2_RATIO] * ds[D_MG2_RATIO] * ring_dw[k]
    if t_req <= 0.0:
        if hold > 0:
            # The minimum on time while braking or standing: the least engine power on
            # its line (charging), if the plant follows it.
            w_e, t_e = line_point(params[P_MIN_ENGINE_POWER], w_r, line_p, line_w, ds, es)
            if _feasible(k, x, dt_s, speed, ring_w, ring_dw, ring_t, aux, MODE_ON, w_e, t_e,
                         ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t,
                         m2tab, m2lw, m2lt, b0, b1, b2, b3, b4, drv, bout):
                u[U_MODE] = MODE_ON
                u[U_ENGINE_SPEED] = w_e
                u[U_ENGINE_TORQUE] = t_e
                return
        if x[SOC] > params[P_SOC_FULL]:
            u[U_MODE] = MODE_NO_REGEN  # a full battery: the friction brakes alone
        return
    p_ring = t_req * w_r
    electric = ((speed[k] < params[P_V_ELECTRIC] and p_ring < params[P_P_ELECTRIC]
                 and x[SOC] > params[P_SOC_LOW])
                or x[SOC] > params[P_SOC_REF] + params[P_WIDTH])
    if hold != 0:
        electric = hold < 0  # the minimum off (on) time: electric drive if MG2 can (never)
    if electric and _feasible(k, x, dt_s, speed, ring_w, ring_dw, ring_t, aux, MODE_OFF, 0.0,
                              0.0, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt,
                              m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4, drv, bout):
        return
    err = (params[P_SOC_REF] - x[SOC]) / params[P_WIDTH]
    p_max = line_p[line_p.size - 1]
    target = p_ring + aux[k] + params[P_CHARGE_POWER] * min(max(err, -1.0), 1.0)
    target = min(max(target, params[P_MIN_ENGINE_POWER]), p_max)
    # The target, else the feasible power nearest to it on a grid of 40 levels: MG1's
    # torque and power bound the engine's power at a low ring speed, the battery's
    # current what MG2 may add.
    best = np.inf
    for j in range(41):
        p_e = target if j == 0 else j / 40.0 * p_max
        if abs(p_e - target) >= best:
            continue
        w_e, t_e = line_point(p_e, w_r, line_p, line_w, ds, es)
        if _feasible(k, x, dt_s, speed, ring_w, ring_dw, ring_t, aux, MODE_ON, w_e, t_e, ds, es,
                     ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw,
                     m2lt, b0, b1, b2, b3, b4, drv, bout):
            best = abs(p_e - target)
            u[U_MODE] = MODE_ON
            u[U_ENGINE_SPEED] = w_e
            u[U_ENGINE_TORQUE] = t_e
    # None feasible: electric drive (the plant flags it if MG2 cannot either).


@register
class PowerSplitRules:
    """Rule-based power-split supervisor (``ps_rules``; module docstring).

    Parameters
    ----------
    electric_speed_mps : float
        Electric drive below this speed [m/s].
    electric_power_w : float
        ... and below this ring power [W].
    soc_ref : float, optional
        SOC of no charge term [-]; default the initial SOC.
    soc_low : float, optional
        No electric drive below this SOC [-]; default soc_ref - 0.05.
    charge_power_w : float
        Largest charge (or assist) term [W].
    charge_width : float
        SOC error of the largest term [-].
    min_engine_power_w : float
        Least engine power while on [W].
    """

    name = "ps_rules"
    #: Its decision in the power-split loop (:func:`ems.simulate_power_split.run_power_split_steps`).
    ps_code = 1
    applies_to = ("power_split",)
    PARAMETERS = (
        Param("electric_speed_mps", "float", "m/s", "electric drive below this speed", 12.0,
              0.0),
        Param("electric_power_w", "float", "W", "... and below this ring power", 8000.0, 0.0),
        Param("soc_ref", "float", "-", "SOC of no charge term (default the initial SOC)", None,
              0.0, 1.0),
        Param("soc_low", "float", "-", "no electric drive below this SOC (default soc_ref - "
              "0.05)", None, 0.0, 1.0),
        Param("charge_power_w", "float", "W", "largest charge (assist) term", 8000.0, 0.0),
        Param("charge_width", "float", "-", "SOC error of the largest term", 0.1, 0.0, 1.0,
              low_open=True),
        Param("min_engine_power_w", "float", "W", "least engine power while on", 8000.0, 0.0),
        Param("min_on_s", "float", "s", "engine's minimum on time (0: none)", 0.0, 0.0),
        Param("min_off_s", "float", "s", "engine's minimum off time (0: none)", 0.0, 0.0),
    )

    def __init__(self, electric_speed_mps=12.0, electric_power_w=8000.0, soc_ref=None,
                 soc_low=None, charge_power_w=8000.0, charge_width=0.1,
                 min_engine_power_w=8000.0, min_on_s=0.0, min_off_s=0.0):
        for name, value in (("electric_speed_mps", electric_speed_mps),
                            ("electric_power_w", electric_power_w),
                            ("charge_power_w", charge_power_w),
                            ("min_engine_power_w", min_engine_power_w)):
            if not value >= 0:
                raise EmsInputError(f"{name} must be >= 0, got {value}", parameter=name)
        if not charge_width > 0:
            raise EmsInputError(f"charge_width must be > 0, got {charge_width}",
                                parameter="charge_width")
        self.electric_speed_mps = float(electric_speed_mps)
        self.electric_power_w = float(electric_power_w)
        self.soc_ref = soc_ref
        self.soc_low = soc_low
        self.charge_power_w = float(charge_power_w)
        self.charge_width = float(charge_width)
        self.min_engine_power_w = float(min_engine_power_w)
        self.min_on_s, self.min_off_s = check_min_times(min_on_s, min_off_s)
        self.params = np.zeros(N_PARAMS)
        self.memory = np.zeros(N_MEMORY)

    def reset(self, plant, initial_soc):
        """Set the parameters for a run."""
        p = self.params
        ref = initial_soc if self.soc_ref is None else float(self.soc_ref)
        p[P_V_ELECTRIC] = self.electric_speed_mps
        p[P_P_ELECTRIC] = self.electric_power_w
        p[P_SOC_REF] = ref
        p[P_SOC_LOW] = ref - 0.05 if self.soc_low is None else float(self.soc_low)
        p[P_CHARGE_POWER] = self.charge_power_w
        p[P_WIDTH] = self.charge_width
        p[P_MIN_ENGINE_POWER] = self.min_engine_power_w
        p[P_SOC_FULL] = plant.vehicle.battery.soc_max - FULL_MARGIN
        p[P_MIN_ON] = self.min_on_s
        p[P_MIN_OFF] = self.min_off_s
        self.memory[:] = 0.0
        self.memory[M_ENGINE_ON] = plant.initial_state(initial_soc)[ENGINE_ON]
        self.memory[M_SWITCHED] = -np.inf
