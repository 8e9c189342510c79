"""Rule-based supervisors: SOC band with hysteresis, power follower, load follower, Microcab rule.

Each decision is one numba function ``*_decide(time_s, x, p_bus, u_batt,
params, memory, u)`` used by both the compiled loop and ``step``.

References
----------
Seed 003 sec. 2 (thermostatic and power-follower control, citing Lin et
al. 2003 and Sciarretta & Guzzella 2007); seed 002 sec. 4.1.2 (the Microcab
fuel-cell rule); L. Guzzella, A. Sciarretta, *Vehicle Propulsion Systems*,
3rd ed., sec. 7.2 (heuristic energy management).
"""

from __future__ import annotations

import numpy as np
from numba import njit


from ems.errors import EmsInputError
from ems.strategies.base import decision_code, register
from ems.strategies.parameters import Param
from ems.layout import APU_MODE_AT_POWER, APU_MODE_OFF, N_CONTROL
from ems.powertrains.plant import SOC
from ems.strategies.control import set_control


def _check_fraction(name, value):
    if not 0.0 <= value <= 1.0:
        raise EmsInputError(f"{name} must be in [0, 1], got {value}", parameter=name)


def _apu_power(plant, value_w, fraction):
    """A power in W, or (when only ``fraction`` is given) that share of the APU's maximum."""
    top = plant.apu_max_power_w
    return min(top, value_w) if value_w is not None else fraction * top


#: Memory slots of the SOC band and the followers: on flag, APU power [W].
M_ON, M_POWER = range(2)
#: SOC band parameters: on below, off above [-], power [W], ramp [W/s].
SB_SOC_ON, SB_SOC_OFF, SB_POWER, SB_RAMP = range(4)
#: Power follower parameters: power range [W], SOC gain [W], SOC target [-], ramp [W/s],
#: on below / off above [-], demand that switches on [W].
(PF_MIN_POWER, PF_MAX_POWER, PF_SOC_GAIN, PF_SOC_TARGET, PF_RAMP, PF_SOC_ON, PF_SOC_OFF,
 PF_ON_POWER) = range(8)
#: Microcab rule parameters (see MicrocabRule) and memory (mode, idling since [s]).
(MC_POWER, MC_VOLTAGE_LIMIT, MC_IDLE_POWER, MC_IDLE_TIMEOUT, MC_WAKE_POWER,
 MC_RESTART_VOLTAGE) = range(6)
MC_MODE, MC_IDLE_SINCE = range(2)


@njit(cache=True, error_model="numpy", inline="always")
def _ramp_to(target, step, memory, u):
    """Move the APU power (``memory[M_POWER]``) toward ``target`` by at most ``step``; set ``u``."""
    memory[M_POWER] = min(max(target, memory[M_POWER] - step), memory[M_POWER] + step)
    if memory[M_POWER] > 0.0:
        set_control(u, APU_MODE_AT_POWER, memory[M_POWER], 0.0)
    else:
        set_control(u, APU_MODE_OFF, 0.0, 0.0)


# ------------------------------------------------------------------ SOC band
@njit(cache=True, error_model="numpy")
def soc_band_decide(time_s, x, p_bus, u_batt, params, memory, u):
    """On below ``soc_on``, off above ``soc_off``; APU power ramps toward its set point.

    params: soc_on, soc_off, power [W], ramp [W/s]; memory: on flag, power.
    """
    soc = x[SOC]
    if soc < params[SB_SOC_ON]:
        memory[M_ON] = 1.0
    elif soc > params[SB_SOC_OFF]:
        memory[M_ON] = 0.0
    target = params[SB_POWER] if memory[M_ON] > 0.5 else 0.0
    _ramp_to(target, params[SB_RAMP], memory, u)


