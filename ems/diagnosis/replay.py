"""Replay: the measured speed trace drives the model; measured supervisor outputs can be imposed.

:class:`ReplayModel` holds a vehicle and a measured run. ``outputs(knobs)``
simulates the run with the model modified by :class:`Knobs` (the candidate
effects of :mod:`ems.diagnosis.candidates`) and returns, for every compared
signal, the model's value aligned with the measurement. The physics is the
plant's own: ``build_plant`` (demand, packed tables) and ``plant_step`` in
the simulation's loop (:func:`ems.simulate.loop_arrays`) under the
imposed-control supervisor (:class:`ems.strategies.imposed.Imposed`), so the
plant is judged apart from the controller. A run logged under the
``fixed_power`` supervisor imposes that supervisor's own controls (from the
registry; it decides on time alone). Without an imposed column the run's supervisor
(header ``strategy``) closes the loop through :func:`ems.simulate.run`.

Alignment: step k of the model is the interval (t[k], t[k+1]]; its power,
current and voltage are compared with the mean of the two measured samples
that bound it, state-like signals (SOC, temperature, cumulative fuel) with
the sample at t[k+1].

Measurement-side effects (the BMS SOC is a coulomb count at the rated
capacity, a current-sensor offset) are applied to the model's outputs, as a
real sensor would to the true quantities.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from ems.components.auxiliaries import AuxiliaryLoad
from ems.components.battery import terminal_current
from ems.cycles import DriveCycle
from ems.errors import EmsInputError, checked_soc
from ems.layout import CONTROL_KEEP_ON, CONTROL_MODE, CONTROL_POWER, ApuMode
from ems.powertrains.plant import (SIGNALS, S_APU_ON, S_FUEL, S_IBATT, S_ISTACK, S_OCV, S_PAPU,
                                   S_PBATT, S_UBATT, S_VSTACK, TEMP, V_RC, build_plant,
                                   pack_arrays)
from ems.simulate import loop_arrays, run
from ems.strategies.base import Observation, get_strategy
from ems.strategies.dispatch import IMPOSED
from ems.strategies.imposed import N_CONTROL, Imposed

KELVIN = 273.15

#: How each compared signal is aligned: "step" (interval mean), "state" (sample), "cumulative".
ALIGNMENT = {
    "battery_voltage_v": "step", "battery_current_a": "step", "battery_power_w": "step",
    "fc_power_w": "step", "apu_power_w": "step", "fc_current_a": "step",
    "fc_voltage_v": "step", "h2_rate_gps": "step", "fuel_rate_gps": "step",
    "aux_power_w": "step", "soc": "state", "battery_temp_c": "state",
    "h2_mass_g": "cumulative", "fuel_mass_g": "cumulative",
}


@dataclass(frozen=True)
class Knobs:
    """Modifications of the nominal model (defaults: the model as given).

    Attributes
    ----------
    r0_scale : float
        Series resistance R0 times this (ageing) [-].
    capacity_scale : float
        Capacity times this (fade) [-].
    r1_ohm, tau_s : float or None
        Polarisation branch R1 [Ohm] and its time constant R1 C1 [s]
        (None: as the model has it).
    ocv_offset_v : float
        Added to the open-circuit voltage curve [V].
    temp_beta_per_k : float or None
        Resistance temperature coefficient: switches the battery to the
        electro-thermal level at the measured ambient [1/K].
    mass_scale, crr_scale, cd_scale : float
        Vehicle mass, rolling-resistance and drag coefficients times these [-].
    grade_scale : float
        Road grade from the measured elevation times this (0: flat, the
        model as given) [-].
    aux_constant_w : float
        Added constant auxiliary load [W].
    aux_duty : tuple or None
        (high level above the low one [W], period [s], duty [-], phase [s])
        of the duty-cycled auxiliary load (None: as the model has it).
    regen_fraction : float or None
        Share of braking offered to the motor (None: as the model has it).
    dcdc_bypass : bool
        Step-up converter bypassed below the stack voltage (seed 000).
    fc_voltage_scale : float
        Fuel-cell polarisation curve times this (degradation) [-].
    motor_efficiency_scale : float
        Motor/inverter efficiency times this: P_el / s motoring, P_el s
        generating [-].
    apu_tau_s : float
        First-order lag of the APU power behind its command [s] (0: none).
    current_offset_a : float
        Current-sensor offset added to the measured current (and so to the
        BMS coulomb count) [A].
    cold_penalty : float
        Extra fuel fraction of a cold engine [-].
    warmup_s : float
        Engine warm-up time constant (running time) [s]; it cools ten times
        slower while off.
    engine_efficiency_scale, engine_friction_nm, idle_fuel_scale, cutoff_min_speed_rad_s,
    accessory_load_w, transmission_efficiency_scale, road_force_n, road_force_per_mps2 : float
        Engine driving the wheels (:mod:`ems.diagnosis.conventional`): Willans
        slope times the scale, extra friction torque [N m], idle fuel power
        times the scale, engine speed above which deceleration cuts the fuel
        off [rad/s] (None: as the model has it), added accessory load [W],
        transmission efficiency times the scale; road-load force added
        A' + C' v^2 [N], [N s^2/m^2] (any vehicle kind, :func:`modified_body`).
    shift_min_speed_rad_s : float or None
        Gear choice without a gear signal: lowest engine speed a gear may
        give while driving [rad/s] (None: as the model has it).
    converter_slip_speed_rad_s : float or None
        Torque-converter slip speed of the transmission [rad/s] (None: as the
        model has it).
    lockup_min_speed_mps : float or None
        Vehicle speed below which the converter lock-up is open and a
        decelerating engine idles [m/s] (None: as the model has it).
    current_gain : float
        Current-sensor gain error: the sensed current is (1 + gain) times the
        true one (and so is the BMS coulomb count) [-].
    charge_resistance_scale : float
        Charging resistance times this on top of ``r0_scale`` (a resistance
        that differs between charge and discharge) [-].
    hysteresis_v, hysteresis_charge_ah : float
        OCV hysteresis (:func:`hysteresis_step`): the largest offset of the
        open-circuit voltage from the curve, below it after discharging and
        above it after charging [V] (0: none), and the charge over which the
        offset moves (1 - 1/e) of the way to its bound [A h].
    """

    r0_scale: float = 1.0
    capacity_scale: float = 1.0
    r1_ohm: float | None = None
    tau_s: float | None = None
    ocv_offset_v: float = 0.0
    temp_beta_per_k: float | None = None
    mass_scale: float = 1.0
    crr_scale: float = 1.0
    cd_scale: float = 1.0
    grade_scale: float = 0.0
    aux_constant_w: float = 0.0
    aux_duty: tuple | None = None
    regen_fraction: float | None = None
    dcdc_bypass: bool = False
    fc_voltage_scale: float = 1.0
    motor_efficiency_scale: float = 1.0
    apu_tau_s: float = 0.0
    current_offset_a: float = 0.0
    cold_penalty: float = 0.0
    warmup_s: float = 300.0
    engine_efficiency_scale: float = 1.0
    engine_friction_nm: float = 0.0
    idle_fuel_scale: float = 1.0
    cutoff_min_speed_rad_s: float | None = None
    accessory_load_w: float = 0.0
    transmission_efficiency_scale: float = 1.0
    road_force_n: float = 0.0
    road_force_per_mps2: float = 0.0
    shift_min_speed_rad_s: float | None = None
    converter_slip_speed_rad_s: float | None = None
    current_gain: float = 0.0
    lockup_min_speed_mps: float | None = None
    charge_resistance_scale: float = 1.0
    hysteresis_v: float = 0.0
    hysteresis_charge_ah: float = 1.0


NOMINAL = Knobs()


def modified_vehicle(vehicle, knobs: Knobs, ambient_temp_k: float | None = None):
    """The vehicle with the knobs' component changes (physics unchanged otherwise)."""
    changes = {}
    b = vehicle.battery
    if b is not None:
        bat = {}
        if knobs.r0_scale != 1.0 or knobs.charge_resistance_scale != 1.0:
            bat["r_discharge_ohm"] = b.r_discharge_ohm * knobs.r0_scale
            bat["r_charge_ohm"] = b.r_charge_ohm * knobs.r0_scale * knobs.charge_resistance_scale
        if knobs.capacity_scale != 1.0:
            bat["capacity_ah"] = b.capacity_ah * knobs.capacity_scale
        if knobs.ocv_offset_v != 0.0:
            bat["ocv_v"] = b.ocv_v + knobs.ocv_offset_v
        if knobs.r1_ohm is not None:
            bat["r1_ohm"] = knobs.r1_ohm
            bat["c1_f"] = (knobs.tau_s or 1.0) / max(knobs.r1_ohm, 1e-12)
            if b.level == "rint":
                bat["level"] = "thevenin"
        if knobs.hysteresis_v != 0.0:
            bat["hysteresis_v"] = knobs.hysteresis_v
            bat["hysteresis_charge_ah"] = knobs.hysteresis_charge_ah
        if knobs.temp_beta_per_k is not None:
            bat["level"] = "thermal"
            bat["resistance_temp_coefficient_per_k"] = knobs.temp_beta_per_k
            if ambient_temp_k is not None:
                bat["ambient_temp_k"] = ambient_temp_k
        if bat:
            changes["battery"] = replace(b, **bat)
    body = modified_body(vehicle.body, knobs)
    if body is not vehicle.body:
        changes["body"] = body
    aux = vehicle.auxiliary
    if knobs.aux_constant_w != 0.0 or knobs.aux_duty is not None:
        new = {"constant_power_w": aux.constant_power_w + knobs.aux_constant_w}
        if knobs.aux_duty is not None:
            high, period, duty, phase = knobs.aux_duty
            new.update(low_power_w=aux.low_power_w, high_power_w=aux.low_power_w + high,
                       period_s=period, duty=duty, phase_s=phase)
            if aux.low_power_w == 0 and high == 0:
                new["high_power_w"] = 1e-9  # keep the duty cycle form (0 W)
        changes["auxiliary"] = AuxiliaryLoad(**{**aux.__dict__, **new})
    if knobs.regen_fraction is not None:
        changes["regen"] = replace(vehicle.regen, fraction=knobs.regen_fraction)
    if knobs.dcdc_bypass and vehicle.dcdc is not None:
        changes["dcdc"] = replace(vehicle.dcdc, step_up_bypass=True)
    if knobs.fc_voltage_scale != 1.0 and vehicle.fuel_cell is not None:
        f = vehicle.fuel_cell
        changes["fuel_cell"] = replace(f, cell_voltage_v=f.cell_voltage_v * knobs.fc_voltage_scale)
    return replace(vehicle, **changes) if changes else vehicle


