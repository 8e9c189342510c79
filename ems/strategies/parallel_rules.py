"""Rule-based supervisor of the parallel (P2) hybrid.

* **Shift schedule**: the highest gear that turns the gearbox input at least
  ``shift_speed_rad_s`` (first gear below it), the same with the engine on or off.
* **Electric launch**: the engine stays off (clutch open) below
  ``electric_speed_mps`` and ``electric_power_w`` of gearbox input power, while
  the SOC is above ``soc_low``; it also stays off while braking or standing,
  and below idle speed unless the motor alone cannot follow (then the engine
  helps through the slipping clutch).
* **Engine on** above either threshold (when the input shaft turns at least
  at idle speed), at the demanded torque plus a **load-point shift** by SOC:
  T_e = T_req + T_lps clip((SOC_ref - SOC) / width, -1, 1), so the motor
  charges below the reference and assists above it.
* A command the motor or engine cannot follow falls back to the engine alone,
  then to electric drive (the plant step flags what still fails).
* **Minimum on and off times** (``min_on_s``, ``min_off_s``; 0: none): an engine
  that has been on (off) for less keeps running (stays off) where the plant can
  follow that (:func:`ems.strategies.parallel_ecms.engine_hold`).

The decision is one numba function, run by the compiled loop of
:mod:`ems.simulate_parallel`; the logic follows the QSS-Toolbox Seminar
controller (``Functions/controller.m``: regeneration, load-point shifting
above a torque threshold, engine only otherwise), with the engine stop of
``supervision_engine_stop.m`` (clutch open in electric drive).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.powertrains.parallel import (D_J_ENGINE, D_J_MOTOR, ENGINE_ON, MODE_OFF, MODE_ON, SOC,
                                      U_ENGINE_TORQUE, U_GEAR, U_MODE, drive_point)
from ems.components.interpolation import interp1_clamped
from ems.layout import ENGINE_IDLE_SPEED
from ems.strategies.base import register
from ems.strategies.parallel_ecms import (M_ENGINE_ON, M_SWITCHED, N_MEMORY, check_min_times,
                                          engine_hold)
from ems.strategies.parameters import Param

(P_V_ELECTRIC, P_P_ELECTRIC, P_SOC_REF, P_SOC_LOW, P_LPS_TORQUE, P_LPS_WIDTH,
 P_SHIFT_SPEED, P_MIN_ON, P_MIN_OFF) = range(9)
N_PARAMS = 9


@njit(cache=True, error_model="numpy")
def p2_rules_decide(k, start_s, x, speed, shaft_w, shaft_dw, shaft_t, ds, es, ew, et, efuel, elw,
                    elt, mw, mt, mtab, mlw, mlt, params, memory, u, work):
    """Fill ``u`` (gear, engine torque, on) by the rules of the module docstring.

    ``start_s``: the step's start time [s]; ``memory``: the ``M_ENGINE_ON`` and
    ``M_SWITCHED`` slots of :func:`ems.strategies.parallel_ecms.engine_hold` (the
    minimum on and off times).
    """
    hold = engine_hold(start_s, x[ENGINE_ON] > 0.5, params[P_MIN_ON], params[P_MIN_OFF],
                       memory)
    n_gears = shaft_w.shape[0]
    g = 0
    for i in range(n_gears):
        if shaft_w[i, k] >= params[P_SHIFT_SPEED]:
            g = i
    w = shaft_w[g, k]
    dw = shaft_dw[g, k]
    t_in = shaft_t[g, k]
    t_on = t_in + (ds[D_J_MOTOR] + ds[D_J_ENGINE]) * dw
    u[U_GEAR] = g + 1
    u[U_ENGINE_TORQUE] = 0.0
    u[U_MODE] = 0.0
    drv = work[0]
    electric = (speed[k] < params[P_V_ELECTRIC] and t_in * w < params[P_P_ELECTRIC]
                and x[SOC] > params[P_SOC_LOW])
    if t_on <= 0.0:
        # Braking or standing: the engine off, unless its minimum on time holds it on
        # (then idling, no torque, if the plant allows it).
        if hold > 0 and drive_point(w, dw, t_in, speed[k], 0.0, MODE_ON, ds, es, ew, et,
                                    efuel, elw, elt, mw, mt, mtab, mlw, mlt, drv) == 0:
            u[U_MODE] = MODE_ON
        return
    if hold < 0:
        electric = True  # the minimum off time: electric drive if the motor can
    # (The minimum on time: no electric drive; below idle speed the clutch slips.)
    if hold <= 0 and (electric or w < es[ENGINE_IDLE_SPEED]):
        # Electric drive, unless the motor cannot (a hard launch): then the engine
        # helps through the slipping clutch.
        if drive_point(w, dw, t_in, speed[k], 0.0, MODE_OFF, ds, es, ew, et, efuel, elw, elt,
                       mw, mt, mtab, mlw, mlt, drv) == 0:
            return
    err = (params[P_SOC_REF] - x[SOC]) / params[P_LPS_WIDTH]
    shift = params[P_LPS_TORQUE] * min(max(err, -1.0), 1.0)
    t_max = interp1_clamped(max(w, es[ENGINE_IDLE_SPEED]), elw, elt)
    te = min(max(t_on + shift, 0.0), t_max)
    # The motor's limit bounds the shift (charge or assist).
    limit = interp1_clamped(w, mlw, mlt)
    te = min(max(te, t_on - limit), t_on + limit)
    for attempt in range(2):
        if drive_point(w, dw, t_in, speed[k], te, MODE_ON, ds, es, ew, et, efuel, elw, elt, mw, mt,
                       mtab, mlw, mlt, drv) == 0:
            u[U_ENGINE_TORQUE] = te
            u[U_MODE] = MODE_ON
            return
        te = min(t_on, t_max)
    # Neither: electric drive (the plant flags it if the motor cannot either).


@register
class ParallelRules:
    """Rule-based P2 supervisor (``p2_rules``; module docstring).

    Parameters
    ----------
    electric_speed_mps : float
        Electric drive below this speed [m/s].
    electric_power_w : float
        ... and below this gearbox input power [W].
    soc_ref : float, optional
        SOC of the load-point shift's zero [-]; default the initial SOC.
    soc_low : float, optional
        No electric drive below this SOC [-]; default soc_ref - 0.1.
    lps_torque_nm : float
        Largest load-point shift [N m].
    lps_width : float
        SOC error of the largest shift [-].
    shift_speed_rad_s : float
        Shift schedule: least gearbox input speed of the gear chosen [rad/s].
    """

    name = "p2_rules"
    #: Its decision in the P2 loop (:func:`ems.simulate_parallel.run_parallel_steps`).
    p2_code = 1
    applies_to = ("parallel",)
    PARAMETERS = (
        Param("electric_speed_mps", "float", "m/s", "electric drive below this speed", 6.0,
              0.0),
        Param("electric_power_w", "float", "W", "... and below this gearbox input power",
              4000.0, 0.0),
        Param("soc_ref", "float", "-", "SOC of no load-point shift (default the initial SOC)",
              None, 0.0, 1.0),
        Param("soc_low", "float", "-", "no electric drive below this SOC (default soc_ref - "
              "0.1)", None, 0.0, 1.0),
        Param("lps_torque_nm", "float", "N m", "largest load-point shift", 30.0, 0.0),
        Param("lps_width", "float", "-", "SOC error of the largest shift", 0.1, 0.0, 1.0,
              low_open=True),
        Param("shift_speed_rad_s", "float", "rad/s", "shift schedule: least gearbox input "
              "speed of the gear chosen", 130.0, 0.0),
        Param("min_on_s", "float", "s", "engine's minimum on time (0: none)", 0.0, 0.0),
        Param("min_off_s", "float", "s", "engine's minimum off time (0: none)", 0.0, 0.0),
    )

    def __init__(self, electric_speed_mps=6.0, electric_power_w=4000.0, soc_ref=None,
                 soc_low=None, lps_torque_nm=30.0, lps_width=0.1, shift_speed_rad_s=130.0,
                 min_on_s=0.0, min_off_s=0.0):
        from ems.errors import EmsInputError
        for name, value in (("electric_speed_mps", electric_speed_mps),
                            ("electric_power_w", electric_power_w),
                            ("lps_torque_nm", lps_torque_nm),
                            ("shift_speed_rad_s", shift_speed_rad_s)):
            if not value >= 0:
                raise EmsInputError(f"{name} must be >= 0, got {value}", parameter=name)
        if not lps_width > 0:
            raise EmsInputError(f"lps_width must be > 0, got {lps_width}", parameter="lps_width")
        self.electric_speed_mps = float(electric_speed_mps)
        self.electric_power_w = float(electric_power_w)
        self.soc_ref = soc_ref
        self.soc_low = soc_low
        self.lps_torque_nm = float(lps_torque_nm)
        self.lps_width = float(lps_width)
        self.shift_speed_rad_s = float(shift_speed_rad_s)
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
        p[P_SOC_LOW] = ref - 0.1 if self.soc_low is None else float(self.soc_low)
        p[P_LPS_TORQUE] = self.lps_torque_nm
        p[P_LPS_WIDTH] = self.lps_width
        p[P_SHIFT_SPEED] = self.shift_speed_rad_s
        p[P_MIN_ON] = self.min_on_s
        p[P_MIN_OFF] = self.min_off_s
        self.memory[:] = 0.0
        self.memory[M_ENGINE_ON] = plant.initial_state(initial_soc)[ENGINE_ON]
        self.memory[M_SWITCHED] = -np.inf