@register
class SocBand:
    """Thermostatic control with a hysteresis band (series or fuel-cell hybrids).

    Parameters
    ----------
    soc_on, soc_off : float
        APU on below ``soc_on``, off above ``soc_off`` [-].
    power_w : float, optional
        APU electrical power while on [W]; default ``power_fraction`` of
        the APU's maximum (on the genset's optimal operating line).
    power_fraction : float
        Share of the APU's maximum when ``power_w`` is not given [-].
    ramp_w_per_s : float
        Rate limit of the APU power [W/s] (inf: none).
    """

    name = "soc_band"
    applies_to = ("series", "fuel_cell")
    PARAMETERS = (
        Param("soc_on", "float", "-", "APU on below this SOC", 0.40, 0.0, 1.0),
        Param("soc_off", "float", "-", "APU off above this SOC", 0.50, 0.0, 1.0),
        Param("power_w", "float", "W", "APU electrical power while on (default: "
              "power_fraction of its maximum)", None, 0.0, low_open=True),
        Param("power_fraction", "float", "-", "share of the APU's maximum when power_w is "
              "not given", 0.5, 0.0, 1.0, low_open=True),
        Param("ramp_w_per_s", "float", "W/s", "rate limit of the APU power (inf: none)",
              float("inf"), 0.0, low_open=True, allow_inf=True),
    )
    PARAMETER_RULES = (("soc_on", "<", "soc_off"),)
    compiled_code = decision_code("soc_band_decide")

    def __init__(self, soc_on=0.40, soc_off=0.50, power_w=None, power_fraction=0.5,
                 ramp_w_per_s=float("inf")):
        if not soc_on < soc_off:
            raise EmsInputError(f"soc_on ({soc_on}) must be below soc_off ({soc_off})",
                                parameter="soc_on")
        _check_fraction("power_fraction", power_fraction)
        self.settings = (soc_on, soc_off, power_w, power_fraction, ramp_w_per_s)
        self.params = np.zeros(4)
        self.memory = np.zeros(2)

    def reset(self, plant, initial_soc):
        soc_on, soc_off, power_w, fraction, ramp = self.settings
        self.params = np.array([soc_on, soc_off, _apu_power(plant, power_w, fraction),
                                ramp if np.isfinite(ramp) else 1e30])
        self.memory = np.zeros(2)

    def step(self, obs):
        u = np.zeros(N_CONTROL)
        soc_band_decide(obs.time_s, obs.state, obs.bus_power_w, obs.battery_voltage_v,
                        self.params, self.memory, u)
        return u


# ------------------------------------------------------------ power follower
@njit(cache=True, error_model="numpy")
def follower_decide(time_s, x, p_bus, u_batt, params, memory, u):
    """APU follows the demand with an SOC correction, ramp limit and on/off hysteresis.

    params: p_min, p_max, gain [W per unit SOC], soc_target, ramp [W/s],
    soc_on, soc_off, p_on [W]; memory: on flag, power.
    """
    soc = x[SOC]
    if memory[M_ON] < 0.5 and (soc < params[PF_SOC_ON] or p_bus > params[PF_ON_POWER]):
        memory[M_ON] = 1.0
    elif memory[M_ON] > 0.5 and soc > params[PF_SOC_OFF] and p_bus < params[PF_ON_POWER]:
        memory[M_ON] = 0.0
    if memory[M_ON] > 0.5:
        target = p_bus + params[PF_SOC_GAIN] * (params[PF_SOC_TARGET] - soc)
        target = min(max(target, params[PF_MIN_POWER]), params[PF_MAX_POWER])
    else:
        target = 0.0
    _ramp_to(target, params[PF_RAMP], memory, u)