def modified_body(body, knobs: Knobs):
    """The glider with the knobs' road-load changes (every vehicle kind; the one place).

    Mass times ``mass_scale``. On a physical body c_r and c_d times their
    scales; on a coast-down body (``road_load_a_n`` given) c_r and c_d are not
    in the force, so ``crr_scale`` acts on A and B (the tyres' part) and
    ``cd_scale`` on C. The coast-down correction A' + C' v^2 of the
    ``road_load_abc`` candidate is added to either form through the body's
    ``extra_force_n`` / ``extra_force_per_mps2``, which the road-load
    equation (:func:`ems.components.road_load.road_load_point_n`) honours.
    Returns ``body`` itself when nothing changes.
    """
    new = {}
    if knobs.mass_scale != 1.0:
        new["mass_kg"] = body.mass_kg * knobs.mass_scale
    if body.has_coastdown:
        if knobs.crr_scale != 1.0:
            new["road_load_a_n"] = body.road_load_a_n * knobs.crr_scale
            new["road_load_b_n_per_mps"] = (body.road_load_b_n_per_mps or 0.0) * knobs.crr_scale
        if knobs.cd_scale != 1.0:
            new["road_load_c_n_per_mps2"] = (body.road_load_c_n_per_mps2 or 0.0) * knobs.cd_scale
    else:
        if knobs.crr_scale != 1.0:
            new["rolling_resistance_coefficient"] = (body.rolling_resistance_coefficient
                                                     * knobs.crr_scale)
        if knobs.cd_scale != 1.0:
            new["drag_coefficient"] = body.drag_coefficient * knobs.cd_scale
    if knobs.road_force_n or knobs.road_force_per_mps2:
        new["extra_force_n"] = body.extra_force_n + knobs.road_force_n
        new["extra_force_per_mps2"] = body.extra_force_per_mps2 + knobs.road_force_per_mps2
    return replace(body, **new) if new else body


