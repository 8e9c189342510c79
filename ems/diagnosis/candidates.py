"""The library of candidate model extensions: physical effects with few, bounded parameters.

Each :class:`Candidate` maps its parameters to :class:`~ems.diagnosis.replay.Knobs`
(a change of the vehicle's component parameters, a small extra dynamic, or a
sensor effect), says when it applies to a model and a run, where the
optimiser starts, and which realistic range the validation suite draws its
hidden values from. Bounds are in the parameters' own units and documented in
``docs/diagnosis.md``.

References
----------
Seed 000 (AGV: A/C duty cycle, DC/DC step-up bypass, compressor), seed 001
(Mobypost: battery ageing, constant efficiencies, auxiliaries, coulomb
counting), seed 003 (generator ramp).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ems.diagnosis.replay import Knobs, ReplayModel


@dataclass(frozen=True)
class Parameter:
    """A fitted parameter.

    Attributes
    ----------
    name : str
        With its unit (``r1_ohm``, ``tau_s``).
    lower, upper : float
        Fitting bounds.
    realistic : tuple of float
        Range the validation suite draws hidden values from.
    identifiable : bool
        Whether the suite checks the fitted value (some are not separable
        from the signals given; see ``docs/diagnosis.md``).
    """

    name: str
    lower: float
    upper: float
    realistic: tuple
    identifiable: bool = True


@dataclass(frozen=True)
class Candidate:
    """One physical effect.

    Attributes
    ----------
    name : str
    description : str
    parameters : tuple of Parameter (built per model by ``make_parameters``)
    knobs : callable(dict) -> dict
        Parameter values -> :class:`Knobs` fields.
    applies : callable(ReplayModel) -> str or None
        None when the effect can be judged on this model and run, else why not.
    starts : callable(ReplayModel, list of Parameter) -> list of ndarray
        Start points of the optimiser (several where the problem is multimodal).
    separating_signal : str
        The measurement that tells this effect from its look-alikes.
    group : str
        Component group (battery, load, road load, ...), for the report.
    """

    name: str
    description: str
    make_parameters: Callable
    knobs: Callable
    applies: Callable
    starts: Callable | None = None
    separating_signal: str = ""
    group: str = ""

    def parameters(self, model: ReplayModel) -> tuple:
        return tuple(self.make_parameters(model))

    def start_points(self, model, params) -> list:
        if self.starts is not None:
            return [np.asarray(s, float) for s in self.starts(model, params)]
        return [np.array([_mid(p) for p in params])]


def _mid(p: Parameter) -> float:
    lo, hi = p.realistic
    return float(np.clip(0.5 * (lo + hi), p.lower, p.upper))


# ------------------------------------------------------------ applicability
def _needs(*signals, any_of=True):
    def check(model: ReplayModel):
        present = [s for s in signals if s in model.compared]
        if (any_of and not present) or (not any_of and len(present) < len(signals)):
            return f"needs measured {' or '.join(signals) if any_of else ' and '.join(signals)}"
        return None
    return check


def _all(*checks):
    def check(model):
        for c in checks:
            why = c(model)
            if why:
                return why
        return None
    return check


def _kind(*kinds):
    def check(model):
        return None if model.vehicle.kind in kinds else f"needs a {' or '.join(kinds)} vehicle"
    return check


def _apu_commanded(model):
    if model.impose not in ("fc_command_w", "apu_command_w") and not (
            model.impose is None and model.data.meta.get("strategy") == "fixed_power"):
        return "needs the APU driven by its command (fc_command_w, apu_command_w or fixed_power)"
    return None


def _has_regen(model):
    return None if model.vehicle.regen.fraction > 0 else \
        "the model has no regenerative braking to limit"


def _bypass_absent(model):
    d = model.vehicle.dcdc
    if d is None or not d.present:
        return "needs a fuel-cell vehicle with a DC/DC converter"
    return "the model has the bypass already" if d.step_up_bypass else None


def _elevation(model):
    return None if model.has_elevation else "needs a measured elevation_m profile that varies"


def _thermal(model):
    b = model.vehicle.battery
    if b.level == "thermal":
        return "the model is electro-thermal already"
    if "battery_temp_c" in model.compared or abs(model.ambient_temp_k - b.reference_temp_k) > 3:
        return None
    return "needs battery_temp_c or an ambient temperature away from the reference"


# ------------------------------------------------------------- the library
def _battery_rc_params(m):
    r0 = float(np.mean(m.vehicle.battery.r_discharge_ohm))
    return (Parameter("r1_ohm", 0.02 * r0, 6.0 * r0, (0.4 * r0, 2.5 * r0)),
            Parameter("tau_s", 5.0, 3000.0, (60.0, 1200.0)))


def _battery_rc_starts(m, p):
    r0 = float(np.mean(m.vehicle.battery.r_discharge_ohm))
    return [np.array([r0, 100.0]), np.array([r0, 800.0])]


def _ocv_params(m):
    ocv = float(np.mean(m.vehicle.battery.ocv_v))
    return (Parameter("ocv_offset_v", -0.06 * ocv, 0.06 * ocv, (-0.03 * ocv, 0.03 * ocv)),)


def _aux_const_params(m):
    base = m.vehicle.auxiliary.constant_power_w
    return (Parameter("aux_power_w", -base, 5000.0, (150.0, 1500.0)),)


def _aux_duty_params(m):
    return (Parameter("high_power_w", 0.0, 5000.0, (400.0, 1500.0)),
            Parameter("period_s", 60.0, 1800.0, (150.0, 600.0)),
            Parameter("duty", 0.05, 0.95, (0.3, 0.7)),
            Parameter("phase_fraction", 0.0, 1.0, (0.0, 1.0), identifiable=False))


def _aux_duty_knobs(v):
    return {"aux_duty": (v["high_power_w"], v["period_s"], v["duty"],
                         v["phase_fraction"] * v["period_s"])}


def _aux_duty_starts(m, params):
    """Square waves fitted to the model-to-measurement power residual (grid search)."""
    from ems.diagnosis.residual import power_residual
    r, t = power_residual(m)
    aux = m.vehicle.auxiliary
    if aux.high_power_w != aux.low_power_w:
        base = [np.array([aux.high_power_w - aux.low_power_w, aux.period_s, aux.duty,
                          (aux.phase_s % aux.period_s) / aux.period_s])]
    else:
        base = []
    if r is None:
        return base + [np.array([800.0, p, 0.5, f]) for p in (200.0, 500.0) for f in (0.0, 0.5)]
    if aux.high_power_w != aux.low_power_w:
        # Residual against the model's own duty cycle: add it back so that the
        # search sees the whole duty-cycled load.
        r = r + (aux_series(t, aux.high_power_w - aux.low_power_w, aux.period_s, aux.duty,
                            aux.phase_s))
    periods = np.geomspace(60.0, 1800.0, 70)
    duties = np.linspace(0.1, 0.9, 9)
    phases = np.linspace(0.0, 1.0, 24, endpoint=False)
    r = r - np.mean(r)
    best = []
    for period in periods:
        pos = np.mod(t, period) / period
        # Every (duty, phase) square wave of this period at once.
        sq = (np.mod(pos[None, None, :] - phases[None, :, None], 1.0)
              < duties[:, None, None]).astype(float)
        sq -= sq.mean(axis=2, keepdims=True)
        den = np.einsum("ijk,ijk->ij", sq, sq)
        num = sq @ r
        with np.errstate(divide="ignore", invalid="ignore"):
            h = np.where(den > 0, num / den, 0.0)
        gain = np.where(h > 0, h * num, 0.0)
        i, j = np.unravel_index(np.argmax(gain), gain.shape)
        best.append((float(gain[i, j]), float(h[i, j]), period, duties[i], phases[j]))
    best.sort(reverse=True)
    starts = [np.array([min(b[1], 4900.0), b[2], b[3], b[4]]) for b in best[:2]]
    return starts + base


def aux_series(t, high_w, period_s, duty, phase_s):
    pos = np.mod(t - phase_s, period_s) / period_s
    return np.where(pos < duty, high_w, 0.0)


def _regen_params(m):
    f = m.vehicle.regen.fraction
    return (Parameter("regen_fraction", 0.0, f, (0.0, 0.6 * f)),)


def _offset_params(m):
    c = m.vehicle.battery.capacity_ah
    return (Parameter("current_offset_a", -0.05 * c, 0.05 * c, (0.004 * c, 0.02 * c)),)


def _offset_starts(m, p):
    c = m.vehicle.battery.capacity_ah
    return [np.array([0.01 * c]), np.array([-0.01 * c])]


def _ocv_starts(m, p):
    ocv = float(np.mean(m.vehicle.battery.ocv_v))
    return [np.array([0.01 * ocv]), np.array([-0.01 * ocv])]


def _one(name, lo, hi, realistic, identifiable=True):
    return lambda m: (Parameter(name, lo, hi, realistic, identifiable),)


def _key(knob, param):
    return lambda v: {knob: v[param]}


CANDIDATES: dict[str, Candidate] = {}


def _add(c: Candidate):
    CANDIDATES[c.name] = c
    return c


_add(Candidate(
    "battery_rc", "battery polarisation R1 || C1 missing or mis-sized (Thevenin branch)",
    _battery_rc_params, lambda v: {"r1_ohm": v["r1_ohm"], "tau_s": v["tau_s"]},
    _needs("battery_voltage_v"), _battery_rc_starts,
    "battery voltage after a current step (the relaxation, not only the level)", "battery"))
_add(Candidate(
    "battery_resistance", "battery internal resistance above nominal (ageing)",
    _one("r0_scale", 0.3, 5.0, (1.3, 2.5)), _key("r0_scale", "r0_scale"),
    _needs("battery_voltage_v"), None, "battery voltage against current", "battery"))
_add(Candidate(
    "capacity_fade", "battery capacity below rated (fade): OCV falls faster with charge",
    _one("capacity_scale", 0.3, 1.2, (0.6, 0.85)), _key("capacity_scale", "capacity_scale"),
    _needs("battery_voltage_v"), lambda m, p: [np.array([0.9]), np.array([0.6])],
    "a rest (OCV) voltage at two SOCs, or a full-to-empty charge count", "battery"))
_add(Candidate(
    "battery_thermal", "temperature-dependent battery resistance (cold pack warming up)",
    _one("temp_beta_per_k", 0.0, 0.12, (0.02, 0.06)), _key("temp_beta_per_k", "temp_beta_per_k"),
    _all(_needs("battery_voltage_v"), _thermal), lambda m, p: [np.array([0.03])],
    "battery_temp_c (the warm-up that separates it from constant ageing)", "battery"))
_add(Candidate(
    "ocv_offset", "open-circuit voltage curve offset", _ocv_params,
    _key("ocv_offset_v", "ocv_offset_v"), _needs("battery_voltage_v"), _ocv_starts,
    "battery voltage at rest", "battery"))
_add(Candidate(
    "aux_constant", "constant auxiliary load missing", _aux_const_params,
    _key("aux_constant_w", "aux_power_w"), lambda m: None,
    lambda m, p: [np.array([300.0])], "aux_power_w (or battery power at standstill)", "load"))
_add(Candidate(
    "aux_duty", "duty-cycled auxiliary load (on/off compressor, A/C: seed 000)",
    _aux_duty_params, _aux_duty_knobs, lambda m: None, _aux_duty_starts,
    "aux_power_w", "load"))
_add(Candidate(
    "vehicle_mass", "vehicle mass different from nominal",
    _one("mass_scale", 0.5, 2.0, (1.15, 1.5)), _key("mass_scale", "mass_scale"),
    lambda m: None, lambda m, p: [np.array([1.2])],
    "motor power during accelerations against cruising", "road load"))
_add(Candidate(
    "rolling_resistance", "rolling resistance different from nominal",
    _one("crr_scale", 0.2, 4.0, (1.3, 2.0)), _key("crr_scale", "crr_scale"),
    lambda m: None, lambda m, p: [np.array([1.5])], "motor power at constant low speed",
    "road load"))
_add(Candidate(
    "aero_drag", "aerodynamic drag different from nominal",
    _one("cd_scale", 0.2, 4.0, (1.3, 2.0)), _key("cd_scale", "cd_scale"),
    lambda m: None, lambda m, p: [np.array([1.5])], "motor power at constant high speed",
    "road load"))
_add(Candidate(
    "road_grade", "road grade not modelled (grade from the measured elevation)",
    _one("grade_scale", 0.0, 2.0, (1.0, 1.0)), _key("grade_scale", "grade_scale"),
    _elevation, lambda m, p: [np.array([0.8])], "elevation_m", "road load"))
_add(Candidate(
    "regen_limited", "regenerative braking limited or absent", _regen_params,
    _key("regen_fraction", "regen_fraction"), _has_regen, lambda m, p: [np.array(
        [0.5 * p[0].upper])], "battery current while braking", "drivetrain"))
_add(Candidate(
    "dcdc_bypass", "DC/DC step-up converter bypassed below the stack voltage (seed 000)",
    lambda m: (), lambda v: {"dcdc_bypass": True}, _bypass_absent, lambda m, p: [np.array([])],
    "fc_voltage_v against battery_voltage_v", "fuel cell"))
_add(Candidate(
    "fc_degradation", "fuel-cell voltage degradation (polarisation curve lower)",
    _one("fc_voltage_scale", 0.7, 1.05, (0.85, 0.95)), _key("fc_voltage_scale",
                                                            "fc_voltage_scale"),
    _all(_kind("fuel_cell"), _needs("fc_voltage_v", "fc_current_a", "h2_rate_gps", "h2_mass_g")),
    lambda m, p: [np.array([0.95])], "fc_voltage_v", "fuel cell"))
_add(Candidate(
    "apu_ramp", "APU start-up and ramp dynamics (first-order lag behind the command, seed 003)",
    _one("apu_tau_s", 0.5, 120.0, (5.0, 40.0)), _key("apu_tau_s", "apu_tau_s"),
    _all(_apu_commanded, _needs("fc_power_w", "apu_power_w", "fc_current_a", "h2_rate_gps",
                                "fuel_rate_gps")),
    lambda m, p: [np.array([3.0]), np.array([30.0])], "fc_power_w / apu_power_w", "APU"))
_add(Candidate(
    "cold_start", "engine cold-start / warm-up fuel penalty",
    lambda m: (Parameter("cold_penalty", 0.0, 1.5, (0.15, 0.5)),
               Parameter("warmup_s", 30.0, 2000.0, (150.0, 600.0))),
    lambda v: {"cold_penalty": v["cold_penalty"], "warmup_s": v["warmup_s"]},
    _all(_kind("series"), _needs("fuel_rate_gps", "fuel_mass_g")),
    lambda m, p: [np.array([0.3, 200.0]), np.array([0.3, 800.0])], "fuel_rate_gps", "APU"))
_add(Candidate(
    "motor_efficiency", "motor or inverter efficiency below its map",
    _one("motor_efficiency_scale", 0.6, 1.1, (0.85, 0.94)),
    _key("motor_efficiency_scale", "motor_efficiency_scale"), lambda m: None,
    lambda m, p: [np.array([0.92])], "motor (inverter) DC power or regenerative braking",
    "drivetrain"))
_add(Candidate(
    "current_offset", "current-sensor offset (SOC drift in coulomb counting)", _offset_params,
    _key("current_offset_a", "current_offset_a"),
    _needs("battery_current_a", "soc"), _offset_starts,
    "battery_current_a at standstill with everything off", "sensor"))


def knobs_for(effects: dict, base: Knobs | None = None, model=None) -> Knobs:
    """Knobs for ``{candidate name: {parameter: value}}`` (the synthetic-data effects too)."""
    from dataclasses import replace
    knobs = base or Knobs()
    for name, values in effects.items():
        knobs = replace(knobs, **CANDIDATES[name].knobs(values))
    return knobs


# --------------------------------------------- engine-only (conventional) vehicles
def _has_battery(model):
    return None if model.vehicle.kind != "conventional" else \
        "acts on the DC bus; a conventional vehicle has none"


def _conventional(model):
    return None if model.vehicle.kind == "conventional" else "needs a conventional vehicle"


def _fuel_measured(model):
    return None if ("fuel_rate_gps" in model.compared or "fuel_mass_g" in model.compared) else \
        "needs measured fuel_rate_gps or fuel_mass_g"


def _warmup_absent(model):
    ov = model.vehicle.engine.on_vehicle
    if ov is not None and ov.warmup is not None and ov.warmup.cold_fuel_factor > 0:
        return "the model has a warm-up penalty already"
    return None


# Bus-side effects do not apply to an engine-only vehicle (its electrical load is
# the engine's accessory load, engine_accessory below).
for _name in ("aux_constant", "aux_duty", "motor_efficiency", "regen_limited"):
    _c = CANDIDATES[_name]
    CANDIDATES[_name] = Candidate(_c.name, _c.description, _c.make_parameters, _c.knobs,
                                  _all(_has_battery, _c.applies), _c.starts,
                                  _c.separating_signal, _c.group)

_ENGINE = _all(_conventional, _fuel_measured)


def _accessory_w(vehicle) -> float:
    """The model's accessory load [W] (0 without an engine on the wheels)."""
    e = vehicle.engine
    return e.on_vehicle.accessory_load_w if e is not None and e.on_vehicle is not None else 0.0
