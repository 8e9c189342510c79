"""Parallel (P2) hybrid plant: engine -> clutch -> motor on the gearbox input shaft -> gearbox.

The same split as the series plant (:mod:`ems.powertrains.plant`):

* the cycle-only part, :func:`parallel_demand`, computed once and vectorised:
  wheel speed and torque (:mod:`ems.components.road_load`), then for every
  gear the gearbox input speed, acceleration and torque and the gearbox loss
  (:func:`ems.components.transmission.input_side`);
* the state/control part, :func:`parallel_step`, one compiled point function:
  the control ``u = (gear, engine torque [N m], mode)`` gives the motor
  torque from the torque balance of the input shaft, the engine's fuel power
  from its map (:func:`ems.components.engine.delivering_fuel_power_w`), the
  motor's electrical power from its map
  (:func:`ems.components.electric_machine.machine_point_w`) and the battery
  step (:func:`ems.components.battery.battery_step`).

Torque balance of the input shaft (clutch closed when the engine is on):

    T_e + T_m = T_in + (J_m + on * J_e) dw_in

with T_in the gearbox input torque (QSS manual gearbox, traction or braking).
With the engine off the clutch is open and the engine stands (electric
drive). Modes (``u[U_MODE]``, :data:`MODE_OFF`, :data:`MODE_ON`, :data:`MODE_NO_REGEN`):
engine off, engine on, engine off without regeneration (braking on the
friction brakes alone: what a full battery needs). Braking (T_in + J dw_in < 0):
the motor recovers what the regenerative-braking rules allow
(:class:`ems.powertrains.vehicle.RegenerativeBraking`:
share, minimum speed, power cap, and its own torque limit), the friction
brakes take the rest. A closed clutch needs the input shaft between the
engine's idle and top speeds; below idle speed the clutch slips while
the engine drives (launch): the engine turns at idle speed, passes its torque
on, and the slip power T_e (w_idle - w_in) is lost in the clutch (as the
conventional kind's torque converter, :mod:`ems.powertrains.demand`). The
engine torque is >= 0 (no engine braking: at torque below the cut-off the
engine is in fuel cut-off, as the QSS block).

Every limit returns a code that names the component (:data:`CODE_TEXT`); the
battery codes are the battery kernel's own (1-4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ems.components.auxiliaries import auxiliary_power_w
from ems.components.battery import battery_step
from ems.components.electric_machine import FACTOR, machine_point_w
from ems.components.engine import delivering_fuel_power_w, engine_feasible
from ems.components.interpolation import interp1_clamped
from ems.components.road_load import interval_kinematics, wheel_quantities
from ems.components.transmission import input_side
from ems.cycles import DriveCycle
from ems.errors import EmsInputError
from ems.views import borrowed, keep_alive
from ems.layout import (BATTERY_OUT_CURRENT, BATTERY_OUT_LOSS, BATTERY_OUT_OCV, BATTERY_OUT_SOC,
                        BATTERY_OUT_TEMP, BATTERY_OUT_V_RC, BATTERY_OUT_VOLTAGE,
                        ENGINE_CUTOFF_TORQUE, ENGINE_FUEL_LHV, ENGINE_IDLE_SPEED,
                        ENGINE_MAX_SPEED, N_BATTERY_OUT, N_PARALLEL_CONTROL,
                        PARALLEL_CONTROL_ENGINE_TORQUE, PARALLEL_CONTROL_GEAR,
                        PARALLEL_CONTROL_MODE, PARALLEL_MODE_NO_REGEN, PARALLEL_MODE_OFF,
                        PARALLEL_MODE_ON)

# ------------------------------------------------------------------ slots
#: Scalars of the drive (``ParallelPlant.drive_scalars``).
DRIVE_SCALARS = ("engine_inertia_kg_m2", "motor_inertia_kg_m2", "regen_fraction",
                 "regen_min_speed_mps", "regen_max_power_w", "motor_factor_map",
                 "motor_max_speed_rad_s")
(D_J_ENGINE, D_J_MOTOR, D_REGEN_FRACTION, D_REGEN_MIN_SPEED, D_REGEN_MAX_POWER, D_MOTOR_FACTOR,
 D_MOTOR_MAX_SPEED) = range(7)
N_DRIVE_SCALARS = len(DRIVE_SCALARS)

#: Outputs of :func:`drive_point` (its ``out`` row).
DRIVE_OUT = ("fuel_power_w", "engine_speed_rad_s", "engine_torque_nm", "motor_torque_nm",
             "motor_power_w", "friction_brake_w", "rotor_kinetic_w", "shaft_torque_nm",
             "clutch_slip_w")
(O_FUEL_W, O_ENGINE_SPEED, O_ENGINE_TORQUE, O_MOTOR_TORQUE, O_MOTOR_POWER, O_FRICTION,
 O_ROTOR, O_SHAFT_TORQUE, O_CLUTCH) = range(9)
N_DRIVE_OUT = len(DRIVE_OUT)

#: Control slots: gear (1-based), engine torque [N m], mode (the layout's
#: ``PARALLEL_CONTROL_*``, under the short names this plant's modules use).
U_GEAR, U_ENGINE_TORQUE, U_MODE = (PARALLEL_CONTROL_GEAR, PARALLEL_CONTROL_ENGINE_TORQUE,
                                   PARALLEL_CONTROL_MODE)
N_CONTROL = N_PARALLEL_CONTROL
#: Modes (:class:`ems.layout.ParallelMode`): engine off (clutch open), engine on
#: (clutch closed), engine off and no regeneration (a braking step's friction
#: brakes take all).
MODE_OFF, MODE_ON, MODE_NO_REGEN = PARALLEL_MODE_OFF, PARALLEL_MODE_ON, PARALLEL_MODE_NO_REGEN

#: State: SOC [-], RC voltage [V], battery temperature [K], engine on (0/1).
SOC, V_RC, TEMP, ENGINE_ON = range(4)
N_STATE = 4

SIGNALS = ("gear", "engine_on", "engine_speed_rad_s", "engine_torque_nm", "fuel_power_w",
           "fuel_rate_kg_s", "motor_torque_nm", "motor_power_w", "battery_power_w",
           "battery_current_a", "battery_voltage_v", "battery_ocv_v", "battery_loss_w",
           "friction_brake_w", "rotor_kinetic_w", "transmission_loss_w", "auxiliary_power_w",
           "wheel_power_w", "motor_speed_rad_s", "clutch_slip_w")
(S_GEAR, S_ENGINE_ON, S_ENGINE_SPEED, S_ENGINE_TORQUE, S_PFUEL, S_FUEL, S_MOTOR_TORQUE,
 S_PMOTOR, S_PBATT, S_IBATT, S_UBATT, S_OCV, S_BLOSS, S_FRICTION, S_ROTOR, S_TLOSS, S_AUX,
 S_PWHEEL, S_MOTOR_SPEED, S_CLUTCH) = range(len(SIGNALS))
N_SIGNALS = len(SIGNALS)

ENGINE_TORQUE_LIMIT = 20
ENGINE_SPEED_RANGE = 21
MOTOR_TORQUE_LIMIT = 30
MOTOR_SPEED_LIMIT = 31
GEAR_RANGE = 40
CODE_TEXT = {
    0: "feasible",
    1: "battery: power beyond its maximum",
    2: "battery: current limit",
    3: "battery: SOC outside its window",
    4: "battery: terminal voltage outside its window",
    ENGINE_TORQUE_LIMIT: "engine: torque beyond its full-load curve (or negative)",
    ENGINE_SPEED_RANGE: "engine: gearbox input speed outside idle..top speed with the clutch "
                        "closed",
    MOTOR_TORQUE_LIMIT: "motor: torque beyond its limit",
    MOTOR_SPEED_LIMIT: "motor: speed beyond its maximum",
    GEAR_RANGE: "gearbox: gear outside 1..number of gears",
}


# ------------------------------------------------------------ cycle-only
@dataclass(frozen=True, eq=False)
class ParallelDemand:
    """Cycle-only quantities of a P2 vehicle on a cycle, per gear (computed once).

    Arrays of ``n`` steps, or ``(n_gears, n)`` per gear (row ``g - 1`` is gear ``g``).

    Attributes
    ----------
    time_s, dt_s, speed_mps, acceleration_mps2 : ndarray
        End time of each step [s], its length [s], mean speed [m/s] and
        acceleration [m/s^2].
    wheel_power_w : ndarray
        Power at the wheels [W].
    shaft_speed_rad_s, shaft_accel_rad_s2, shaft_torque_nm : ndarray (n_gears, n)
        Gearbox input speed [rad/s], acceleration [rad/s^2] and torque [N m].
    transmission_loss_w : ndarray (n_gears, n)
        Gearbox loss [W] (input power minus wheel power).
    auxiliary_power_w : ndarray
        Electrical auxiliaries on the battery bus [W].
    distance_m : float
    """

    cycle_name: str
    time_s: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    wheel_power_w: np.ndarray
    shaft_speed_rad_s: np.ndarray
    shaft_accel_rad_s2: np.ndarray
    shaft_torque_nm: np.ndarray
    transmission_loss_w: np.ndarray
    auxiliary_power_w: np.ndarray
    distance_m: float

    @property
    def n_steps(self) -> int:
        """Number of steps."""
        return int(self.dt_s.size)

    @property
    def n_gears(self) -> int:
        """Number of gears."""
        return int(self.shaft_speed_rad_s.shape[0])


def parallel_demand(vehicle, cycle: DriveCycle) -> ParallelDemand:
    """The cycle-only part of a P2 vehicle on ``cycle``, for every gear (vectorised)."""
    dt, v, a = interval_kinematics(cycle.time_s, cycle.speed_mps)
    grade = 0.0 if cycle.grade_rad is None else 0.5 * (cycle.grade_rad[1:] + cycle.grade_rad[:-1])
    w_wheel, dw_wheel, t_wheel, p_wheel = wheel_quantities(vehicle.body, v, a, grade)
    tr = vehicle.transmission
    n_gears = len(tr.gear_ratios)
    rows = [input_side(tr, w_wheel, dw_wheel, t_wheel, np.full(dt.size, g))
            for g in range(1, n_gears + 1)]
    speed, accel, torque, loss = (np.ascontiguousarray([r[i] for r in rows]) for i in range(4))
    aux = auxiliary_power_w(vehicle.auxiliary, cycle.time_s[1:])
    return ParallelDemand(cycle.name, cycle.time_s[1:].copy(), dt, v, a, p_wheel, speed, accel,
                          torque, loss, np.ascontiguousarray(aux, dtype=float), cycle.distance_m)


# ------------------------------------------------------------ point kernels
@njit(cache=True, error_model="numpy", inline="always")
def engine_point(w, dw, t_in, t_engine, mode, ds, es, ew, et, efuel, elw, elt):
    """The engine's side of :func:`drive_point`: its limits, speed and fuel at one step.

    Returns (code: 0, ``ENGINE_SPEED_RANGE`` or ``ENGINE_TORQUE_LIMIT``; engine
    speed [rad/s]; engine torque [N m]; the rotors' inertia on the shaft [kg m^2];
    the torque the shaft needs, inertia included [N m]; fuel power [W]). The
    arguments are :func:`drive_point`'s.
    """
    code = 0
    on = mode == MODE_ON
    idle = es[ENGINE_IDLE_SPEED]
    # Launch: below idle speed the clutch slips, the engine turns at idle speed and
    # passes its torque on; only to drive (a fuelled engine, traction demanded).
    slipping = on and w < idle * (1 - 1e-9)
    w_engine = idle if slipping else w
    inertia = ds[D_J_MOTOR] + (ds[D_J_ENGINE] if on and not slipping else 0.0)
    t_req = t_in + inertia * dw
    te = t_engine if on else 0.0
    if on:
        if w > es[ENGINE_MAX_SPEED] * (1 + 1e-9) or (slipping and (
                t_req <= 0.0 or te < es[ENGINE_CUTOFF_TORQUE] + 0.01)):
            code = ENGINE_SPEED_RANGE
        elif te < 0.0 or not engine_feasible(w_engine, te, es, elw, elt):
            code = ENGINE_TORQUE_LIMIT
    fuel = delivering_fuel_power_w(w_engine, te, es, ew, et, efuel) if on else 0.0
    return code, w_engine, te, inertia, t_req, fuel


@njit(cache=True, error_model="numpy")
def drive_point(w, dw, t_in, v, t_engine, mode, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
                mlw, mlt, out):
    """Engine, clutch and motor at one step and control; fills ``out`` (``O_*``), returns a code.

    Parameters
    ----------
    w, dw, t_in : float
        Gearbox input speed [rad/s], acceleration [rad/s^2] and torque [N m]
        of the chosen gear (:class:`ParallelDemand`).
    v : float
        Mean vehicle speed [m/s] (regenerative-braking threshold).
    t_engine : float
        Commanded engine torque [N m] (ignored with the engine off).
    mode : int
        ``MODE_OFF``, ``MODE_ON`` (clutch closed) or ``MODE_NO_REGEN``.
    ds : ndarray
        Drive scalars (``D_*``).
    es, ew, et, efuel, elw, elt : ndarray
        :meth:`ems.components.engine.EngineMap.packed`.
    mw, mt, mtab, mlw, mlt : ndarray
        Motor grids, table and torque-limit curve.
    """
    on = mode == MODE_ON
    code, w_engine, te, inertia, t_req, fuel = engine_point(w, dw, t_in, t_engine, mode, ds, es,
                                                            ew, et, efuel, elw, elt)
    tm = t_req - te
    limit = interp1_clamped(w, mlw, mlt)
    if t_req < 0.0:
        # Braking: the motor takes what the regeneration rules allow, the
        # friction brakes the rest (an engine torque only adds charging).
        cap = t_req * ds[D_REGEN_FRACTION]
        if ds[D_REGEN_MAX_POWER] < np.inf and w > 0.0:
            cap = max(cap, -ds[D_REGEN_MAX_POWER] / w)
        if v < ds[D_REGEN_MIN_SPEED] or mode == MODE_NO_REGEN:
            cap = 0.0
        tm = max(cap - te, -limit)
    p_el, ok = machine_point_w(w, tm, mw, mt, mtab, ds[D_MOTOR_FACTOR] > 0.5, mlw, mlt,
                               ds[D_MOTOR_MAX_SPEED])
    if code == 0 and not ok:
        code = MOTOR_SPEED_LIMIT if w > ds[D_MOTOR_MAX_SPEED] * (1 + 1e-9) else \
            MOTOR_TORQUE_LIMIT
    out[O_FUEL_W] = fuel
    out[O_ENGINE_SPEED] = w_engine if on else 0.0
    out[O_CLUTCH] = te * (w_engine - w) if on else 0.0
    out[O_ENGINE_TORQUE] = te
    out[O_MOTOR_TORQUE] = tm
    out[O_MOTOR_POWER] = p_el
    out[O_FRICTION] = (te + tm - t_req) * w
    out[O_ROTOR] = inertia * dw * w
    out[O_SHAFT_TORQUE] = t_req
    return code


@njit(cache=True, error_model="numpy")
def parallel_step(x, u, k, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel,
                  elw, elt, mw, mt, mtab, mlw, mlt, b0, b1, b2, b3, b4, sig, x_next, work):
    """Advance the P2 plant by step ``k`` under ``u``; fill ``sig``, ``x_next``; return a code.

    ``u`` = (gear, engine torque [N m], mode); the arrays after ``k``
    are :attr:`ParallelPlant.arrays`; ``work`` is scratch of length
    ``max(N_DRIVE_OUT, N_BATTERY_OUT)`` x 2 (rows: drive, battery).
    """
    n_gears = shaft_w.shape[0]
    gear = int(u[U_GEAR])
    code = 0
    if gear < 1 or gear > n_gears:
        code = GEAR_RANGE
        gear = 1
    mode = int(u[U_MODE])
    on = mode == MODE_ON
    drv = work[0]
    g = gear - 1
    dcode = drive_point(shaft_w[g, k], shaft_dw[g, k], shaft_t[g, k], speed[k],
                        u[U_ENGINE_TORQUE], mode, ds, es, ew, et, efuel, elw, elt, mw, mt, mtab,
                        mlw, mlt, drv)
    if code == 0:
        code = dcode
    p_batt = drv[O_MOTOR_POWER] + aux[k]
    bout = work[1]
    bcode = battery_step(p_batt, x[SOC], x[V_RC], x[TEMP], dt_s[k], b0, b1, b2, b3, b4, bout)
    if code == 0:
        code = bcode
    x_next[SOC] = bout[BATTERY_OUT_SOC]
    x_next[V_RC] = bout[BATTERY_OUT_V_RC]
    x_next[TEMP] = bout[BATTERY_OUT_TEMP]
    x_next[ENGINE_ON] = 1.0 if on else 0.0
    sig[S_GEAR] = gear
    sig[S_ENGINE_ON] = 1.0 if on else 0.0
    sig[S_ENGINE_SPEED] = drv[O_ENGINE_SPEED]
    sig[S_ENGINE_TORQUE] = drv[O_ENGINE_TORQUE]
    sig[S_PFUEL] = drv[O_FUEL_W]
    sig[S_FUEL] = drv[O_FUEL_W] / es[ENGINE_FUEL_LHV]
    sig[S_MOTOR_TORQUE] = drv[O_MOTOR_TORQUE]
    sig[S_MOTOR_SPEED] = shaft_w[g, k]
    sig[S_CLUTCH] = drv[O_CLUTCH]
    sig[S_PMOTOR] = drv[O_MOTOR_POWER]
    sig[S_PBATT] = p_batt
    sig[S_IBATT] = bout[BATTERY_OUT_CURRENT]
    sig[S_UBATT] = bout[BATTERY_OUT_VOLTAGE]
    sig[S_OCV] = bout[BATTERY_OUT_OCV]
    sig[S_BLOSS] = bout[BATTERY_OUT_LOSS]
    sig[S_FRICTION] = drv[O_FRICTION]
    sig[S_ROTOR] = drv[O_ROTOR]
    sig[S_AUX] = aux[k]
    return code



#: :func:`parallel_step` inlined where it is called (numba's IR), for a hot loop that calls
#: it at one place: the call itself passes some thirty arrays and costs about as much as
#: the step. The same source; not cached on its own (only its callers are).
parallel_step_inlined = njit(error_model="numpy", inline="always")(
    getattr(parallel_step, "py_func", parallel_step))  # (no py_func: numba's JIT disabled)

# ------------------------------------------------------------ candidate controls
@njit(cache=True, error_model="numpy", inline="always")
def level_control(j, n_levels, w, t_req, elw, elt):
    """Engine torque [N m] and mode of candidate level ``j`` of ``n_levels`` (>= 3).

    The candidate set the ECMS and the DP search over, per gear: level 0 is
    the engine off (electric drive or regeneration), level 1 the engine alone
    (T_e = T_req, the motor idle; at a braking step the friction brakes alone,
    ``MODE_NO_REGEN``), levels 2 .. n_levels - 1 the engine at (j - 1) / (n_levels - 2) of its
    full-load torque at its speed ``w`` (the motor makes up the
    difference: assist below T_req, load-point shifting above it).
    """
    if j == 0:
        return 0.0, MODE_OFF
    if j == 1:
        if t_req <= 0.0:
            return 0.0, MODE_NO_REGEN
        return t_req, MODE_ON
    return (j - 1) / (n_levels - 2) * interp1_clamped(w, elw, elt), MODE_ON


@njit(cache=True, error_model="numpy")
def candidate_table(n_levels, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es, ew, et, efuel,
                    elw, elt, mw, mt, mtab, mlw, mlt, fuel_w, battery_w, torque, modes, code):
    """Every (step, gear, level) candidate through :func:`drive_point`: its state-free part.

    Fills arrays of shape (n, n_gears, n_levels): fuel power [W], battery
    terminal power (motor plus auxiliaries) [W], engine torque [N m] and the
    drive's code (0 feasible; the battery's limits depend on the state and are
    checked by whoever uses the table). Computed once per plant: the ECMS
    and the DP read it instead of evaluating the maps at every step.
    """
    n = dt_s.size
    n_gears = shaft_w.shape[0]
    out_owner = np.empty(N_DRIVE_OUT)
    # What the loop passes down, borrowed (ems.views): uncounted, as in the plant step.
    out = borrowed(out_owner)
    ds, es, ew, et, efuel = borrowed(ds), borrowed(es), borrowed(ew), borrowed(et), borrowed(efuel)
    elw, elt, mw, mt = borrowed(elw), borrowed(elt), borrowed(mw), borrowed(mt)
    mtab, mlw, mlt = borrowed(mtab), borrowed(mlw), borrowed(mlt)
    for k in range(n):
        for g in range(n_gears):
            w = shaft_w[g, k]
            t_on = shaft_t[g, k] + (ds[D_J_MOTOR] + ds[D_J_ENGINE]) * shaft_dw[g, k]
            # Full load at the engine's speed (idle while the clutch slips).
            w_engine = max(w, es[ENGINE_IDLE_SPEED])
            for j in range(n_levels):
                te, mode = level_control(j, n_levels, w_engine, t_on, elw, elt)
                c = drive_point(w, shaft_dw[g, k], shaft_t[g, k], speed[k], te, mode, ds, es, ew,
                                et, efuel, elw, elt, mw, mt, mtab, mlw, mlt, out)
                fuel_w[k, g, j] = out[O_FUEL_W]
                battery_w[k, g, j] = out[O_MOTOR_POWER] + aux[k]
                torque[k, g, j] = te
                modes[k, g, j] = mode
                code[k, g, j] = c
    keep_alive(out_owner)


@dataclass(frozen=True, eq=False)
class CandidateTable:
    """The state-free part of every candidate control (:func:`candidate_table`).

    Arrays (n, n_gears, n_levels): ``fuel_power_w``, ``battery_power_w``,
    ``engine_torque_nm``, ``mode`` and ``code``; level 0 is the engine off
    (:func:`level_control`).
    """

    n_levels: int
    fuel_power_w: np.ndarray
    battery_power_w: np.ndarray
    engine_torque_nm: np.ndarray
    mode: np.ndarray
    code: np.ndarray


# ------------------------------------------------------------ the plant
@dataclass(frozen=True, eq=False)
class ParallelPlant:
    """A P2 vehicle on a cycle: the cycle-only demand and the arrays of :func:`parallel_step`.

    Attributes
    ----------
    vehicle : Vehicle
    cycle : DriveCycle
    demand : ParallelDemand
    drive_arrays : tuple
        ``(dt_s, speed_mps, shaft_w, shaft_dw, shaft_t, aux, drive scalars,
        engine packed (6), motor grids/table/limits (5))``: the arguments of
        :func:`candidate_table` after ``n_levels``.
    battery_arrays : tuple
        :meth:`ems.components.battery.BatteryParams.packed`.
    """

    vehicle: object
    cycle: DriveCycle
    demand: ParallelDemand
    drive_arrays: tuple
    battery_arrays: tuple

    @property
    def arrays(self) -> tuple:
        """The arguments of :func:`parallel_step` after ``k``: drive, then battery arrays."""
        return self.drive_arrays + self.battery_arrays

    @property
    def n_gears(self) -> int:
        """Number of gears."""
        return self.demand.n_gears

    def initial_state(self, soc=None) -> np.ndarray:
        """State at the start: SOC (default the vehicle's), RC voltage 0, ambient, engine off."""
        x = np.zeros(N_STATE)
        x[SOC] = self.vehicle.initial_soc if soc is None else soc
        x[TEMP] = self.vehicle.battery.ambient_temp_k
        return x

    def candidates(self, n_levels: int = 21) -> CandidateTable:
        """The :class:`CandidateTable` of ``n_levels`` per gear (computed once, kept)."""
        n_levels = int(n_levels)
        if n_levels < 3:
            raise EmsInputError(f"need at least 3 engine-torque levels, got {n_levels}",
                                parameter="levels")
        cache = self.__dict__.setdefault("_candidates", {})
        if n_levels not in cache:
            shape = (self.demand.n_steps, self.n_gears, n_levels)
            fuel, batt, torque = np.empty(shape), np.empty(shape), np.empty(shape)
            code = np.empty(shape, dtype=np.int64)
            mode = np.empty(shape, dtype=np.int64)
            candidate_table(n_levels, *self.drive_arrays, fuel, batt, torque, mode, code)
            cache[n_levels] = CandidateTable(n_levels, fuel, batt, torque, mode, code)
        return cache[n_levels]

    def engine_max_torque_nm(self, speed_rad_s):
        """Full-load torque of the engine at a speed [N m] (held beyond the curve's ends)."""
        e = self.vehicle.engine
        return np.interp(speed_rad_s, e.limit_speed_rad_s, e.limit_torque_nm)

    def step(self, x, u, k):
        """Python convenience: one step; returns (x_next, signals dict, code)."""
        sig = np.zeros(N_SIGNALS)
        xn = np.zeros(N_STATE)
        work = np.zeros((2, max(N_DRIVE_OUT, N_BATTERY_OUT)))
        code = parallel_step(np.asarray(x, float), np.asarray(u, float), int(k), *self.arrays,
                             sig, xn, work)
        gear = int(sig[S_GEAR]) - 1
        sig[S_TLOSS] = self.demand.transmission_loss_w[gear, k]
        sig[S_PWHEEL] = self.demand.wheel_power_w[k]
        return xn, dict(zip(SIGNALS, sig)), int(code)


def drive_scalars(vehicle) -> np.ndarray:
    """The drive scalars (``D_*``) of a P2 vehicle."""
    s = np.empty(N_DRIVE_SCALARS)
    s[D_J_ENGINE] = vehicle.engine.inertia_kg_m2
    s[D_J_MOTOR] = vehicle.motor.inertia_kg_m2
    s[D_REGEN_FRACTION] = vehicle.regen.fraction
    s[D_REGEN_MIN_SPEED] = vehicle.regen.min_speed_mps
    s[D_REGEN_MAX_POWER] = vehicle.regen.max_power_w
    s[D_MOTOR_FACTOR] = 1.0 if vehicle.motor.kind == FACTOR else 0.0
    s[D_MOTOR_MAX_SPEED] = vehicle.motor.max_speed_rad_s
    return s


def build_parallel_plant(vehicle, cycle: DriveCycle) -> ParallelPlant:
    """The cycle-only demand and the packed arrays of a P2 ``vehicle`` on ``cycle``."""
    if vehicle.kind != "parallel":
        raise EmsInputError(f"{vehicle.name} is a {vehicle.kind} vehicle, not a parallel hybrid",
                            parameter="vehicle.kind")
    if vehicle.engine.on_vehicle is not None:
        raise EmsInputError("the parallel plant uses the QSS engine logic; the engine-on-vehicle "
                            "keys (idle_at_standstill, warm-up, ...) are not modelled for it",
                            source=vehicle.name, parameter="engine")
    d = parallel_demand(vehicle, cycle)
    m = vehicle.motor
    motor = (np.asarray(m.speed_grid_rad_s, float), np.asarray(m.torque_grid_nm, float),
             np.ascontiguousarray(m.table, dtype=float), np.asarray(m.limit_speed_rad_s, float),
             np.asarray(m.limit_torque_nm, float))
    drive = (d.dt_s, d.speed_mps, d.shaft_speed_rad_s, d.shaft_accel_rad_s2, d.shaft_torque_nm,
             d.auxiliary_power_w, drive_scalars(vehicle), *vehicle.engine.packed(), *motor)
    return ParallelPlant(vehicle, cycle, d, drive, tuple(vehicle.battery.packed()))


__all__ = ["CODE_TEXT", "CandidateTable", "DRIVE_OUT", "DRIVE_SCALARS", "N_SIGNALS", "N_STATE",
           "ParallelDemand", "ParallelPlant", "SIGNALS", "build_parallel_plant", "candidate_table",
           "drive_point", "level_control", "parallel_demand", "parallel_step"]