@register
class PowerFollower:
    """Power follower (series or fuel-cell hybrids).

    While on, the APU delivers the bus demand plus ``soc_gain_w`` times the
    SOC error, limited to [``min_power_w``, ``max_power_w``] and to
    ``ramp_w_per_s``. It turns on when the SOC falls below ``soc_on`` or the
    demand exceeds ``on_power_w``, off when the SOC is above ``soc_off`` and
    the demand below ``on_power_w``.

    Parameters
    ----------
    min_power_w, max_power_w : float, optional
        APU power range while on [W]; default 10 % and 100 % of its maximum.
    soc_gain_w : float
        SOC correction [W per unit of SOC error].
    soc_target, soc_on, soc_off : float
        [-]; default: the initial SOC, 0.02 below and above it.
    ramp_w_per_s : float
        Rate limit [W/s].
    on_power_w : float, optional
        Demand that switches the APU on [W]; default 30 % of its maximum.
    """

    name = "power_follower"
    applies_to = ("series", "fuel_cell")
    PARAMETERS = (
        Param("min_power_w", "float", "W", "lowest APU power while on (default 10 % of its "
              "maximum)", None, 0.0),
        Param("max_power_w", "float", "W", "highest APU power while on (default its maximum)",
              None, 0.0, low_open=True),
        Param("soc_gain_w", "float", "W", "SOC correction per unit of SOC error", 2.0e5, 0.0),
        Param("soc_target", "float", "-", "SOC the correction aims at (default the initial "
              "SOC)", None, 0.0, 1.0),
        Param("soc_on", "float", "-", "APU on below this SOC (default target - 0.02)", None,
              0.0, 1.0),
        Param("soc_off", "float", "-", "APU off above this SOC (default target + 0.02)", None,
              0.0, 1.0),
        Param("ramp_w_per_s", "float", "W/s", "rate limit of the APU power", 5000.0, 0.0,
              low_open=True, allow_inf=True),
        Param("on_power_w", "float", "W", "demand that switches the APU on (default 30 % of "
              "its maximum)", None, 0.0),
    )
    PARAMETER_RULES = (("min_power_w", "<=", "max_power_w"), ("soc_on", "<", "soc_off"))
    compiled_code = decision_code("follower_decide")

    def __init__(self, min_power_w=None, max_power_w=None, soc_gain_w=2.0e5, soc_target=None,
                 soc_on=None, soc_off=None, ramp_w_per_s=5000.0, on_power_w=None):
        self.settings = dict(min_power_w=min_power_w, max_power_w=max_power_w,
                             soc_gain_w=soc_gain_w, soc_target=soc_target, soc_on=soc_on,
                             soc_off=soc_off, ramp_w_per_s=ramp_w_per_s, on_power_w=on_power_w)
        self.params = np.zeros(8)
        self.memory = np.zeros(2)

    def reset(self, plant, initial_soc):
        s = self.settings
        top = plant.apu_max_power_w
        target = initial_soc if s["soc_target"] is None else s["soc_target"]
        soc_on = target - 0.02 if s["soc_on"] is None else s["soc_on"]
        soc_off = target + 0.02 if s["soc_off"] is None else s["soc_off"]
        if not soc_on < soc_off:
            raise EmsInputError(f"soc_on ({soc_on}) must be below soc_off ({soc_off})",
                                parameter="soc_on")
        p_min = 0.1 * top if s["min_power_w"] is None else s["min_power_w"]
        p_max = top if s["max_power_w"] is None else min(s["max_power_w"], top)
        p_on = 0.3 * top if s["on_power_w"] is None else s["on_power_w"]
        self.params = np.array([p_min, p_max, s["soc_gain_w"], target, s["ramp_w_per_s"],
                                soc_on, soc_off, p_on])
        self.memory = np.zeros(2)

    def step(self, obs):
        u = np.zeros(N_CONTROL)
        follower_decide(obs.time_s, obs.state, obs.bus_power_w, obs.battery_voltage_v,
                        self.params, self.memory, u)
        return u


@register
class LoadFollower(PowerFollower):
    """Fuel-cell load follower: the stack follows the demand within its power and ramp limits.

    A power follower with a slow ramp (the stack's, 500 W/s by default), a
    small minimum power, and a mild SOC correction; always on.
    """

    name = "load_follower"
    applies_to = ("fuel_cell",)
    PARAMETERS = (
        Param("min_power_w", "float", "W", "lowest stack power (default 10 % of its maximum)",
              None, 0.0),
        Param("max_power_w", "float", "W", "highest stack power (default its maximum)", None,
              0.0, low_open=True),
        Param("soc_gain_w", "float", "W", "SOC correction per unit of SOC error", 5.0e4, 0.0),
        Param("ramp_w_per_s", "float", "W/s", "rate limit of the stack power", 500.0, 0.0,
              low_open=True, allow_inf=True),
    )
    PARAMETER_RULES = (("min_power_w", "<=", "max_power_w"),)

    def __init__(self, min_power_w=None, max_power_w=None, soc_gain_w=5.0e4,
                 ramp_w_per_s=500.0):
        super().__init__(min_power_w=min_power_w, max_power_w=max_power_w,
                         soc_gain_w=soc_gain_w, soc_on=1.0, soc_off=1.01,
                         ramp_w_per_s=ramp_w_per_s, on_power_w=-1e30)

    def reset(self, plant, initial_soc):
        given = self.settings["min_power_w"]
        if given is None:
            self.settings["min_power_w"] = 0.05 * plant.apu_max_power_w
        try:
            super().reset(plant, initial_soc)
        finally:
            self.settings["min_power_w"] = given


