"""Battery at three levels of detail, swapped by one key (``level``).

* ``"rint"``: open-circuit voltage OCV(SOC) behind an internal resistance
  R(SOC), with separate charge and discharge values. The QSS-Toolbox battery
  (coefficients c1..c4) is this level with linear OCV and R
  (:func:`qss_battery`).
* ``"thevenin"``: first-order Thevenin model, R0 in series with R1 || C1
  (seed 000 Fig. 6: R2 = R0, R1, C; seed 001; seed 002 eq. 12-13).
* ``"thermal"``: Thevenin plus a lumped cell temperature; the resistances
  follow R(T) = R(T_ref) exp(beta (T_ref - T)) (Arrhenius-like rise in the
  cold; seed 001's electro-thermal level).

All levels solve the terminal power exactly: with U = E - U1 - R0 I and
P = U I, I = ((E - U1) - sqrt((E - U1)^2 - 4 R0 P)) / (2 R0). A power beyond
the maximum (negative discriminant) is infeasible, as are currents beyond the
limits and SOC outside its window; nothing is clipped.

References
----------
QSS-Toolbox battery block (``ems/data/qss/README.md``); Plett, *Battery
Management Systems*, Vol. 1, Artech House 2015, ch. 2 (Thevenin model, exact
zero-order-hold update of the RC voltage); seed 002 Table 2 (cell to pack
scaling); seed 000 sec. 2.3.1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ems.components.interpolation import interp1_clamped
from ems.errors import EmsInputError
from ems.layout import (BATTERY_BETA, BATTERY_C1, BATTERY_CAPACITY_C, BATTERY_CONDUCTANCE,
                        BATTERY_HEAT_CAPACITY, BATTERY_I_CHARGE_MAX, BATTERY_I_DISCHARGE_MAX,
                        BATTERY_LEVEL, BATTERY_R1, BATTERY_SOC_MAX, BATTERY_SOC_MIN,
                        BATTERY_T_AMBIENT, BATTERY_T_REFERENCE, BATTERY_V_MAX, BATTERY_V_MIN,
                        BATTERY_OUT_CURRENT, BATTERY_OUT_HEAT, BATTERY_OUT_LOSS, BATTERY_OUT_OCV,
                        BATTERY_OUT_SOC, BATTERY_OUT_TEMP, BATTERY_OUT_V_RC, BATTERY_OUT_VOLTAGE,
                        N_BATTERY_SCALARS)

LEVELS = ("rint", "thevenin", "thermal")

# Codes returned by the step kernel.
OK = 0
POWER_BEYOND_MAXIMUM = 1
CURRENT_LIMIT = 2
SOC_WINDOW = 3
VOLTAGE_LIMIT = 4

# Layout of the packed scalar parameters (see BatteryParams.packed): ems.layout.
N_SCALARS = N_BATTERY_SCALARS


@dataclass(frozen=True, eq=False)
class BatteryParams:
    """Battery pack parameters (pack level; see :func:`pack_from_cells`).

    Attributes
    ----------
    level : str
        ``"rint"``, ``"thevenin"`` or ``"thermal"``.
    capacity_ah : float
        Rated capacity [A h].
    soc_grid : ndarray
        SOC points [-] of the OCV and resistance tables, increasing.
    ocv_v : ndarray
        Open-circuit voltage at ``soc_grid`` [V].
    r_discharge_ohm, r_charge_ohm : ndarray
        Series resistance R0 at ``soc_grid`` when discharging / charging [Ohm].
    soc_min, soc_max : float
        Allowed SOC window [-].
    max_discharge_current_a, max_charge_current_a : float
        Current limits [A] (positive numbers).
    r1_ohm, c1_f : float
        Polarisation branch (Thevenin levels) [Ohm], [F].
    heat_capacity_j_per_k : float
        Lumped heat capacity of the pack (thermal level) [J/K].
    thermal_conductance_w_per_k : float
        Heat transfer to ambient (thermal level) [W/K].
    ambient_temp_k : float
        Ambient temperature [K].
    resistance_temp_coefficient_per_k : float
        beta in R(T) = R(T_ref) exp(beta (T_ref - T)) [1/K].
    reference_temp_k : float
        Temperature at which the resistance tables hold [K].
    min_voltage_v, max_voltage_v : float
        Terminal voltage window [V]; 0 and inf mean no limit.
    hysteresis_v, hysteresis_charge_ah : float
        OCV hysteresis, Plett's one-state model: the largest offset M of the
        open-circuit voltage from the curve (below it after discharging, above
        it after charging) [V] (0: none), and the charge Q_h over which the
        offset moves (1 - 1/e) of the way to its bound [A h]. The quasi-static
        plant carries no hysteresis state (no supervisor or DP reads it): the
        measured-data replay and its generators apply it
        (:func:`ems.diagnosis.replay.with_hysteresis`), ``ems simulate`` runs
        the pack without it.
    """

    level: str
    capacity_ah: float
    soc_grid: np.ndarray
    ocv_v: np.ndarray
    r_discharge_ohm: np.ndarray
    r_charge_ohm: np.ndarray
    soc_min: float = 0.0
    soc_max: float = 1.0
    max_discharge_current_a: float = np.inf
    max_charge_current_a: float = np.inf
    r1_ohm: float = 0.0
    c1_f: float = 1.0
    heat_capacity_j_per_k: float = 1.0e5
    thermal_conductance_w_per_k: float = 10.0
    ambient_temp_k: float = 298.15
    resistance_temp_coefficient_per_k: float = 0.0
    reference_temp_k: float = 298.15
    min_voltage_v: float = 0.0
    max_voltage_v: float = np.inf
    hysteresis_v: float = 0.0
    hysteresis_charge_ah: float = 1.0
    description: str = field(default="", compare=False)

    def __post_init__(self):
        for name in ("soc_grid", "ocv_v", "r_discharge_ohm", "r_charge_ohm"):
            object.__setattr__(self, name, np.atleast_1d(np.asarray(getattr(self, name), float)))
        if self.level not in LEVELS:
            raise EmsInputError(f"battery level must be one of {', '.join(LEVELS)}, got "
                                f"{self.level!r}", parameter="battery.level")
        n = self.soc_grid.size
        for name in ("ocv_v", "r_discharge_ohm", "r_charge_ohm"):
            values = getattr(self, name)
            if values.size == 1 and n > 1:
                # One value: the same at every SOC.
                object.__setattr__(self, name, np.full(n, values[0]))
            elif values.size != n:
                raise EmsInputError(f"{name} has {getattr(self, name).size} values, soc_grid "
                                    f"{n}", parameter=f"battery.{name}")
        if n > 1 and np.any(np.diff(self.soc_grid) <= 0):
            raise EmsInputError("soc_grid must be increasing", parameter="battery.soc_grid")
        if not 0 <= self.soc_min < self.soc_max <= 1:
            raise EmsInputError(f"need 0 <= soc_min < soc_max <= 1, got {self.soc_min}, "
                                f"{self.soc_max}", parameter="battery.soc_max" if self.soc_max > 1
                                else "battery.soc_min")
        if self.capacity_ah <= 0:
            raise EmsInputError(f"capacity must be positive, got {self.capacity_ah}",
                                parameter="battery.capacity_ah")
        if not (self.hysteresis_v >= 0 and self.hysteresis_charge_ah > 0):
            raise EmsInputError(f"need hysteresis_v >= 0 and hysteresis_charge_ah > 0, got "
                                f"{self.hysteresis_v}, {self.hysteresis_charge_ah}",
                                parameter="battery.hysteresis_v" if not self.hysteresis_v >= 0
                                else "battery.hysteresis_charge_ah")
        for name in ("r_discharge_ohm", "r_charge_ohm"):
            if np.any(getattr(self, name) <= 0):
                raise EmsInputError(f"{name} must be positive (cell_{name} for a pack built "
                                    "from cells)", parameter=f"battery.{name}")

    @property
    def capacity_c(self) -> float:
        """Capacity [C] (A s)."""
        return self.capacity_ah * 3600.0

    @property
    def nominal_energy_j(self) -> float:
        """Energy between SOC 0 and 1 at open-circuit voltage [J]."""
        soc = np.linspace(0, 1, 201)
        return float(np.trapezoid(self.ocv(soc), soc) * self.capacity_c)

    def ocv(self, soc):
        """Open-circuit voltage [V] at ``soc``."""
        return np.interp(soc, self.soc_grid, self.ocv_v)

    def packed(self):
        """Arrays for the compiled kernels: (scalars, soc_grid, ocv, r_dis, r_chg)."""
        s = np.zeros(N_SCALARS)
        s[BATTERY_LEVEL] = LEVELS.index(self.level)
        s[BATTERY_CAPACITY_C] = self.capacity_c
        s[BATTERY_SOC_MIN], s[BATTERY_SOC_MAX] = self.soc_min, self.soc_max
        s[BATTERY_I_DISCHARGE_MAX] = self.max_discharge_current_a
        s[BATTERY_I_CHARGE_MAX] = self.max_charge_current_a
        s[BATTERY_R1], s[BATTERY_C1] = self.r1_ohm, self.c1_f
        s[BATTERY_HEAT_CAPACITY] = self.heat_capacity_j_per_k
        s[BATTERY_CONDUCTANCE] = self.thermal_conductance_w_per_k
        s[BATTERY_T_AMBIENT] = self.ambient_temp_k
        s[BATTERY_BETA] = self.resistance_temp_coefficient_per_k
        s[BATTERY_T_REFERENCE] = self.reference_temp_k
        s[BATTERY_V_MIN], s[BATTERY_V_MAX] = self.min_voltage_v, self.max_voltage_v
        grid = self.soc_grid if self.soc_grid.size > 1 else np.array([0.0, 1.0])
        widen = (lambda a: a if a.size > 1 else np.repeat(a, 2))
        return (s, grid, widen(self.ocv_v), widen(self.r_discharge_ohm),
                widen(self.r_charge_ohm))


def pack_from_cells(*, cells_series: int, cells_parallel: int, cell_capacity_ah: float,
                    cell_soc_grid, cell_ocv_v, cell_r_discharge_ohm, cell_r_charge_ohm=None,
                    cell_r1_ohm: float = 0.0, cell_c1_f: float = 1.0, **pack_kwargs):
    """Pack parameters from cell parameters (Ns in series, Np in parallel).

    OCV and the RC voltage scale with Ns, capacity with Np, resistances with
    Ns/Np, the capacitance with Np/Ns (seed 002 Table 2: 22s4p of 15 A h cells
    gives 60 A h; 3 mOhm cells give 16.5 mOhm, the paper's 18 mOhm pack
    includes interconnects).
    """
    ns, np_ = int(cells_series), int(cells_parallel)
    if ns < 1 or np_ < 1:
        raise EmsInputError("cells_series and cells_parallel must be >= 1",
                            parameter="battery.cells_series")
    r_chg = cell_r_discharge_ohm if cell_r_charge_ohm is None else cell_r_charge_ohm
    scale_r = ns / np_
    return BatteryParams(
        capacity_ah=cell_capacity_ah * np_,
        soc_grid=np.asarray(cell_soc_grid, float),
        ocv_v=np.asarray(cell_ocv_v, float) * ns,
        r_discharge_ohm=np.asarray(cell_r_discharge_ohm, float) * scale_r,
        r_charge_ohm=np.asarray(r_chg, float) * scale_r,
        r1_ohm=cell_r1_ohm * scale_r, c1_f=cell_c1_f / scale_r, **pack_kwargs)


def qss_battery(capacity_ah, c_e, c_l, **kwargs) -> BatteryParams:
    """The QSS-Toolbox battery as an internal-resistance model (level ``rint``).

    U_oc = c3 q + c1 and R = (c4 q + c2) / I_0 with q the relative charge
    (SOC) and I_0 the capacity in A h; E coefficients when discharging, L
    when charging (``ems/data/qss/README.md``). The toolbox requires
    c1, c3 to be equal in both sets (one OCV).

    Parameters
    ----------
    capacity_ah : float
        I_0 [A h].
    c_e, c_l : sequence of 4 float
        (c1, c2, c3, c4) for discharging and charging [V, V, V, V].
    """
    c_e, c_l = np.asarray(c_e, float), np.asarray(c_l, float)
    if c_e.shape != (4,) or c_l.shape != (4,):
        raise EmsInputError("QSS coefficients need four values (c1, c2, c3, c4)",
                            parameter="battery.qss_coefficients")
    if c_e[0] != c_l[0] or c_e[2] != c_l[2]:
        raise EmsInputError("QSS coefficients c1 and c3 must be equal for charge and "
                            "discharge (one open-circuit voltage)",
                            parameter="battery.qss_coefficients")
    soc = np.array([0.0, 1.0])
    kwargs.setdefault("level", "rint")
    return BatteryParams(capacity_ah=capacity_ah, soc_grid=soc, ocv_v=c_e[2] * soc + c_e[0],
                         r_discharge_ohm=(c_e[3] * soc + c_e[1]) / capacity_ah,
                         r_charge_ohm=(c_l[3] * soc + c_l[1]) / capacity_ah, **kwargs)


@njit(cache=True, error_model="numpy", inline="always")
def terminal_current(source_v, r0_ohm, power_w):
    """Current [A] that delivers ``power_w`` at the terminals of a source behind R0.

    Solves P = (E - R0 I) I for the physical (smaller) root,
    I = (E - sqrt(E^2 - 4 R0 P)) / (2 R0); beyond the peak power E^2 / (4 R0)
    it returns the current at the peak, E / (2 R0) (the caller flags it).
    """
    disc = source_v * source_v - 4.0 * r0_ohm * power_w
    # A product with 0.5 / R0, not a division by 2 R0: in a loop over powers at
    # one R0 (the DP's inner loop) the reciprocal is hoisted and the loop
    # vectorises around the square root.
    return (source_v - np.sqrt(max(disc, 0.0))) * (0.5 / r0_ohm)


@njit(cache=True, error_model="numpy", inline="always")
def battery_response(power_w, soc, v_rc, temp_k, dt_s, e, r0, s, s0):
    """:func:`battery_step` from the table values at ``soc``, as scalars.

    ``e`` is the open-circuit voltage [V] and ``r0`` the series resistance
    [Ohm] (discharge or charge table by the sign of ``power_w``) at the
    reference temperature; the packed scalars are ``s[s0:s0 + N_SCALARS]``
    (``s0`` = 0 for :meth:`BatteryParams.packed`'s own array). Compiled step
    loops call this with the plant's packed array, which makes no array
    view per step (each is reference-counted).

    Returns
    -------
    tuple
        code, next SOC, next RC voltage [V], next temperature [K], current
        [A], terminal voltage [V], loss [W], heat [W] (see :func:`battery_step`).
    """
    level = int(s[s0 + BATTERY_LEVEL])
    r1 = s[s0 + BATTERY_R1]
    if level == 2:
        factor = np.exp(s[s0 + BATTERY_BETA] * (s[s0 + BATTERY_T_REFERENCE] - temp_k))
        r0 *= factor
        r1 *= factor
    if level == 0:
        v_rc = 0.0
    source = e - v_rc
    current = terminal_current(source, r0, power_w)
    code = 0
    if source * source - 4.0 * r0 * power_w < 0.0:
        code = POWER_BEYOND_MAXIMUM
    voltage = source - r0 * current
    if code == 0:
        if current > s[s0 + BATTERY_I_DISCHARGE_MAX] or -current > s[s0 + BATTERY_I_CHARGE_MAX]:
            code = CURRENT_LIMIT
        elif voltage < s[s0 + BATTERY_V_MIN] or voltage > s[s0 + BATTERY_V_MAX]:
            code = VOLTAGE_LIMIT
    soc_next = soc - current * dt_s / s[s0 + BATTERY_CAPACITY_C]
    if code == 0 and (soc_next < s[s0 + BATTERY_SOC_MIN] - 1e-12
                      or soc_next > s[s0 + BATTERY_SOC_MAX] + 1e-12):
        code = SOC_WINDOW
    loss = (e - voltage) * current
    v_next = 0.0
    if level >= 1:
        tau = r1 * s[s0 + BATTERY_C1]
        decay = np.exp(-dt_s / tau) if tau > 0.0 else 0.0
        v_next = v_rc * decay + r1 * current * (1.0 - decay)
    t_next = temp_k
    if level == 2:
        heat = r0 * current * current + v_rc * current
        t_next = temp_k + dt_s * (heat - s[s0 + BATTERY_CONDUCTANCE]
                                  * (temp_k - s[s0 + BATTERY_T_AMBIENT])) \
            / s[s0 + BATTERY_HEAT_CAPACITY]
    return (code, soc_next, v_next, t_next, current, voltage, loss,
            r0 * current * current + v_rc * current)


@njit(cache=True, error_model="numpy", inline="always")
def battery_step(power_w, soc, v_rc, temp_k, dt_s, s, soc_grid, ocv, r_dis, r_chg, out):
    """One step of the battery at terminal power ``power_w`` (positive = discharge).

    Parameters
    ----------
    power_w : float
        Terminal power [W].
    soc, v_rc, temp_k : float
        State at the start of the step: SOC [-], RC voltage [V], temperature [K].
    dt_s : float
        Step length [s].
    s, soc_grid, ocv, r_dis, r_chg : ndarray
        :meth:`BatteryParams.packed`.
    out : ndarray, length >= 8
        Filled with: next SOC, next RC voltage, next temperature, current [A],
        terminal voltage [V], open-circuit voltage [V], loss [W] (resistive
        and polarisation: E I - U I), heat [W].

    Returns
    -------
    int
        0 if feasible, else a code: 1 power beyond the maximum, 2 current
        limit, 3 SOC window, 4 voltage window.
    """
    e = interp1_clamped(soc, soc_grid, ocv)
    r0 = interp1_clamped(soc, soc_grid, r_dis) if power_w >= 0.0 else \
        interp1_clamped(soc, soc_grid, r_chg)
    code, soc_next, v_next, t_next, current, voltage, loss, heat = battery_response(
        power_w, soc, v_rc, temp_k, dt_s, e, r0, s, 0)
    out[BATTERY_OUT_SOC] = soc_next
    out[BATTERY_OUT_V_RC] = v_next
    out[BATTERY_OUT_TEMP] = t_next
    out[BATTERY_OUT_CURRENT] = current
    out[BATTERY_OUT_VOLTAGE] = voltage
    out[BATTERY_OUT_OCV] = e
    out[BATTERY_OUT_LOSS] = loss
    out[BATTERY_OUT_HEAT] = heat
    return code


@njit(cache=True, error_model="numpy", inline="always")
def battery_max_discharge_power_w(soc, v_rc, temp_k, s, soc_grid, ocv, r_dis):
    """Largest terminal power the battery can deliver now [W] (current and voltage limits)."""
    e = interp1_clamped(soc, soc_grid, ocv)
    r0 = interp1_clamped(soc, soc_grid, r_dis)
    if int(s[BATTERY_LEVEL]) == 2:
        r0 *= np.exp(s[BATTERY_BETA] * (s[BATTERY_T_REFERENCE] - temp_k))
    source = e - (v_rc if int(s[BATTERY_LEVEL]) >= 1 else 0.0)
    i_peak = source / (2.0 * r0)
    i = min(i_peak, s[BATTERY_I_DISCHARGE_MAX])
    if s[BATTERY_V_MIN] > 0.0:
        i = min(i, (source - s[BATTERY_V_MIN]) / r0)
    return i * (source - r0 * i)