_add(Candidate(
    "engine_efficiency", "engine efficiency different from its map (Willans slope e)",
    _one("engine_efficiency_scale", 0.6, 1.5, (0.85, 0.95)),
    _key("engine_efficiency_scale", "engine_efficiency_scale"), _ENGINE,
    lambda m, p: [np.array([0.95]), np.array([1.1])],
    "fuel flow against engine power under load (the slope), not at idle", "engine"))
_add(Candidate(
    "engine_friction", "engine friction above the map's (Willans offset, torque while fuelled)",
    _one("engine_friction_nm", -30.0, 60.0, (5.0, 20.0)),
    _key("engine_friction_nm", "engine_friction_nm"), _ENGINE,
    lambda m, p: [np.array([5.0]), np.array([-5.0])],
    "fuel flow at light load and high engine speed (cruising in a low gear)", "engine"))
_add(Candidate(
    "idle_fuel", "idle fuel rate different from the model's",
    _one("idle_fuel_scale", 0.2, 4.0, (1.2, 1.8)), _key("idle_fuel_scale", "idle_fuel_scale"),
    _ENGINE, lambda m, p: [np.array([1.3]), np.array([0.8])],
    "fuel flow at standstill (the engine idling, no load)", "engine"))
_add(Candidate(
    "fuel_cutoff", "deceleration fuel cut-off only above an engine speed (idle fuel below it)",
    _one("cutoff_min_speed_rad_s", 0.0, 300.0, (100.0, 160.0)),
    _key("cutoff_min_speed_rad_s", "cutoff_min_speed_rad_s"), _ENGINE,
    lambda m, p: [np.array([s]) for s in np.linspace(0.0, 300.0, 6)],
    "fuel flow while braking, against engine speed (zero above the threshold)", "engine"))
