"""The state-and-control part of the plant: battery and APU, one compiled step.

``plant_step(x, u, p_bus, dt, *plant.arrays)`` advances the state by one
step: it is the only place where battery and APU physics meet, and it serves
the simulator, the DP (over grids of states and controls) and the tests.

State ``x``: SOC [-], RC voltage [V], battery temperature [K], APU on (0/1).
Control ``u`` (slots ``ems.layout.CONTROL_*``): the APU mode
(:class:`ems.layout.ApuMode`), then two slots named per mode:

* ``OFF`` (0): APU off;
* ``AT_POWER`` (1): APU electrical power ``u[CONTROL_POWER]`` [W] (genset on
  its optimal operating line, fuel cell: net system power);
  ``u[CONTROL_KEEP_ON]`` = 1 keeps a fuel cell on at its idle power when the
  power is 0;
* ``AT_POINT`` (2): genset at speed ``u[CONTROL_SPEED]`` [rad/s] and
  generator torque ``u[CONTROL_TORQUE]`` [N m] (supervisors that command an
  operating point, like the seed 003 latch).

The result codes name the limiting component (see :data:`CODE_TEXT`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ems.components.battery import battery_response
from ems.components.converter import bypass_operating_point
from ems.components.engine import genset_point, optimal_operating_line
from ems.components.fuel_cell import H2_LHV_J_PER_KG
from ems.components.interpolation import (clamped_place_in, interp1_clamped_at_in,
                                          interp1_clamped_in)
from ems.cycles import DriveCycle
from ems.layout import (APU_MODE_AT_POINT, APU_MODE_AT_POWER, CONTROL_KEEP_ON, CONTROL_MODE,
                        CONTROL_POWER, CONTROL_SPEED, CONTROL_TORQUE)
from ems.layout import (N_WORK_COLUMNS, N_WORK_MEMO_ROWS, N_WORK_ROWS, WORK_BATTERY,
                        WORK_TIED, WORK_TIED_BATTERY, WORK_TIED_CODE, WORK_TIED_CURRENT_DENSITY,
                        WORK_TIED_DT, WORK_TIED_NET_POWER, WORK_TIED_P_BUS, WORK_TIED_SOC,
                        WORK_TIED_TEMP, WORK_TIED_V_RC)
from ems.layout import (APU_FUEL_CELL, APU_GENSET, APU_NONE, BATTERY_OUT_CURRENT,
                        BATTERY_OUT_LOSS, BATTERY_OUT_OCV, BATTERY_OUT_SOC, BATTERY_OUT_TEMP,
                        BATTERY_OUT_V_RC, BATTERY_OUT_VOLTAGE, CONVERTER_ABSENT,
                        CONVERTER_STEP_UP_BYPASS, DC_APU_KIND, DC_CONVERTER_MODE, DC_EFFICIENCY,
                        DC_FUEL_LHV, FUEL_CELL_BOP_CONSTANT, FUEL_CELL_BOP_PER_AMPERE,
                        FUEL_CELL_CELL_AREA, FUEL_CELL_IDLE_POWER, FUEL_CELL_N_CELLS,
                        GENSET_OUT_FUEL_POWER, GENSET_OUT_POWER, N_FUEL_CELL_SCALARS,
                        FUEL_CELL_LHV, N_GENSET_OUT, T_BATTERY_OCV, T_BATTERY_R_CHARGE,
                        T_BATTERY_R_DISCHARGE,
                        T_BATTERY_SCALARS, T_BATTERY_SOC_GRID, T_ENGINE_FUEL,
                        T_ENGINE_LIMIT_SPEED, T_ENGINE_LIMIT_TORQUE, T_ENGINE_SCALARS,
                        T_ENGINE_SPEED_GRID, T_ENGINE_TORQUE_GRID, T_FC_CELL_VOLTAGE,
                        T_FC_CURRENT_DENSITY, T_FC_HYDROGEN_KG_S, T_FC_HYDROGEN_PER_AMPERE,
                        T_FC_NET_POWER_W, T_FC_SCALARS, T_FC_STACK_CURRENT, T_FC_STACK_VOLTAGE,
                        T_GENERATOR_LIMIT_SPEED, T_GENERATOR_LIMIT_TORQUE,
                        T_GENERATOR_SPEED_GRID, T_GENERATOR_TABLE, T_GENERATOR_TORQUE_GRID,
                        T_GENSET_SCALARS, T_LINE_FUEL_POWER_W, T_LINE_POWER_W, T_LINE_SPEED,
                        T_LINE_TORQUE, ApuKind, dc_codes, matrix, pack_arrays, table)
from ems.powertrains.demand import Demand, cycle_demand
from ems.views import borrowed

SOC, V_RC, TEMP, APU_ON = range(4)
N_STATE = 4

SIGNALS = (
    "battery_power_w", "battery_current_a", "battery_voltage_v", "battery_ocv_v",
    "battery_loss_w", "apu_power_w", "apu_bus_power_w", "fuel_power_w", "fuel_rate_kg_s",
    "apu_loss_w", "dcdc_loss_w", "apu_speed_rad_s", "apu_torque_nm", "apu_on", "dcdc_bypass",
    "stack_voltage_v", "stack_current_a",
)
(S_PBATT, S_IBATT, S_UBATT, S_OCV, S_BLOSS, S_PAPU, S_PAPU_BUS, S_PFUEL, S_FUEL, S_APULOSS,
 S_DCLOSS, S_APU_SPEED, S_APU_TORQUE, S_APU_ON, S_BYPASS, S_VSTACK, S_ISTACK) = range(len(SIGNALS))
N_SIGNALS = len(SIGNALS)

APU_POWER_RANGE = 10
APU_OPERATING_LIMIT = 11
CODE_TEXT = {
    0: "feasible",
    1: "battery: power beyond its maximum",
    2: "battery: current limit",
    3: "battery: SOC outside its window",
    4: "battery: terminal voltage outside its window",
    APU_POWER_RANGE: "APU: power outside its range",
    APU_OPERATING_LIMIT: "APU: operating point beyond the engine or generator limits",
}

# The packed tables, their slots and views live in ems.layout (pack_arrays,
# table, matrix, the T_* and DC_* names); APU_NONE, APU_GENSET, APU_FUEL_CELL
# are re-exported from there.
__all__ = ["APU_FUEL_CELL", "APU_GENSET", "APU_NONE", "CODE_TEXT", "N_SIGNALS", "N_STATE",
           "SIGNALS", "Plant", "build_plant", "genset_point_packed", "pack_arrays",
           "plant_step", "plant_step_values"]


@njit(cache=True, error_model="numpy", inline="always")
def genset_point_packed(speed, torque, pack, offs, shp, out):
    """:func:`~ems.components.engine.genset_point` on the packed genset tables.

    ``out`` receives the ``GENSET_OUT_*`` slots (:mod:`ems.layout`); returns
    True when generator and engine are within their limits.
    """
    return genset_point(speed, torque, table(pack, offs, T_GENSET_SCALARS),
                        table(pack, offs, T_GENERATOR_SPEED_GRID),
                        table(pack, offs, T_GENERATOR_TORQUE_GRID),
                        matrix(pack, offs, shp, T_GENERATOR_TABLE),
                        table(pack, offs, T_GENERATOR_LIMIT_SPEED),
                        table(pack, offs, T_GENERATOR_LIMIT_TORQUE),
                        table(pack, offs, T_ENGINE_SCALARS),
                        table(pack, offs, T_ENGINE_SPEED_GRID),
                        table(pack, offs, T_ENGINE_TORQUE_GRID),
                        matrix(pack, offs, shp, T_ENGINE_FUEL),
                        table(pack, offs, T_ENGINE_LIMIT_SPEED),
                        table(pack, offs, T_ENGINE_LIMIT_TORQUE), out)


@njit(cache=True, error_model="numpy", inline="always")
def _packed_table(offs, slot):
    """Start and length of the packed table ``slot`` (read with the ``*_in`` interpolations)."""
    lo = offs[slot]
    return lo, offs[slot + 1] - lo


# The APU branches return its operating point as scalars: power [W], fuel power [W], hydrogen
# [kg/s], speed [rad/s], torque [N m], stack voltage [V] and current [A], and a code. A
# scratch row or a table view per step would each be reference-counted, which costs more
# than the physics of a step.
@njit(cache=True, error_model="numpy", inline="always")
def _genset_on_line(p_apu, pack, offs):
    """Genset at electrical power ``p_apu`` on its optimal operating line."""
    lo, n = _packed_table(offs, T_LINE_POWER_W)
    top = pack[lo + n - 1]
    # One search for the three tables of the line (they share its power grid).
    place = clamped_place_in(p_apu, pack, lo, n)
    fuel_w = interp1_clamped_at_in(place, pack, offs[T_LINE_FUEL_POWER_W], n)
    speed = interp1_clamped_at_in(place, pack, offs[T_LINE_SPEED], n)
    torque = interp1_clamped_at_in(place, pack, offs[T_LINE_TORQUE], n)
    code = APU_POWER_RANGE if p_apu > top * (1 + 1e-9) else 0
    return p_apu, fuel_w, 0.0, speed, torque, 0.0, 0.0, code


@njit(cache=True, error_model="numpy")
def _genset_at_point(speed, torque, pack, offs, shp):
    """Genset at a commanded generator speed and torque."""
    tmp = np.empty(N_GENSET_OUT)
    ok = genset_point_packed(speed, torque, pack, offs, shp, tmp)
    return (tmp[GENSET_OUT_POWER], tmp[GENSET_OUT_FUEL_POWER], 0.0, speed, torque, 0.0, 0.0,
            0 if ok else APU_OPERATING_LIMIT)


@njit(cache=True, error_model="numpy")
def _fuel_cell_at_power(p_request, pack, offs):
    """Fuel-cell system at a net power (its idle power when 0 is requested while on)."""
    p = p_request if p_request > 0.0 else pack[offs[T_FC_SCALARS] + FUEL_CELL_IDLE_POWER]
    lo, n = _packed_table(offs, T_FC_NET_POWER_W)
    top = pack[lo + n - 1]
    h2 = interp1_clamped_in(p, pack, lo, offs[T_FC_HYDROGEN_KG_S], n)
    v_stack = interp1_clamped_in(p, pack, lo, offs[T_FC_STACK_VOLTAGE], n)
    i_stack = interp1_clamped_in(p, pack, lo, offs[T_FC_STACK_CURRENT], n)
    code = APU_POWER_RANGE if (p > top * (1 + 1e-9) or p < 0.0) else 0
    return p, 0.0, h2, 0.0, 0.0, v_stack, i_stack, code


@njit(cache=True, error_model="numpy")
def _tied_fuel_cell(p_bus, soc, v_rc, temp_k, dt, pack, offs, work):
    """The bypassed fuel cell's point (stack tied to the battery): (i_dens, net, code).

    Leaves the battery outputs at that point in row ``WORK_BATTERY``; with
    ``N_WORK_MEMO_ROWS`` rows,
    ``work`` memoises the point (see :func:`plant_step`).
    """
    bout = work[WORK_BATTERY]
    memo = work.shape[0] >= N_WORK_MEMO_ROWS
    if memo and work[WORK_TIED, WORK_TIED_P_BUS] == p_bus \
            and work[WORK_TIED, WORK_TIED_SOC] == soc \
            and work[WORK_TIED, WORK_TIED_V_RC] == v_rc \
            and work[WORK_TIED, WORK_TIED_TEMP] == temp_k \
            and work[WORK_TIED, WORK_TIED_DT] == dt:
        # The tied point depends on the state and the demand only, not on
        # the control: a DP stage finds it once per state.
        bout[:] = work[WORK_TIED_BATTERY]
        return (work[WORK_TIED, WORK_TIED_CURRENT_DENSITY], work[WORK_TIED, WORK_TIED_NET_POWER],
                int(work[WORK_TIED, WORK_TIED_CODE]))
    fs = table(pack, offs, T_FC_SCALARS)
    i_dens, net, bcode = bypass_operating_point(
        p_bus, soc, v_rc, temp_k, dt, table(pack, offs, T_BATTERY_SCALARS),
        table(pack, offs, T_BATTERY_SOC_GRID), table(pack, offs, T_BATTERY_OCV),
        table(pack, offs, T_BATTERY_R_DISCHARGE), table(pack, offs, T_BATTERY_R_CHARGE),
        table(pack, offs, T_FC_CURRENT_DENSITY), table(pack, offs, T_FC_CELL_VOLTAGE),
        fs[FUEL_CELL_N_CELLS], fs[FUEL_CELL_CELL_AREA], fs[FUEL_CELL_BOP_CONSTANT],
        fs[FUEL_CELL_BOP_PER_AMPERE], bout)
    if memo:
        work[WORK_TIED, WORK_TIED_P_BUS] = p_bus
        work[WORK_TIED, WORK_TIED_SOC] = soc
        work[WORK_TIED, WORK_TIED_V_RC] = v_rc
        work[WORK_TIED, WORK_TIED_TEMP] = temp_k
        work[WORK_TIED, WORK_TIED_DT] = dt
        work[WORK_TIED, WORK_TIED_CURRENT_DENSITY] = i_dens
        work[WORK_TIED, WORK_TIED_NET_POWER] = net
        work[WORK_TIED, WORK_TIED_CODE] = bcode
        work[WORK_TIED_BATTERY] = bout
    return i_dens, net, bcode


@njit(cache=True, error_model="numpy", inline="always")
def plant_step_values(x, u, p_bus, dt, pack, offs, shp, dc, x_next, work):
    """:func:`plant_step` without its signal row: returns the code and the signals as scalars.

    Writes ``x_next``; returns ``(code, signals)``, ``signals`` a tuple in
    :data:`SIGNALS` order (the same values, bit for bit, as ``plant_step``
    writes). Inlined into a compiled loop that reads a few signals (the
    batched summaries), the others are never stored. ``work``: as for
    :func:`plant_step` (its rows serve the tied fuel cell only).
    """
    pack = borrowed(pack)
    offs = borrowed(offs)
    kind = int(dc[DC_APU_KIND])
    mode = int(u[CONTROL_MODE])
    p_apu = fuel_w = fuel_kg_s = speed = torque = v_stack = i_stack = 0.0
    code = 0
    on = 0.0
    # Genset or fuel-cell points at a commanded point live in their own functions: kept out
    # of line, they cost nothing on the many steps with the APU off.
    if kind == APU_GENSET and mode == APU_MODE_AT_POWER and u[CONTROL_POWER] > 0.0:
        p_apu, fuel_w, fuel_kg_s, speed, torque, v_stack, i_stack, code = _genset_on_line(
            u[CONTROL_POWER], pack, offs)
        on = 1.0
    elif kind == APU_GENSET and mode == APU_MODE_AT_POINT and u[CONTROL_SPEED] > 0.0:
        p_apu, fuel_w, fuel_kg_s, speed, torque, v_stack, i_stack, code = _genset_at_point(
            u[CONTROL_SPEED], u[CONTROL_TORQUE], pack, offs, shp)
        on = 1.0
    elif kind == APU_FUEL_CELL and mode == APU_MODE_AT_POWER and (
            u[CONTROL_POWER] > 0.0 or u[CONTROL_KEEP_ON] > 0.5):
        p_apu, fuel_w, fuel_kg_s, speed, torque, v_stack, i_stack, code = _fuel_cell_at_power(
            u[CONTROL_POWER], pack, offs)
        on = 1.0
    dc_loss = 0.0
    if kind == APU_GENSET:
        fuel_kg_s = fuel_w / dc[DC_FUEL_LHV]
        bus_in = p_apu
    elif kind == APU_FUEL_CELL:
        fuel_w = fuel_kg_s * H2_LHV_J_PER_KG
        bus_in = dc[DC_EFFICIENCY] * p_apu
        dc_loss = p_apu - bus_in
    else:
        fuel_w = 0.0
        fuel_kg_s = 0.0
        bus_in = 0.0
    bypass = 0.0
    p_batt = p_bus - bus_in
    soc = x[SOC]
    lo, n = _packed_table(offs, T_BATTERY_SOC_GRID)
    e = interp1_clamped_in(soc, pack, lo, offs[T_BATTERY_OCV], n)
    r0 = interp1_clamped_in(soc, pack, lo, offs[T_BATTERY_R_DISCHARGE], n) if p_batt >= 0.0 \
        else interp1_clamped_in(soc, pack, lo, offs[T_BATTERY_R_CHARGE], n)
    bcode, soc_next, v_next, t_next, current, voltage, loss, _heat = battery_response(
        p_batt, soc, x[V_RC], x[TEMP], dt, e, r0, pack, offs[T_BATTERY_SCALARS])
    converter = int(dc[DC_CONVERTER_MODE])
    if kind == APU_FUEL_CELL and on > 0.0 and (
            converter == CONVERTER_ABSENT or (converter == CONVERTER_STEP_UP_BYPASS
                                              and voltage < v_stack)):
        # No converter, or a step-up converter bypassed: the stack is tied
        # to the battery.
        i_dens, net, bcode = _tied_fuel_cell(p_bus, soc, x[V_RC], x[TEMP], dt, pack, offs,
                                             work)
        bout = work[WORK_BATTERY]
        soc_next, v_next, t_next = (bout[BATTERY_OUT_SOC], bout[BATTERY_OUT_V_RC],
                                    bout[BATTERY_OUT_TEMP])
        current, voltage = bout[BATTERY_OUT_CURRENT], bout[BATTERY_OUT_VOLTAGE]
        e, loss = bout[BATTERY_OUT_OCV], bout[BATTERY_OUT_LOSS]
        bypass = 1.0
        p_apu = net
        bus_in = net
        dc_loss = 0.0
        i_stack = i_dens * pack[offs[T_FC_SCALARS] + FUEL_CELL_CELL_AREA]
        v_stack = voltage
        fuel_kg_s = pack[offs[T_FC_HYDROGEN_PER_AMPERE]] * i_stack
        fuel_w = fuel_kg_s * H2_LHV_J_PER_KG
        p_batt = p_bus - bus_in
    if code == 0:
        code = bcode
    x_next[SOC] = soc_next
    x_next[V_RC] = v_next
    x_next[TEMP] = t_next
    x_next[APU_ON] = on
    return code, (p_batt, current, voltage, e, loss, p_apu, bus_in, fuel_w, fuel_kg_s,
                  fuel_w - p_apu if on > 0.0 else 0.0, dc_loss, speed, torque, on, bypass,
                  v_stack, i_stack)


@njit(cache=True, error_model="numpy")
def plant_step(x, u, p_bus, dt, pack, offs, shp, dc, sig, x_next, work=None):
    """Advance battery and APU by one step; fill ``sig`` and ``x_next``; return a code.

    Parameters
    ----------
    x : ndarray (4,)
        State at the start of the step.
    u : ndarray (N_CONTROL,)
        Control (slots ``ems.layout.CONTROL_*``), see the module docstring.
    p_bus : float
        DC-bus demand of motor and auxiliaries [W].
    dt : float
        Step length [s].
    pack, offs, shp, dc : ndarray
        :attr:`Plant.arrays`: the packed tables and the APU/converter codes
        (their layout: :mod:`ems.layout`).
    sig : ndarray (N_SIGNALS,)
        Receives the signals of the step.
    x_next : ndarray (4,)
        Receives the state at the end of the step.
    work : ndarray (N_WORK_ROWS or N_WORK_MEMO_ROWS, N_WORK_COLUMNS), optional
        Scratch space reused across steps by the compiled loops (allocating
        it on every step cost more than the physics; rows ``ems.layout.WORK_*``).
        With four rows, rows ``WORK_TIED`` and ``WORK_TIED_BATTERY`` memoise
        the tied (bypassed) fuel-cell point of the last state and demand it
        was found for, so that calls that differ only in the control (a DP
        stage) solve it once; fill row ``WORK_TIED`` with NaN before the
        first call, and use such a ``work`` with one plant only.
    """
    if work is None:
        work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    code, values = plant_step_values(x, u, p_bus, dt, pack, offs, shp, dc, x_next, work)
    for i in range(N_SIGNALS):
        sig[i] = values[i]
    return code


def _dummy_genset():
    z1 = np.zeros(2)
    z2 = np.zeros((2, 2))
    lim = np.array([0.0, 1.0])
    return (np.zeros(6), lim, lim, z2, lim, z1, np.zeros(6), lim, lim, z2, lim, z1)


@dataclass(frozen=True, eq=False)
class Plant:
    """A vehicle on a cycle: the precomputed demand and the packed step arrays.

    Attributes
    ----------
    vehicle : Vehicle
    cycle : DriveCycle
    demand : Demand
        Cycle-only part (computed once).
    arrays : tuple
        ``(pack, offs, shp, dc)`` for :func:`plant_step`.
    tables : tuple
        The same tables unpacked: ``(bat, gen, ool, fc)``.
    operating_line : OperatingLine or None
        Genset optimal operating line (series hybrids).
    fuel_cell_table : dict or None
        Fuel-cell net power table (fuel-cell hybrids).
    """

    vehicle: object
    cycle: DriveCycle
    demand: Demand
    arrays: tuple
    operating_line: object = None
    fuel_cell_table: dict | None = None
    tables: tuple = ()

    @property
    def apu_max_power_w(self) -> float:
        """Largest APU electrical power [W] (0 without an APU)."""
        if self.operating_line is not None:
            return self.operating_line.max_power_w
        if self.fuel_cell_table is not None:
            return float(self.fuel_cell_table["net_power_w"][-1])
        return 0.0

    def initial_state(self, soc=None, v_rc_v=0.0, temp_k=None) -> np.ndarray:
        """State vector at the start: SOC (default the vehicle's), RC voltage, temperature."""
        battery = self.vehicle.battery
        x = np.zeros(N_STATE)
        x[SOC] = self.vehicle.initial_soc if soc is None else soc
        x[V_RC] = v_rc_v
        x[TEMP] = (battery.ambient_temp_k if battery is not None else 298.15) \
            if temp_k is None else temp_k
        return x

    def step(self, x, u, k):
        """Python convenience: one step from state ``x`` with control ``u`` at step ``k``.

        Returns
        -------
        x_next : ndarray, signals : dict, code : int
        """
        sig = np.zeros(N_SIGNALS)
        x_next = np.zeros(N_STATE)
        code = plant_step(np.asarray(x, float), np.asarray(u, float),
                          float(self.demand.bus_power_w[k]), float(self.demand.dt_s[k]),
                          *self.arrays, sig, x_next)
        return x_next, dict(zip(SIGNALS, sig)), int(code)


_LINE_CACHE: dict = {}


def _fuel_cell_scalars(f) -> np.ndarray:
    s = np.empty(N_FUEL_CELL_SCALARS)
    s[FUEL_CELL_N_CELLS] = f.n_cells
    s[FUEL_CELL_CELL_AREA] = f.cell_area_m2
    s[FUEL_CELL_BOP_CONSTANT] = f.bop_constant_w
    s[FUEL_CELL_BOP_PER_AMPERE] = f.bop_per_ampere_w
    s[FUEL_CELL_IDLE_POWER] = f.idle_power_w
    s[FUEL_CELL_LHV] = H2_LHV_J_PER_KG
    return s


def build_plant(vehicle, cycle: DriveCycle) -> Plant:
    """Precompute the demand and pack the arrays of ``vehicle`` on ``cycle``."""
    demand = cycle_demand(vehicle, cycle)
    if vehicle.kind == "conventional":
        return Plant(vehicle, cycle, demand, ())
    bat = vehicle.battery.packed()
    gen = _dummy_genset()
    ool = (np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    fc = tuple(np.array([0.0, 1.0]) for _ in range(7)) + (np.zeros(N_FUEL_CELL_SCALARS),
                                                           np.zeros(1))
    dc = dc_codes(ApuKind.NONE)
    line = table = None
    if vehicle.kind == "series":
        gen = vehicle.genset.packed()
        # The line depends on the genset only; sweeps and benchmarks reuse it.
        cached = _LINE_CACHE.get(id(vehicle.genset))
        if cached is None or cached[0] is not vehicle.genset:
            cached = (vehicle.genset, optimal_operating_line(vehicle.genset))
            _LINE_CACHE[id(vehicle.genset)] = cached
        line = cached[1]
        ool = (line.power_w, line.fuel_power_w, line.speed_rad_s, line.torque_nm)
        dc = dc_codes(ApuKind.GENSET, fuel_lhv_j_per_kg=vehicle.genset.engine.fuel_lhv_j_per_kg)
    elif vehicle.kind == "fuel_cell":
        f = vehicle.fuel_cell
        table = f.operating_table()
        h2_per_ampere = float(f.hydrogen_rate_kg_s(1.0))
        fc = (table["net_power_w"], table["hydrogen_kg_s"], table["stack_voltage_v"],
              table["stack_current_a"], table["bop_power_w"], f.current_density_a_m2,
              f.cell_voltage_v,
              _fuel_cell_scalars(f), np.array([h2_per_ampere]))
        dc = dc_codes(ApuKind.FUEL_CELL, vehicle.dcdc.efficiency, vehicle.dcdc.mode,
                      H2_LHV_J_PER_KG)
    pack, offs, shp = pack_arrays(bat, gen, ool, fc)
    return Plant(vehicle, cycle, demand, (pack, offs, shp, dc), line, table, (bat, gen, ool, fc))