# ------------------------------------------------------------- Microcab rule
@njit(cache=True, error_model="numpy")
def microcab_decide(time_s, x, p_bus, u_batt, params, memory, u):
    """Seed 002 rule: constant power until the battery voltage exceeds a limit, then idle.

    params: power [W], voltage limit [V], idle power [W], idle time-out [s],
    demand that wakes the stack [W], voltage that restarts charging [V].
    memory: mode (0 charging, 1 idling, 2 off), time idling started [s].
    """
    mode = memory[MC_MODE]
    if mode == 0.0 and u_batt > params[MC_VOLTAGE_LIMIT]:
        mode = 1.0
        memory[MC_IDLE_SINCE] = time_s
    elif mode == 1.0:
        if p_bus > params[MC_WAKE_POWER]:
            mode = 0.0
        elif time_s - memory[MC_IDLE_SINCE] >= params[MC_IDLE_TIMEOUT]:
            mode = 2.0
    elif mode == 2.0 and (p_bus > params[MC_WAKE_POWER]
                          or (u_batt > 0.0 and u_batt < params[MC_RESTART_VOLTAGE])):
        mode = 0.0
    memory[MC_MODE] = mode
    if mode == 0.0:
        set_control(u, APU_MODE_AT_POWER, params[MC_POWER], 1.0)
    elif mode == 1.0:
        set_control(u, APU_MODE_AT_POWER, params[MC_IDLE_POWER], 1.0)
    else:
        set_control(u, APU_MODE_OFF, 0.0, 0.0)


@register
class MicrocabRule:
    """The Microcab H2EV's fuel-cell rule (seed 002 sec. 4.1.2).

    "The FC stack allows a constant load to the battery pack up to the
    battery voltage rises above a specific pre-set value of 87 V. By this
    time the FC stack will power down to 300 W (as an idle mode). The FC
    stack kicks in again if a sufficient power demand is required otherwise
    it is automatically turned off after half an hour."

    Parameters
    ----------
    power_w : float
        Constant stack net power while charging [W] (3000, the rated power).
    voltage_limit_v : float
        Battery voltage that ends charging [V] (87). Note: the seed's own
        pack (22 LiFePO4 cells in series, 72 V) stays below 87 V at any SOC
        (3.5 V per cell at full charge gives 77 V), so on it the stack never
        idles: the figures of the paper are not mutually consistent.
    idle_power_w : float
        Net power while idling [W] (300).
    idle_timeout_s : float
        Idling time after which the stack turns off [s] (1800).
    wake_power_w : float
        Bus demand that brings the stack back to charging [W] (estimate:
        10 kW, "a sufficient power demand").
    restart_voltage_v : float
        Battery voltage below which an off stack restarts [V] (estimate: 0,
        never; the paper does not say).
    """

    name = "microcab"
    applies_to = ("fuel_cell",)
    PARAMETERS = (
        Param("power_w", "float", "W", "constant stack net power while charging", 3000.0, 0.0,
              low_open=True),
        Param("voltage_limit_v", "float", "V", "battery voltage that ends charging", 87.0,
              0.0, low_open=True),
        Param("idle_power_w", "float", "W", "net power while idling", 300.0, 0.0),
        Param("idle_timeout_s", "float", "s", "idling time after which the stack turns off",
              1800.0, 0.0, low_open=True),
        Param("wake_power_w", "float", "W", "bus demand that brings the stack back to "
              "charging", 10000.0, 0.0),
        Param("restart_voltage_v", "float", "V", "battery voltage below which an off stack "
              "restarts (0: never)", 0.0, 0.0),
    )
    PARAMETER_RULES = (("idle_power_w", "<=", "power_w"),
                       ("restart_voltage_v", "<", "voltage_limit_v"))
    compiled_code = decision_code("microcab_decide")

    def __init__(self, power_w=3000.0, voltage_limit_v=87.0, idle_power_w=300.0,
                 idle_timeout_s=1800.0, wake_power_w=10000.0, restart_voltage_v=0.0):
        self.params = np.array([power_w, voltage_limit_v, idle_power_w, idle_timeout_s,
                                wake_power_w, restart_voltage_v], dtype=float)
        self.memory = np.zeros(2)

    def reset(self, plant, initial_soc):
        top = plant.apu_max_power_w
        if self.params[MC_POWER] > top * (1 + 1e-9):
            raise EmsInputError(f"power_w {self.params[MC_POWER]:.0f} W is above the fuel cell's "
                                f"{top:.0f} W", parameter="power_w")
        self.memory = np.zeros(2)

    def step(self, obs):
        u = np.zeros(N_CONTROL)
        microcab_decide(obs.time_s, obs.state, obs.bus_power_w, obs.battery_voltage_v,
                        self.params, self.memory, u)
        return u