_add(Candidate(
    "engine_accessory", "accessory mechanical load on the crankshaft (alternator, pumps, A/C)",
    lambda m: (Parameter("accessory_load_w", -_accessory_w(m.vehicle), 4000.0,
                         (300.0, 1500.0)),),
    _key("accessory_load_w", "accessory_load_w"), _ENGINE,
    lambda m, p: [np.array([400.0]), np.array([-100.0])],
    "fuel flow at idle and while driving alike (a constant power, not a torque or an idle rate)",
    "engine"))
_add(Candidate(
    "engine_warmup", "engine warm-up fuel penalty (cold start; coolant temperature when logged)",
    lambda m: (Parameter("cold_penalty", 0.0, 1.5, (0.15, 0.5)),
               Parameter("warmup_s", 30.0, 2000.0, (150.0, 600.0))),
    lambda v: {"cold_penalty": v["cold_penalty"], "warmup_s": v["warmup_s"]},
    _all(_ENGINE, _warmup_absent),
    lambda m, p: [np.array([0.3, 200.0]), np.array([0.3, 800.0])],
    "fuel flow early in the run against late (or against coolant_temp_c)", "engine"))
_add(Candidate(
    "transmission_efficiency", "transmission efficiency different from nominal",
    _one("transmission_efficiency_scale", 0.7, 1.05, (0.9, 0.97)),
    _key("transmission_efficiency_scale", "transmission_efficiency_scale"), _ENGINE,
    lambda m, p: [np.array([0.95])],
    "fuel flow in proportion to wheel power (not at idle, not a road-load shape)", "drivetrain"))