@njit(cache=True, error_model="numpy")
def first_order_lag(command, on, dt, tau_s):
    """APU power behind its command: dP/dt = (P_cmd - P) / tau while on, 0 when off [W].

    Exact zero-order-hold update per step; the lag restarts from 0 at
    every start (the start-up ramp of seed 003's generator).
    """
    out = np.empty(command.size)
    p = 0.0
    for k in range(command.size):
        if on[k] < 0.5:
            p = 0.0
        else:
            g = 1.0 - np.exp(-dt[k] / tau_s) if tau_s > 0.0 else 1.0
            p += (command[k] - p) * g
        out[k] = p
    return out


@njit(cache=True, error_model="numpy")
def engine_warmth(on, dt, warmup_s):
    """Engine warmth 0 (cold) .. 1 (warm): rises with running time, cools 10x slower off."""
    out = np.empty(on.size)
    w = 0.0
    for k in range(on.size):
        if on[k] > 0.5:
            w += (1.0 - w) * (1.0 - np.exp(-dt[k] / warmup_s))
        else:
            w -= w * (1.0 - np.exp(-dt[k] / (10.0 * warmup_s)))
        out[k] = w
    return out


@njit(cache=True, error_model="numpy")
def hysteresis_step(power_w, source_v, r0_ohm, dt_s, max_v, charge_c, current_out, voltage_out):
    """The battery's terminal current and voltage with a one-state OCV hysteresis.

    The hysteresis voltage h is a state that moves towards -M while the pack
    discharges and +M while it charges, at a rate set by the charge moved,
    not by time (Plett 2004, one-state model):
    h_next = e^(-|I| dt / Q_h) h - (1 - e^(-|I| dt / Q_h)) M sgn(I), from 0.
    The terminal power of each step is the plant's; the current that
    delivers it from the source E - v_RC + h behind R0 is solved with the
    battery's own equation (:func:`ems.components.battery.terminal_current`).

    Parameters
    ----------
    power_w, source_v, r0_ohm, dt_s : ndarray
        Per step: terminal power [W] (positive = discharge), E - v_RC of the
        plant [V], series resistance R0 [Ohm], step [s].
    max_v : float
        M [V].
    charge_c : float
        Q_h [C] (A s).
    current_out, voltage_out : ndarray
        Filled with the current [A] and terminal voltage [V].
    """
    h = 0.0
    for k in range(power_w.size):
        src = source_v[k] + h
        i = terminal_current(src, r0_ohm[k], power_w[k])
        current_out[k] = i
        voltage_out[k] = src - r0_ohm[k] * i
        g = 1.0 - np.exp(-abs(i) * dt_s[k] / charge_c)
        if i > 0.0:
            h += (-max_v - h) * g
        elif i < 0.0:
            h += (max_v - h) * g


