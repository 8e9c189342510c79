"""The packed plant tables: their one layout, slot names and named views.

The compiled plant step (:func:`ems.powertrains.plant.plant_step`) receives
every table of a vehicle in one float array ``pack`` with offsets ``offs``
and shapes ``shp`` (numba counts a reference for every array a compiled
function receives in a tuple; at thirty arrays per step that cost more than
the physics), plus a short code array ``dc``. This module is the only place
that knows where anything sits in them:

* :data:`TABLES`: the packed tables in order, and a ``T_*`` index for each;
  :func:`table` and :func:`matrix` are the named views
  (``table(pack, offs, T_LINE_POWER_W)``);
* the slots inside the scalar tables: ``BATTERY_*`` (battery parameters,
  :meth:`ems.components.battery.BatteryParams.packed`), ``GENSET_*``
  (genset drive, :meth:`ems.components.engine.Genset.packed`), ``ENGINE_*``
  (:meth:`ems.components.engine.EngineMap.packed`), ``FUEL_CELL_*``;
* the slots of ``dc`` (``DC_*``) and of the component kernels' output rows
  (``BATTERY_OUT_*``, ``GENSET_OUT_*``);
* the DP's battery bounds (``BOUND_*``, :func:`dp_bounds`);
* the drivetrain chain's scalars and output row (``BODY_*``, ``DRIVE_*``,
  ``DRIVE_OUT_*``: :mod:`ems.powertrains.drivetrain`);
* the slots of the control vectors: the series and fuel-cell plants'
  ``u`` (``CONTROL_*``: mode, then power or speed, keep-on flag or torque,
  named per mode), the parallel plant's (``PARALLEL_CONTROL_*``), and the
  forward model's packed driver (``DRIVER_*``);
* :class:`ApuKind` and :class:`ConverterMode`: the codes behind ``dc``;
  :class:`ApuMode` and :class:`ParallelMode`: the mode slot of a control.
  Compiled code compares the plain integers (``APU_GENSET``,
  ``CONVERTER_ABSENT``, ``APU_MODE_AT_POWER``, ...), which numba freezes as
  constants; Python code uses the enums.

A module that needs a slot imports its name from here; nothing outside
indexes a packed array by number. ``tests/unit/test_layout.py`` checks that
every name list matches its constants and that the tables a vehicle packs
have the lengths named here.

This module imports nothing from ems, so that components, plant and the
other compiled modules can all depend on it.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit


class ApuKind(IntEnum):
    """What feeds the DC bus besides the battery (``dc[DC_APU_KIND]``)."""

    NONE = 0
    GENSET = 1
    FUEL_CELL = 2


class ApuMode(IntEnum):
    """What the control tells the APU (``u[CONTROL_MODE]``; slots :data:`CONTROL_SLOTS`).

    ``OFF``: APU off; ``AT_POWER``: APU at the electrical power
    ``u[CONTROL_POWER]`` [W] (a genset on its optimal operating line, a fuel
    cell at that net system power; ``u[CONTROL_KEEP_ON]`` = 1 keeps a fuel
    cell on at its idle power when the power is 0); ``AT_POINT``: genset at
    speed ``u[CONTROL_SPEED]`` [rad/s] and generator torque
    ``u[CONTROL_TORQUE]`` [N m].
    """

    OFF = 0
    AT_POWER = 1
    AT_POINT = 2


class ParallelMode(IntEnum):
    """The parallel (P2) plant's mode (``u[PARALLEL_CONTROL_MODE]``).

    ``OFF``: engine off, clutch open (electric drive); ``ON``: engine on,
    clutch closed; ``NO_REGEN``: engine off and no regeneration (a braking
    step's friction brakes take all: what a full battery needs).
    """

    OFF = 0
    ON = 1
    NO_REGEN = 2


class ConverterMode(IntEnum):
    """The fuel cell's DC/DC converter (``dc[DC_CONVERTER_MODE]``).

    ``IDEAL``: an ideal buck-boost converter; ``STEP_UP_BYPASS``: a step-up
    converter, bypassed (stack tied to the battery) when the battery voltage
    is below the stack's; ``ABSENT``: no converter, the stack is always tied.
    """

    IDEAL = 0
    STEP_UP_BYPASS = 1
    ABSENT = 2


# Plain integers for compiled code (numba freezes module globals as constants).
APU_NONE = int(ApuKind.NONE)
APU_GENSET = int(ApuKind.GENSET)
APU_FUEL_CELL = int(ApuKind.FUEL_CELL)
CONVERTER_IDEAL = int(ConverterMode.IDEAL)
CONVERTER_STEP_UP_BYPASS = int(ConverterMode.STEP_UP_BYPASS)
CONVERTER_ABSENT = int(ConverterMode.ABSENT)
APU_MODE_OFF = int(ApuMode.OFF)
APU_MODE_AT_POWER = int(ApuMode.AT_POWER)
APU_MODE_AT_POINT = int(ApuMode.AT_POINT)
PARALLEL_MODE_OFF = int(ParallelMode.OFF)
PARALLEL_MODE_ON = int(ParallelMode.ON)
PARALLEL_MODE_NO_REGEN = int(ParallelMode.NO_REGEN)

#: Slots of the series and fuel-cell plants' control ``u`` (the argument of
#: ``plant_step``): the APU mode (:class:`ApuMode`), then two slots whose
#: meaning depends on the mode:
#:
#: * ``CONTROL_POWER_OR_SPEED``: the APU electrical power [W] at
#:   ``AT_POWER`` (name it ``CONTROL_POWER``), the genset speed [rad/s] at
#:   ``AT_POINT`` (``CONTROL_SPEED``);
#: * ``CONTROL_KEEP_ON_OR_TORQUE``: 1 keeps a fuel cell on at idle at
#:   ``AT_POWER`` (``CONTROL_KEEP_ON``), the generator torque [N m] at
#:   ``AT_POINT`` (``CONTROL_TORQUE``).
#:
#: Code that copies or clears a control whatever its mode uses the two-meaning
#: names; code that reads one mode uses that mode's name.
CONTROL_SLOTS = ("apu_mode", "power_w_or_speed_rad_s", "keep_on_or_torque_nm")
CONTROL_MODE, CONTROL_POWER_OR_SPEED, CONTROL_KEEP_ON_OR_TORQUE = range(3)
N_CONTROL = len(CONTROL_SLOTS)
CONTROL_POWER = CONTROL_SPEED = CONTROL_POWER_OR_SPEED
CONTROL_KEEP_ON = CONTROL_TORQUE = CONTROL_KEEP_ON_OR_TORQUE

#: Slots of the parallel (P2) plant's control (``parallel_step``): gear
#: (1-based), engine torque [N m], mode (:class:`ParallelMode`).
PARALLEL_CONTROL_SLOTS = ("gear", "engine_torque_nm", "mode")
PARALLEL_CONTROL_GEAR, PARALLEL_CONTROL_ENGINE_TORQUE, PARALLEL_CONTROL_MODE = range(3)
N_PARALLEL_CONTROL = len(PARALLEL_CONTROL_SLOTS)

#: The forward model's packed driver (``ems.forward.params.pack_driver``):
#: 1 for the perfect driver (speed imposed), proportional gain [1/s],
#: integral gain [1/s^2], feed-forward gain [-], brake force limit [N],
#: integral limit [m].
DRIVER_SLOTS = ("perfect", "kp_per_s", "ki_per_s2", "feedforward_gain", "max_brake_force_n",
                "integral_limit_m")
(DRIVER_PERFECT, DRIVER_KP, DRIVER_KI, DRIVER_FEEDFORWARD, DRIVER_BRAKE_FORCE,
 DRIVER_INTEGRAL_LIMIT) = range(6)
N_DRIVER = len(DRIVER_SLOTS)

#: Rows of the plant step's scratch ``work`` (``plant_step(..., work)``): the APU's
#: operating point, the battery step's outputs (``BATTERY_OUT_*``); with
#: ``N_WORK_MEMO_ROWS`` rows, two more memoise the tied (bypassed) fuel-cell point:
#: its key and result (``WORK_TIED_*`` columns) and the battery outputs found there.
WORK_ROWS = ("apu_point", "battery_out", "tied_point", "tied_battery_out")
WORK_APU, WORK_BATTERY, WORK_TIED, WORK_TIED_BATTERY = range(4)
N_WORK_ROWS = 2
N_WORK_MEMO_ROWS = 4
N_WORK_COLUMNS = 8
#: Columns of the row ``WORK_TIED``: the demand [W], SOC [-], RC voltage [V],
#: temperature [K] and step [s] it was found for, then the stack current density
#: [A/cm^2], net power [W] and battery code found.
WORK_TIED_SLOTS = ("bus_power_w", "soc", "v_rc_v", "temperature_k", "dt_s",
                   "current_density_a_per_cm2", "net_power_w", "battery_code")
(WORK_TIED_P_BUS, WORK_TIED_SOC, WORK_TIED_V_RC, WORK_TIED_TEMP, WORK_TIED_DT,
 WORK_TIED_CURRENT_DENSITY, WORK_TIED_NET_POWER, WORK_TIED_CODE) = range(8)

#: The forward loop's APU-dynamics additions to a fine step (``extra`` of
#: ``ems.forward.loop``): start-up fuel power [W], the genset's inertia fuel
#: power [W], 1 while the APU starts (counted on).
APU_EXTRA_SLOTS = ("start_fuel_w", "inertia_fuel_w", "starting")
APU_EXTRA_START_FUEL, APU_EXTRA_INERTIA_FUEL, APU_EXTRA_STARTING = range(3)
N_APU_EXTRA = len(APU_EXTRA_SLOTS)

#: The state of the reference forward model's ODE (``ems.forward.ivp``, ``solve_ivp``):
#: speed [m/s], integral of the speed error [m], the plant's SOC [-], RC voltage [V]
#: and temperature [K], then the integrals fuel [kg], bus energy [J], distance [m]
#: and squared speed error [m^2/s].
IVP_SLOTS = ("speed_mps", "speed_error_integral_m", "soc", "v_rc_v", "temperature_k",
             "fuel_kg", "bus_energy_j", "distance_m", "speed_error_squared_m2_per_s")
(IVP_SPEED, IVP_ERROR_INTEGRAL, IVP_SOC, IVP_V_RC, IVP_TEMP, IVP_FUEL, IVP_BUS_ENERGY,
 IVP_DISTANCE, IVP_ERROR_SQUARED) = range(9)
N_IVP = len(IVP_SLOTS)

#: Slots of the code array ``dc``: APU kind, DC/DC efficiency [-], converter
#: mode, fuel lower heating value [J/kg].
DC_SLOTS = ("apu_kind", "dcdc_efficiency", "converter_mode", "fuel_lhv_j_per_kg")
DC_APU_KIND, DC_EFFICIENCY, DC_CONVERTER_MODE, DC_FUEL_LHV = range(4)
N_DC = len(DC_SLOTS)

#: The packed tables, in the order of ``pack``: battery (5), genset drive,
#: generator and engine (12, the arguments of ``genset_point``), genset
#: optimal operating line (4), fuel-cell system (9).
TABLES = (
    "battery_scalars", "battery_soc_grid", "battery_ocv_v", "battery_r_discharge_ohm",
    "battery_r_charge_ohm",
    "genset_scalars", "generator_speed_grid_rad_s", "generator_torque_grid_nm",
    "generator_table", "generator_limit_speed_rad_s", "generator_limit_torque_nm",
    "engine_scalars", "engine_speed_grid_rad_s", "engine_torque_grid_nm",
    "engine_fuel_rate_kg_s", "engine_limit_speed_rad_s", "engine_limit_torque_nm",
    "line_power_w", "line_fuel_power_w", "line_speed_rad_s", "line_torque_nm",
    "fuel_cell_net_power_w", "fuel_cell_hydrogen_kg_s", "fuel_cell_stack_voltage_v",
    "fuel_cell_stack_current_a", "fuel_cell_bop_power_w", "fuel_cell_current_density_a_m2",
    "fuel_cell_cell_voltage_v", "fuel_cell_scalars", "fuel_cell_hydrogen_per_ampere",
)
(T_BATTERY_SCALARS, T_BATTERY_SOC_GRID, T_BATTERY_OCV, T_BATTERY_R_DISCHARGE,
 T_BATTERY_R_CHARGE,
 T_GENSET_SCALARS, T_GENERATOR_SPEED_GRID, T_GENERATOR_TORQUE_GRID, T_GENERATOR_TABLE,
 T_GENERATOR_LIMIT_SPEED, T_GENERATOR_LIMIT_TORQUE,
 T_ENGINE_SCALARS, T_ENGINE_SPEED_GRID, T_ENGINE_TORQUE_GRID, T_ENGINE_FUEL,
 T_ENGINE_LIMIT_SPEED, T_ENGINE_LIMIT_TORQUE,
 T_LINE_POWER_W, T_LINE_FUEL_POWER_W, T_LINE_SPEED, T_LINE_TORQUE,
 T_FC_NET_POWER_W, T_FC_HYDROGEN_KG_S, T_FC_STACK_VOLTAGE, T_FC_STACK_CURRENT, T_FC_BOP_POWER_W,
 T_FC_CURRENT_DENSITY, T_FC_CELL_VOLTAGE, T_FC_SCALARS, T_FC_HYDROGEN_PER_AMPERE) = range(30)
N_TABLES = len(TABLES)
#: The groups of :data:`TABLES`: (first index, number of tables).
GROUPS = {"battery": (T_BATTERY_SCALARS, 5), "genset": (T_GENSET_SCALARS, 12),
          "line": (T_LINE_POWER_W, 4), "fuel_cell": (T_FC_NET_POWER_W, 9)}

#: Battery scalars (``BatteryParams.packed()[0]``).
BATTERY_SCALARS = ("level", "capacity_c", "soc_min", "soc_max", "max_discharge_current_a",
                   "max_charge_current_a", "r1_ohm", "c1_f", "heat_capacity_j_per_k",
                   "thermal_conductance_w_per_k", "ambient_temp_k",
                   "resistance_temp_coefficient_per_k", "reference_temp_k", "min_voltage_v",
                   "max_voltage_v")
(BATTERY_LEVEL, BATTERY_CAPACITY_C, BATTERY_SOC_MIN, BATTERY_SOC_MAX, BATTERY_I_DISCHARGE_MAX,
 BATTERY_I_CHARGE_MAX, BATTERY_R1, BATTERY_C1, BATTERY_HEAT_CAPACITY, BATTERY_CONDUCTANCE,
 BATTERY_T_AMBIENT, BATTERY_BETA, BATTERY_T_REFERENCE, BATTERY_V_MIN,
 BATTERY_V_MAX) = range(15)
N_BATTERY_SCALARS = len(BATTERY_SCALARS)

#: Outputs of ``battery_step`` (its ``out`` row).
BATTERY_OUT = ("soc_next", "v_rc_next_v", "temp_next_k", "current_a", "terminal_voltage_v",
               "ocv_v", "loss_w", "heat_w")
(BATTERY_OUT_SOC, BATTERY_OUT_V_RC, BATTERY_OUT_TEMP, BATTERY_OUT_CURRENT,
 BATTERY_OUT_VOLTAGE, BATTERY_OUT_OCV, BATTERY_OUT_LOSS, BATTERY_OUT_HEAT) = range(8)
N_BATTERY_OUT = len(BATTERY_OUT)

#: Genset drive scalars (``Genset.packed()[0]``): total ratio, transmission
#: efficiency, idle loss [W], minimum output speed [rad/s], 1 when the
#: generator map is an efficiency factor, generator top speed [rad/s].
GENSET_SCALARS = ("ratio", "transmission_efficiency", "transmission_idle_loss_w",
                  "transmission_min_output_speed_rad_s", "generator_factor_map",
                  "generator_max_speed_rad_s")
(GENSET_RATIO, GENSET_EFFICIENCY, GENSET_IDLE_LOSS, GENSET_MIN_OUTPUT_SPEED, GENSET_FACTOR_MAP,
 GENSET_GENERATOR_MAX_SPEED) = range(6)
N_GENSET_SCALARS = len(GENSET_SCALARS)

#: Outputs of ``genset_point`` (its ``out`` row).
GENSET_OUT = ("electrical_power_w", "fuel_power_w", "engine_speed_rad_s", "engine_torque_nm",
              "generator_mechanical_power_w")
(GENSET_OUT_POWER, GENSET_OUT_FUEL_POWER, GENSET_OUT_ENGINE_SPEED, GENSET_OUT_ENGINE_TORQUE,
 GENSET_OUT_MECHANICAL_POWER) = range(5)
N_GENSET_OUT = len(GENSET_OUT)

#: Engine scalars (``EngineMap.packed()[0]``).
ENGINE_SCALARS = ("idle_speed_rad_s", "idle_power_w", "cutoff_torque_nm", "fuel_lhv_j_per_kg",
                  "auxiliary_power_w", "max_speed_rad_s")
(ENGINE_IDLE_SPEED, ENGINE_IDLE_POWER, ENGINE_CUTOFF_TORQUE, ENGINE_FUEL_LHV,
 ENGINE_AUXILIARY_POWER, ENGINE_MAX_SPEED) = range(6)
N_ENGINE_SCALARS = len(ENGINE_SCALARS)

#: Fuel-cell system scalars (table ``T_FC_SCALARS``).
FUEL_CELL_SCALARS = ("n_cells", "cell_area_m2", "bop_constant_w", "bop_per_ampere_w",
                     "idle_power_w", "h2_lhv_j_per_kg")
(FUEL_CELL_N_CELLS, FUEL_CELL_CELL_AREA, FUEL_CELL_BOP_CONSTANT, FUEL_CELL_BOP_PER_AMPERE,
 FUEL_CELL_IDLE_POWER, FUEL_CELL_LHV) = range(6)
N_FUEL_CELL_SCALARS = len(FUEL_CELL_SCALARS)


#: Glider scalars (:func:`ems.components.road_load.pack_body`): equivalent
#: mass [kg], aerodynamic constant 1/2 rho c_d A_f [N s^2/m^2], rolling force
#: m g c_r [N], weight m g [N], 1 for the coast-down form, its A [N], B
#: [N s/m], C [N s^2/m^2], the added force A' [N] and C' [N s^2/m^2], wheel
#: radius [m], mass [kg]. They open the drivetrain scalars below, so the
#: road-load kernel reads either array.
BODY_SCALARS = ("equivalent_mass_kg", "aero_n_per_mps2", "rolling_n", "weight_n", "coastdown",
                "coastdown_a_n", "coastdown_b_n_per_mps", "coastdown_c_n_per_mps2",
                "extra_force_n", "extra_force_per_mps2", "wheel_radius_m", "mass_kg")
(BODY_EQUIVALENT_MASS, BODY_AERO, BODY_ROLLING, BODY_WEIGHT, BODY_COASTDOWN, BODY_A, BODY_B,
 BODY_C, BODY_EXTRA_A, BODY_EXTRA_C, BODY_RADIUS, BODY_MASS) = range(12)
N_BODY_SCALARS = len(BODY_SCALARS)

#: Drivetrain scalars (:func:`ems.powertrains.drivetrain.pack_drivetrain`): the
#: body's, then transmission efficiency [-], idle loss [W], minimum output
#: speed [rad/s], shaft inertia (motor or engine) [kg m^2], regenerative
#: braking fraction [-], minimum speed [m/s] and power bound [W], 1 when the
#: motor map is a QSS power factor, machine top speed [rad/s], 1 when an engine
#: drives the wheels; its packed scalars (``ENGINE_*``) follow at
#: ``DRIVE_ENGINE_SCALARS``.
DRIVE_SCALARS = BODY_SCALARS + (
    "transmission_efficiency", "transmission_idle_loss_w", "transmission_min_output_speed_rad_s",
    "shaft_inertia_kg_m2", "regen_fraction", "regen_min_speed_mps", "regen_max_power_w",
    "machine_factor_map", "machine_max_speed_rad_s", "engine_drive")
(DRIVE_EFFICIENCY, DRIVE_IDLE_LOSS, DRIVE_MIN_OUTPUT_SPEED, DRIVE_INERTIA, DRIVE_REGEN_FRACTION,
 DRIVE_REGEN_MIN_SPEED, DRIVE_REGEN_MAX_POWER, DRIVE_FACTOR_MAP, DRIVE_MAX_SPEED,
 DRIVE_ENGINE) = range(N_BODY_SCALARS, N_BODY_SCALARS + 10)
DRIVE_ENGINE_SCALARS = len(DRIVE_SCALARS)
N_DRIVE_SCALARS = DRIVE_ENGINE_SCALARS + N_ENGINE_SCALARS

#: Outputs of ``drivetrain_point`` (its ``out`` row): wheel power [W], shaft
#: speed [rad/s] and delivered torque [N m], transmission loss, rotor power,
#: friction-brake power, machine loss, untransmitted wheel power, machine
#: electrical power [W], the torque the shaft was asked for [N m], feasibility
#: (1/0), the torque limit at that speed [N m], the tractive force [N], the
#: engine's fuel power [W].
DRIVE_OUT = ("wheel_power_w", "shaft_speed_rad_s", "shaft_torque_nm", "transmission_loss_w",
             "rotor_kinetic_w", "friction_brake_w", "machine_loss_w", "untransmitted_wheel_w",
             "electrical_power_w", "requested_torque_nm", "feasible", "torque_limit_nm",
             "tractive_force_n", "engine_fuel_power_w")
(DRIVE_OUT_WHEEL_POWER, DRIVE_OUT_SPEED, DRIVE_OUT_TORQUE, DRIVE_OUT_TRANSMISSION_LOSS,
 DRIVE_OUT_ROTOR, DRIVE_OUT_FRICTION, DRIVE_OUT_MACHINE_LOSS, DRIVE_OUT_UNTRANSMITTED,
 DRIVE_OUT_ELECTRICAL_POWER, DRIVE_OUT_TORQUE_REQUEST, DRIVE_OUT_FEASIBLE, DRIVE_OUT_LIMIT,
 DRIVE_OUT_FORCE, DRIVE_OUT_FUEL) = range(14)
N_DRIVE_OUT = len(DRIVE_OUT)

#: The DP's battery bounds (``DPProblem.bounds``, read by :mod:`ems.dp.kernels`):
#: capacity [C], SOC band [-], current limits (discharge, charge) [A],
#: terminal-voltage limits [V], and a spare slot (0).
DP_BOUNDS = ("capacity_c", "soc_min", "soc_max", "max_discharge_current_a",
             "max_charge_current_a", "min_voltage_v", "max_voltage_v", "spare")
(BOUND_CAPACITY_C, BOUND_SOC_MIN, BOUND_SOC_MAX, BOUND_I_DISCHARGE_MAX, BOUND_I_CHARGE_MAX,
 BOUND_V_MIN, BOUND_V_MAX, BOUND_SPARE) = range(8)
N_DP_BOUNDS = len(DP_BOUNDS)

@njit(cache=True, error_model="numpy", inline="always")
def table(pack, offs, slot):
    """The packed 1-D table ``slot`` (a ``T_*`` name), as a view."""
    return pack[offs[slot]:offs[slot + 1]]


@njit(cache=True, error_model="numpy", inline="always")
def matrix(pack, offs, shp, slot):
    """The packed 2-D table ``slot`` (a ``T_*`` name), as a view."""
    return pack[offs[slot]:offs[slot + 1]].reshape(shp[slot, 0], shp[slot, 1])


def pack_arrays(bat, gen, ool, fc):
    """All plant tables in one float array, with offsets and shapes.

    Parameters
    ----------
    bat, gen, ool, fc : sequence of ndarray
        The groups of :data:`TABLES`, in its order (5, 12, 4 and 9 arrays).

    Returns
    -------
    pack : ndarray of float
    offs : ndarray of int64, (N_TABLES + 1,)
        Table ``i`` is ``pack[offs[i]:offs[i + 1]]``.
    shp : ndarray of int64, (N_TABLES, 2)
        Its shape (a 1-D table as ``(n, 1)``).
    """
    for group, arrays in zip(GROUPS, (bat, gen, ool, fc)):
        if len(arrays) != GROUPS[group][1]:
            raise ValueError(f"the {group} tables are {GROUPS[group][1]} arrays, "
                             f"got {len(arrays)}")
    arrays = list(bat) + list(gen) + list(ool) + list(fc)
    offs = np.zeros(len(arrays) + 1, dtype=np.int64)
    shp = np.ones((len(arrays), 2), dtype=np.int64)
    for i, a in enumerate(arrays):
        offs[i + 1] = offs[i] + a.size
        shp[i] = a.shape if a.ndim == 2 else (a.size, 1)
    pack = np.concatenate([np.ascontiguousarray(a, dtype=float).ravel() for a in arrays])
    return pack, offs, shp


def dc_codes(kind: ApuKind, efficiency: float = 1.0,
             converter: ConverterMode = ConverterMode.IDEAL,
             fuel_lhv_j_per_kg: float = 1.0) -> np.ndarray:
    """The code array ``dc`` of the plant step (slots :data:`DC_SLOTS`)."""
    dc = np.empty(N_DC)
    dc[DC_APU_KIND] = int(kind)
    dc[DC_EFFICIENCY] = efficiency
    dc[DC_CONVERTER_MODE] = int(converter)
    dc[DC_FUEL_LHV] = fuel_lhv_j_per_kg
    return dc


def apu_control(mode: ApuMode = ApuMode.OFF, power_or_speed: float = 0.0,
                keep_on_or_torque: float = 0.0) -> np.ndarray:
    """A control ``u`` of the plant step (slots :data:`CONTROL_SLOTS`), for Python code.

    ``apu_control()`` is APU off; ``apu_control(ApuMode.AT_POWER, p_w, 1.0)``
    a fuel cell at ``p_w`` [W] kept on; ``apu_control(ApuMode.AT_POINT,
    speed_rad_s, torque_nm)`` a genset operating point.
    """
    u = np.zeros(N_CONTROL)
    u[CONTROL_MODE] = int(mode)
    u[CONTROL_POWER_OR_SPEED] = power_or_speed
    u[CONTROL_KEEP_ON_OR_TORQUE] = keep_on_or_torque
    return u


def named_tables(pack, offs, shp) -> dict:
    """The packed tables as a dict of views, keyed by :data:`TABLES` (for inspection)."""
    out = {}
    for i, name in enumerate(TABLES):
        view = pack[offs[i]:offs[i + 1]]
        out[name] = view.reshape(shp[i, 0], shp[i, 1]) if shp[i, 1] > 1 else view
    return out


def dp_bounds(capacity_c, soc_min, soc_max, max_discharge_current_a, max_charge_current_a,
              min_voltage_v=0.0, max_voltage_v=np.inf) -> np.ndarray:
    """The DP's battery bounds (slots :data:`DP_BOUNDS`; units there)."""
    bounds = np.zeros(N_DP_BOUNDS)
    bounds[BOUND_CAPACITY_C] = capacity_c
    bounds[BOUND_SOC_MIN] = soc_min
    bounds[BOUND_SOC_MAX] = soc_max
    bounds[BOUND_I_DISCHARGE_MAX] = max_discharge_current_a
    bounds[BOUND_I_CHARGE_MAX] = max_charge_current_a
    bounds[BOUND_V_MIN] = min_voltage_v
    bounds[BOUND_V_MAX] = max_voltage_v
    return bounds