def _gear_not_logged(model):
    if not model.vehicle.transmission.is_manual:
        return "the model has one gear"
    return "the gear is logged (imposed)" if getattr(model, "gear_logged", False) else None


_add(Candidate(
    "shift_speed", "shift behaviour: the lowest engine speed a gear is driven at (no gear logged)",
    _one("shift_min_speed_rad_s", 60.0, 300.0, (100.0, 180.0)),
    _key("shift_min_speed_rad_s", "shift_min_speed_rad_s"), _all(_ENGINE, _gear_not_logged),
    lambda m, p: [np.array([s]) for s in (90.0, 130.0, 170.0, 210.0)],
    "engine_speed_rad_s when logged; else fuel at light load in the gears chosen", "drivetrain"))
_add(Candidate(
    "converter_slip", "torque converter slipping at low gearbox speed (launches, creeping)",
    _one("converter_slip_speed_rad_s", 0.0, 300.0, (120.0, 200.0)),
    _key("converter_slip_speed_rad_s", "converter_slip_speed_rad_s"),
    _all(_ENGINE, lambda m: None if m.vehicle.transmission.is_manual else
         "the model has one gear"),
    lambda m, p: [np.array([s]) for s in (100.0, 150.0, 200.0, 250.0)],
    "fuel (and engine_speed_rad_s) in launches from standstill against steady driving",
    "drivetrain"))