def hysteresis_of(knobs: Knobs, battery=None) -> tuple[float, float]:
    """(M [V], Q_h [A h]) of the OCV hysteresis: the knobs' when set, else the battery's own
    (``battery.hysteresis_v``: a vehicle file that carries one, an extended TOML)."""
    if knobs.hysteresis_v != 0.0 or battery is None:
        return float(knobs.hysteresis_v), float(knobs.hysteresis_charge_ah)
    return float(battery.hysteresis_v), float(battery.hysteresis_charge_ah)


def with_hysteresis(sig, states, dt_s, knobs: Knobs, battery=None):
    """``(current, voltage)`` of a simulated run with the OCV hysteresis [A], [V].

    The hysteresis is the knobs' or, without one, the battery's own
    (:func:`hysteresis_of`).

    The one battery effect the plant has no state for, applied where every
    path (the replay and both generators) passes before its sensors: the
    plant's R0 of each step is recovered from its own solution,
    R0 = (E - v_RC - U) / I. Without hysteresis the plant's own values. The
    SOC stays the plant's (the current changes by about h / U, a few tenths
    of a per cent; the BMS count uses the changed current).
    """
    current, voltage = sig[:, S_IBATT], sig[:, S_UBATT]
    max_v, charge_ah = hysteresis_of(knobs, battery)
    if max_v == 0.0:
        return current, voltage
    source = sig[:, S_OCV] - states[:-1, V_RC]
    with np.errstate(divide="ignore", invalid="ignore"):
        r0 = np.where(np.abs(current) > 1e-3, (source - voltage) / current, np.nan)
    ok = np.isfinite(r0) & (r0 > 0)
    if not ok.any():
        return current, voltage
    # At (nearly) zero current R0 cannot be recovered: the last step's that had one
    # (the first such step's before it).
    idx = np.where(ok, np.arange(r0.size), -1)
    np.maximum.accumulate(idx, out=idx)
    r0 = r0[np.where(idx < 0, int(np.argmax(ok)), idx)]
    i_out, u_out = np.empty(current.size), np.empty(current.size)
    hysteresis_step(sig[:, S_PBATT].astype(float), source.astype(float), r0.astype(float),
                    np.asarray(dt_s, float), max_v, charge_ah * 3600.0, i_out, u_out)
    return i_out, u_out