_add(Candidate(
    "converter_lockup", "no deceleration fuel cut-off below a vehicle speed (lock-up open)",
    _one("lockup_min_speed_mps", 0.0, 20.0, (4.0, 9.0)),
    _key("lockup_min_speed_mps", "lockup_min_speed_mps"), _ENGINE,
    lambda m, p: [np.array([s]) for s in (3.0, 6.0, 9.0, 13.0)],
    "fuel while braking against vehicle speed (idle below the threshold, zero above)",
    "drivetrain"))
_add(Candidate(
    "road_load_abc", "road load off by A' + C' v^2 (dynamometer coast-down form)",
    lambda m: (Parameter("road_force_n", -300.0, 600.0, (40.0, 150.0)),
               Parameter("road_force_per_mps2", -0.3, 0.6, (0.02, 0.1))),
    lambda v: {"road_force_n": v["road_force_n"], "road_force_per_mps2": v["road_force_per_mps2"]},
    lambda m: None, lambda m, p: [np.array([50.0, 0.03])],
    "power (or fuel) at steady low against steady high speed", "road load"))


# ------------------------------------------------------ battery: sensor gain, asymmetry
_add(Candidate(
    "current_gain", "current-sensor gain error (sensed current and SOC count scaled)",
    _one("current_gain", -0.15, 0.15, (0.01, 0.05)), _key("current_gain", "current_gain"),
    _all(_needs("battery_current_a"), _needs("battery_voltage_v", "soc", "battery_power_w")),
    lambda m, p: [np.array([0.02]), np.array([-0.02])],
    "the battery voltage against the logged current (the voltage follows the true current: "
    "a gain is a current the voltage does not answer, in proportion to the current) and the "
    "SOC drift in proportion to the charge moved, not to time (an offset)", "sensor"))
_add(Candidate(
    "charge_resistance", "battery resistance different while charging than discharging",
    _one("charge_resistance_scale", 0.3, 5.0, (1.3, 2.5)),
    _key("charge_resistance_scale", "charge_resistance_scale"),
    _all(_needs("battery_voltage_v"), _has_battery), lambda m, p: [np.array([1.5]),
                                                                   np.array([0.7])],
    "battery voltage against current while charging (regenerative braking) only", "battery"))


# ------------------------------------------------------------- battery: OCV hysteresis
def _hysteresis_params(m):
    ocv = float(np.mean(m.vehicle.battery.ocv_v))
    c = m.vehicle.battery.capacity_ah
    return (Parameter("hysteresis_v", 0.0, 0.03 * ocv, (0.002 * ocv, 0.006 * ocv)),
            Parameter("hysteresis_charge_ah", 0.002 * c, 0.3 * c, (0.01 * c, 0.05 * c)))


def _hysteresis_starts(m, p):
    ocv = float(np.mean(m.vehicle.battery.ocv_v))
    c = m.vehicle.battery.capacity_ah
    return [np.array([0.004 * ocv, 0.01 * c]), np.array([0.004 * ocv, 0.05 * c])]


_add(Candidate(
    "ocv_hysteresis", "open-circuit voltage hysteresis (OCV lower after discharging, higher "
    "after charging; Plett's one-state model)", _hysteresis_params,
    lambda v: {"hysteresis_v": v["hysteresis_v"],
               "hysteresis_charge_ah": v["hysteresis_charge_ah"]},
    _all(_needs("battery_voltage_v"), _has_battery), _hysteresis_starts,
    "battery voltage at the same SOC and current after charging against after discharging "
    "(an OCV offset is the same in both; a resistance scales with the current, the "
    "hysteresis does not)", "battery"))