def grade_from_elevation(time_s, speed_mps, elevation_m, valid, window_m: float = 30.0):
    """Road grade [rad] per sample from a measured elevation profile.

    The elevation is smoothed over ``window_m`` of distance (a moving mean on
    a 1 m distance grid) before it is differentiated: at 1 Hz a GPS or
    barometric altitude is far too noisy to difference sample by sample.
    """
    dist = np.concatenate(([0.0], np.cumsum(0.5 * (speed_mps[1:] + speed_mps[:-1])
                                            * np.diff(time_s))))
    ok = valid & np.isfinite(elevation_m)
    if ok.sum() < 3 or dist[-1] < 2 * window_m:
        return np.zeros(time_s.size)
    d_ok, z_ok = dist[ok], elevation_m[ok]
    keep = np.concatenate(([True], np.diff(d_ok) > 1e-6))
    grid = np.arange(0.0, dist[-1] + 1.0, 1.0)
    z = np.interp(grid, d_ok[keep], z_ok[keep])
    w = max(int(window_m), 1)
    kernel = np.ones(w) / w
    pad = np.pad(z, (w // 2, w - 1 - w // 2), mode="edge")
    smooth = np.convolve(pad, kernel, mode="valid")
    slope = np.gradient(smooth, grid)
    return np.arctan(np.interp(dist, grid, slope))


class ReplayModel:
    """A vehicle replaying a measured run (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The model under diagnosis.
    data : MeasuredData
    initial_soc : float, optional
        Default: the header's ``initial_soc``, else the first measured SOC,
        else the vehicle's.
    cache_plants : bool
        Reuse built plants across evaluations (see ``_cached_plant``).
    loop : {"compiled", "python"}
        The compiled loop, or the simulation's Python loop over the compiled
        step (the benchmark's baseline: what a supervisor without a compiled
        form costs).
    """

    def __init__(self, vehicle, data, initial_soc: float | None = None, *,
                 cache_plants: bool = True, loop: str = "compiled"):
        if vehicle.kind == "conventional" or vehicle.battery is None:
            raise EmsInputError("diagnosis needs a vehicle with a battery (bev, series or "
                                f"fuel_cell); {vehicle.name} is {vehicle.kind}",
                                parameter="vehicle")
        self.vehicle = vehicle
        self.data = data
        meta = data.meta
        if initial_soc is None:
            if "initial_soc" in meta:
                initial_soc = _meta_float(meta, "initial_soc")
            elif "soc" in data.signals and data.valid["soc"][0]:
                initial_soc = float(data.signals["soc"][0])
            else:
                initial_soc = vehicle.initial_soc
        self.initial_soc = checked_soc(initial_soc)
        self.soc_reported0 = float(data.signals["soc"][0]) if (
            "soc" in data.signals and data.valid["soc"][0]) else self.initial_soc
        amb = data.signals.get("ambient_temp_c")
        self.ambient_temp_k = (float(np.nanmean(amb)) + KELVIN) if amb is not None and \
            np.isfinite(amb).any() else vehicle.battery.ambient_temp_k
        if "initial_temp_c" in meta:
            self.initial_temp_k = _meta_float(meta, "initial_temp_c") + KELVIN
        elif "battery_temp_c" in data.signals and data.valid["battery_temp_c"][:30].any():
            # The mean of the first half minute: one quantised, noisy sample would
            # bias every comparison of the temperature.
            first = data.signals["battery_temp_c"][:30]
            self.initial_temp_k = float(np.nanmean(first)) + KELVIN
        else:
            self.initial_temp_k = self.ambient_temp_k
        self.cycle = DriveCycle(name=meta.get("cycle", "measured"), time_s=data.time_s,
                                speed_mps=data.speed_mps)
        elev = data.signals.get("elevation_m")
        self.has_elevation = elev is not None and data.valid["elevation_m"].sum() > 10 and \
            np.nanstd(elev) > 0.5
        self.grade_rad = grade_from_elevation(data.time_s, data.speed_mps, elev,
                                              data.valid["elevation_m"]) \
            if self.has_elevation else None
        self.impose = data.impose
        self._control = self._imposed_control()
        self.targets, self.masks = self._targets()
        self.compared = list(self.targets)
        if not self.compared:
            raise EmsInputError("the measured file has no signal the model can be compared "
                                f"with (known: {', '.join(ALIGNMENT)})", source=data.source)
        self.n_evaluations = 0
        # Plants per demand-changing knobs: battery-only changes re-pack the
        # battery tables instead of rebuilding the demand (the benchmark's
        # baseline switches this off).
        self._plants: dict | None = {} if cache_plants else None
        if loop not in ("compiled", "python"):
            raise EmsInputError(f"loop must be compiled or python, got {loop!r}",
                                parameter="loop")
        self.loop = loop

    # ------------------------------------------------------------- inputs
    def _imposed_control(self):
        data = self.data
        v = self.vehicle
        if self.impose is not None:
            if not v.has_apu:
                raise EmsInputError(f"cannot impose '{self.impose}': {v.name} has no APU",
                                    parameter="impose")
            p = data.signals[self.impose]
            cmd = 0.5 * (p[1:] + p[:-1])
        else:
            strategy = data.meta.get("strategy")
            if not v.has_apu:
                return None
            if strategy != "fixed_power":
                return "strategy"
            # The registry's fixed-power supervisor decides on time alone: its
            # controls are known before the run, and are imposed like a measured column.
            cmd = _open_loop_command(get_strategy("fixed_power",
                                                  **_strategy_params(data.meta)),
                                     data.time_s[1:], self.initial_soc)
        on = (cmd > 1.0).astype(float)
        return on, np.where(on > 0, cmd, 0.0)

    def _targets(self):
        data = self.data
        targets, masks = {}, {}
        for name, values in data.signals.items():
            if name not in ALIGNMENT or name == self.impose or not data.valid[name].any():
                continue
            ok = data.valid[name]
            kind = ALIGNMENT[name]
            if kind == "step":
                targets[name] = 0.5 * (values[1:] + values[:-1])
                masks[name] = ok[1:] & ok[:-1]
            elif kind == "state":
                targets[name] = values[1:].copy()
                masks[name] = ok[1:].copy()
            else:
                if not ok[0]:
                    continue
                targets[name] = values[1:] - values[0]
                masks[name] = ok[1:].copy()
            targets[name] = np.where(masks[name], targets[name], 0.0)
        return targets, masks

    # ---------------------------------------------------------- simulation
    def run(self, knobs: Knobs = NOMINAL):
        """Simulate the run with ``knobs``; returns (signals (n-1, N_SIGNALS), states, demand)."""
        self.n_evaluations += 1
        if isinstance(self._control, str):
            vehicle = modified_vehicle(self.vehicle, knobs, self.ambient_temp_k)
            plant = build_plant(vehicle, _graded(self.cycle, self.grade_rad, knobs))
            p_bus = bus_power_w(plant.demand, knobs)
            sig, states = self._closed_loop(plant, p_bus)
            return sig, states, plant.demand
        return simulate_knobs(self.vehicle, self.cycle, knobs, self._control, self.initial_soc,
                              self.initial_temp_k, self.ambient_temp_k, self.grade_rad,
                              self._plants, self.loop)

    def _closed_loop(self, plant, p_bus):
        if not np.array_equal(p_bus, plant.demand.bus_power_w):
            plant = replace(plant, demand=replace(plant.demand, bus_power_w=p_bus))
        sup = get_strategy(self.data.meta["strategy"], **_strategy_params(self.data.meta))
        result = run(plant, sup, self.initial_soc)
        sig = np.column_stack([result.signals[name] for name in SIGNALS])
        return sig, result.state

    def outputs(self, knobs: Knobs = NOMINAL) -> dict:
        """Model values aligned with :attr:`targets` (same keys and lengths)."""
        sig, states, d = self.run(knobs)
        return sensor_outputs(sig, states, d, knobs, self.compared, self.soc_reported0,
                              self.vehicle.battery.capacity_c, self.vehicle.battery)


def _graded(cycle, grade_rad, knobs):
    if knobs.grade_scale == 0.0 or grade_rad is None:
        return cycle
    return DriveCycle(cycle.name, cycle.time_s, cycle.speed_mps,
                      grade_rad=np.clip(grade_rad * knobs.grade_scale, -0.7, 0.7))


def bus_power_w(demand, knobs: Knobs):
    """DC-bus demand [W] with the motor/inverter efficiency knob applied."""
    if knobs.motor_efficiency_scale == 1.0:
        return demand.bus_power_w
    s = knobs.motor_efficiency_scale
    m = demand.motor_power_w
    return np.where(m > 0, m / s, m * s) + demand.auxiliary_power_w


#: Knobs that change the cycle-only demand or the APU tables (a new plant); the
#: battery knobs only re-pack the battery tables.
_PLANT_KNOBS = ("mass_scale", "crr_scale", "cd_scale", "road_force_n", "road_force_per_mps2",
                "grade_scale", "aux_constant_w", "aux_duty", "regen_fraction", "dcdc_bypass",
                "fc_voltage_scale")


def _cached_plant(vehicle, cycle, grade_rad, knobs, cache):
    if cache is None:
        return build_plant(vehicle, _graded(cycle, grade_rad, knobs))
    key = tuple(getattr(knobs, k) for k in _PLANT_KNOBS)
    plant = cache.get(key)
    if plant is None:
        if len(cache) > 64:
            cache.clear()
        plant = build_plant(vehicle, _graded(cycle, grade_rad, knobs))
        cache[key] = plant
        return plant
    if plant.vehicle.battery is vehicle.battery:
        return plant
    # Same demand and APU: only the battery tables change.
    _, *apu_tables = plant.tables                    # the groups of ems.layout.TABLES
    tables = (vehicle.battery.packed(), *apu_tables)
    pack, offs, shp = pack_arrays(*tables)
    *_, dc = plant.arrays
    return replace(plant, vehicle=vehicle, arrays=(pack, offs, shp, dc), tables=tables)


def simulate_knobs(vehicle, cycle, knobs: Knobs, control, initial_soc, initial_temp_k,
                   ambient_temp_k=None, grade_rad=None, cache=None, loop="compiled"):
    """The plant under an imposed control, with the knobs' changes.

    Parameters
    ----------
    control : tuple (on, command_w) of ndarray, or None
        APU on (0/1) and commanded power [W] per step; None: no APU.

    Returns
    -------
    sig : ndarray (n-1, N_SIGNALS), states : ndarray (n, N_STATE), demand : Demand
    """
    vehicle = modified_vehicle(vehicle, knobs, ambient_temp_k)
    plant = _cached_plant(vehicle, cycle, grade_rad, knobs, cache)
    d = plant.demand
    p_bus = bus_power_w(d, knobs)
    x0 = plant.initial_state(initial_soc, temp_k=initial_temp_k)
    controls = np.zeros((d.n_steps, N_CONTROL))
    if control is not None:
        on, cmd = control
        power = first_order_lag(cmd, on, d.dt_s, knobs.apu_tau_s) if knobs.apu_tau_s > 0 else cmd
        controls[:, CONTROL_MODE], controls[:, CONTROL_POWER], controls[:, CONTROL_KEEP_ON] = \
            on, power, on
    # The imposed-control supervisor, in the compiled loop or in the Python loop.
    supervisor = Imposed(controls, name="replay")
    supervisor.reset(plant, initial_soc)
    sig, states, _ = loop_arrays(plant, supervisor, x0, IMPOSED if loop == "compiled" else None,
                                 bus_power_w=p_bus)
    return sig, states, d


def sensor_outputs(sig, states, demand, knobs: Knobs, names, soc_reported0, rated_capacity_c,
                   battery=None):
    """What the sensors would report: the named measured signals from a simulated run.

    The BMS SOC is a coulomb count of the (sensed) current at the rated
    capacity; the current sensor has its gain and offset, (1 + gain) I +
    offset, and the BMS counts that; the terminal voltage and a logged
    ``battery_power_w`` are the true ones (their own sensors: the power of a
    power analyser, not V times the sensed current); the cold-start penalty
    multiplies the fuel flow. ``battery``: the model's pack, whose own OCV
    hysteresis applies when the knobs set none (:func:`hysteresis_of`).
    """
    out = {}
    dt = demand.dt_s
    true_current, voltage = with_hysteresis(sig, states, dt, knobs, battery)
    current = true_current * (1.0 + knobs.current_gain) + knobs.current_offset_a
    fuel_g_s = sig[:, S_FUEL] * 1000.0
    if knobs.cold_penalty > 0.0:
        warm = engine_warmth(sig[:, S_APU_ON], dt, knobs.warmup_s)
        fuel_g_s = fuel_g_s * (1.0 + knobs.cold_penalty * (1.0 - warm))
    for name in names:
        if name == "battery_voltage_v":
            out[name] = voltage
        elif name == "battery_current_a":
            out[name] = current
        elif name == "battery_power_w":
            out[name] = sig[:, S_PBATT]
        elif name in ("fc_power_w", "apu_power_w"):
            out[name] = sig[:, S_PAPU]
        elif name == "fc_current_a":
            out[name] = sig[:, S_ISTACK]
        elif name == "fc_voltage_v":
            out[name] = sig[:, S_VSTACK]
        elif name in ("h2_rate_gps", "fuel_rate_gps"):
            out[name] = fuel_g_s
        elif name in ("h2_mass_g", "fuel_mass_g"):
            out[name] = np.cumsum(fuel_g_s * dt)
        elif name == "engine_on":
            out[name] = sig[:, S_APU_ON]
        elif name == "aux_power_w":
            out[name] = demand.auxiliary_power_w
        elif name == "soc":
            out[name] = soc_reported0 - np.cumsum(current * dt) / rated_capacity_c
        elif name == "battery_temp_c":
            out[name] = states[1:, TEMP] - KELVIN
    for name, values in out.items():
        if not np.all(np.isfinite(values)):
            out[name] = np.nan_to_num(values, nan=1e9, posinf=1e9, neginf=-1e9)
    return out


def _open_loop_command(supervisor, time_s, initial_soc):
    """APU power command [W] per step of a supervisor whose decision depends on time only.

    Mode 1 (power ``a``) gives its power, any other mode 0; the caller turns
    it into (on, power) rows as it does a measured command.
    """
    supervisor.reset(None, initial_soc)
    state = np.array([initial_soc, 0.0, 0.0, 0.0])
    cmd = np.zeros(time_s.size)
    for k, t in enumerate(time_s):
        u = supervisor.step(Observation(k, float(t), initial_soc, 0.0, state))
        cmd[k] = u[CONTROL_POWER] if u[CONTROL_MODE] == ApuMode.AT_POWER else 0.0
    return cmd


def _meta_float(meta, key):
    try:
        return float(meta[key])
    except ValueError:
        raise EmsInputError(f"header key '{key}' must be a number, got {meta[key]!r}",
                            parameter=key) from None


def _strategy_params(meta) -> dict:
    text = meta.get("strategy_params", "").strip()
    params = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        try:
            params[key.strip()] = float(value)
        except ValueError:
            raise EmsInputError(f"strategy_params: expected name=value, got {item!r}",
                                parameter="strategy_params") from None
    return params
