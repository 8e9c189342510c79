"""Synthetic measured data: a higher-fidelity run of the vehicle with a hidden effect.

The generator is not the diagnosis' own code path at its own resolution:

* it simulates at a finer step (default 0.1 s, the cycle resampled) with
  the effect's true dynamics (a true RC state, an electro-thermal battery
  with its temperature state, a duty-cycled compressor with its own period,
  a lagging APU, ...), using the plant's own components;
* then it applies sensors: sample-time jitter (the log is not on the
  model's grid), Gaussian noise and quantisation per signal, a BMS that
  counts the sensed current at the rated capacity;
* and samples the log at the logging interval (default 1 s).

``generator`` is a hook: any callable with the signature of
:func:`plant_generator` (fine cycle, vehicle, knobs, control, ...) -> fine
signals can replace it, e.g. a forward-dynamic model when one exists.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.cycles import DriveCycle, load as load_cycle
from ems.diagnosis.candidates import CANDIDATES, knobs_for
from ems.diagnosis.measured import write_measured
from ems.diagnosis.replay import KELVIN, modified_vehicle, sensor_outputs, simulate_knobs
from ems.errors import EmsInputError
from ems.powertrains.plant import S_APU_ON, S_IBATT, S_UBATT, SOC

#: Sensor models: signal -> (noise standard deviation, quantum) in the signal's unit.
NOISE = {
    "default": {
        "speed_mps": (0.005, 0.01), "battery_voltage_v": (0.05, 0.01),
        "battery_current_a": (0.2, 0.05), "soc": (0.0, 0.001), "fc_power_w": (5.0, 1.0),
        "fc_voltage_v": (0.05, 0.01), "fc_current_a": (0.1, 0.01), "h2_rate_gps": (5e-4, 1e-4),
        "apu_power_w": (20.0, 1.0), "fuel_rate_gps": (0.01, 0.001),
        "ambient_temp_c": (0.1, 0.1), "elevation_m": (0.1, 0.01), "battery_temp_c": (0.1, 0.1),
        "fc_command_w": (0.0, 1.0), "apu_command_w": (0.0, 1.0), "engine_on": (0.0, 1.0),
        "battery_power_w": (15.0, 1.0),
    },
    "none": {},
}
JITTER_FRACTION = {"default": 0.03, "none": 0.0}

#: Parameter aliases accepted by --effect (the seed 000 notation).
ALIASES = {"r1": "r1_ohm", "c1": "c1_f", "tau": "tau_s", "r0": "r0_scale"}


def parse_effects(texts) -> dict:
    """``["battery_rc:r1=0.016,c1=25000", ...]`` -> {name: {parameter: value}}.

    ``c1_f`` (capacitance) is turned into the candidate's ``tau_s = r1 c1``.
    """
    effects = {}
    for text in texts or []:
        name, _, rest = text.partition(":")
        name = name.strip()
        if name not in CANDIDATES:
            import difflib
            hint = difflib.get_close_matches(name, list(CANDIDATES), n=1)
            tip = f" Did you mean '{hint[0]}'?" if hint else ""
            raise EmsInputError(f"unknown effect '{name}'.{tip} Known: "
                                f"{', '.join(CANDIDATES)}", parameter="--effect")
        values = {}
        for item in filter(None, (s.strip() for s in rest.split(","))):
            key, sep, value = item.partition("=")
            key = ALIASES.get(key.strip(), key.strip())
            try:
                values[key] = float(value)
            except ValueError:
                raise EmsInputError(f"{name}: expected name=value, got {item!r}",
                                    parameter="--effect") from None
        if "c1_f" in values:
            values["tau_s"] = values.pop("c1_f") * values.get("r1_ohm", 0.0)
        effects[name] = values
    return effects


def complete_effects(effects: dict, vehicle) -> dict:
    """Fill missing parameters with the middle of their realistic range; check names."""
    out = {}
    for name, values in effects.items():
        params = CANDIDATES[name].parameters(_ParamContext(vehicle))
        known = {p.name for p in params}
        for key in values:
            if key not in known:
                raise EmsInputError(f"effect {name} has no parameter '{key}'; it has "
                                    f"{', '.join(sorted(known)) or 'none'}",
                                    parameter="--effect")
        full = {}
        for p in params:
            lo, hi = p.realistic
            full[p.name] = float(values.get(p.name, 0.5 * (lo + hi)))
        out[name] = full
    return out


class _ParamContext:
    """What a candidate's parameter bounds need to know: the vehicle."""

    def __init__(self, vehicle):
        self.vehicle = vehicle


@dataclass
class SynthRun:
    """A synthetic measured run: columns, metadata and the truth behind them."""

    time_s: np.ndarray
    speed_mps: np.ndarray
    signals: dict
    meta: dict
    truth: dict
    #: Steps the generator's own plant calls infeasible (battery beyond its limits,
    #: SOC outside its window, engine beyond its map), and the first reason.
    infeasible_steps: int = 0
    infeasible_reason: str = ""

    def write(self, path):
        precision = {"soc": 4, "engine_on": 0}
        return write_measured(path, self.time_s, self.speed_mps, self.signals, self.meta,
                              precision=precision)


def default_signals(vehicle) -> list[str]:
    if vehicle.kind == "conventional" or vehicle.battery is None:
        return ["fuel_rate_gps", "ambient_temp_c", "elevation_m"]
    names = ["battery_voltage_v", "battery_current_a", "soc", "ambient_temp_c", "elevation_m"]
    if vehicle.kind == "fuel_cell":
        names += ["fc_command_w", "fc_power_w", "fc_voltage_v", "fc_current_a", "h2_rate_gps"]
    elif vehicle.kind == "series":
        names += ["apu_command_w", "apu_power_w", "fuel_rate_gps", "engine_on"]
    return names


def default_command(vehicle, time_s, power_w=None):
    """The APU command of the run: fixed power (fuel cell, seed 000) or on/off blocks (genset).

    Returns (on, command_w) per step, or None without an APU.
    """
    n = time_s.size - 1
    t = time_s[1:]
    if vehicle.kind == "fuel_cell":
        p = 6000.0 if power_w is None else power_w
        return np.ones(n), np.full(n, p)
    if vehicle.kind == "series":
        p = 15000.0 if power_w is None else power_w
        duration = time_s[-1] - time_s[0]
        # Two runs of the genset: 10-40 % and 60-85 % of the log.
        on = (((t > 0.10 * duration) & (t < 0.40 * duration)) |
              ((t > 0.60 * duration) & (t < 0.85 * duration))).astype(float)
        return on, on * p
    return None


def plant_generator(cycle, vehicle, knobs, control, initial_soc, initial_temp_k, ambient_temp_k,
                    grade_rad, names, rated_capacity_c):
    """The default generator: the plant under the knobs at the fine step; sensor values."""
    sig, states, d = simulate_knobs(vehicle, cycle, knobs, control, initial_soc, initial_temp_k,
                                    ambient_temp_k, grade_rad)
    wanted = [n for n in names if n not in ("fc_command_w", "apu_command_w", "ambient_temp_c",
                                            "elevation_m")]
    out = sensor_outputs(sig, states, d, knobs, wanted, initial_soc, rated_capacity_c,
                         vehicle.battery)
    out["_apu_on"] = sig[:, S_APU_ON]
    out["_infeasible_steps"], out["_infeasible_reason"] = plant_infeasibility(
        modified_vehicle(vehicle, knobs, ambient_temp_k), sig, states)
    return out


def plant_infeasibility(vehicle, sig, states) -> tuple[int, str]:
    """Steps of a simulated run outside the battery's limits, and the first reason.

    The replay loop drives the plant through whatever the log asks; the
    limits ``ems simulate`` enforces (the battery's SOC window, current and
    voltage limits, ``ems.components.battery``) are checked here on the
    result, so that ``ems synth`` never writes an impossible run silently.
    """
    b = vehicle.battery
    if b is None:
        return 0, ""
    soc = states[1:, SOC]
    current = sig[:, S_IBATT]
    voltage = sig[:, S_UBATT]
    checks = (
        (~np.isfinite(current) | ~np.isfinite(voltage), "battery: no solution (power beyond "
                                                        "what the pack can deliver)"),
        ((soc < b.soc_min - 1e-6) | (soc > b.soc_max + 1e-6),
         f"battery: SOC outside its window [{b.soc_min:g}, {b.soc_max:g}]"),
        ((current > b.max_discharge_current_a * (1 + 1e-6)) |
         (current < -b.max_charge_current_a * (1 + 1e-6)),
         f"battery: current beyond its limits ({b.max_discharge_current_a:g} A discharge, "
         f"{b.max_charge_current_a:g} A charge)"),
        ((voltage < b.min_voltage_v - 1e-6) | (voltage > b.max_voltage_v + 1e-6),
         f"battery: terminal voltage outside [{b.min_voltage_v:g}, {b.max_voltage_v:g}] V"),
    )
    bad = np.zeros(current.size, bool)
    first_k, reason = None, ""
    for mask, text in checks:
        if mask.any():
            k = int(np.argmax(mask))
            if first_k is None or k < first_k:
                first_k, reason = k, text
            bad |= mask
    return int(bad.sum()), reason


def conventional_generator(cycle, vehicle, knobs, control, initial_soc, initial_temp_k,
                           ambient_temp_k, grade_rad, names, rated_capacity_c):
    """The generator of a conventional car: the plant's engine fuel at the fine step.

    The quasi-static demand (``ems.powertrains.demand``) gives the engine's
    fuel power; ``fuel_rate_gps`` and ``fuel_mass_g`` are its mass flow
    (with the cold-start penalty of the knobs over the engine's running time).
    Steps the engine map cannot deliver are counted as infeasible.
    """
    from ems.diagnosis.replay import engine_warmth, modified_vehicle
    from ems.powertrains.plant import build_plant
    truth = modified_vehicle(vehicle, knobs, ambient_temp_k)
    if grade_rad is not None and knobs.grade_scale:
        cycle = DriveCycle(cycle.name, cycle.time_s, cycle.speed_mps,
                           grade_rad=grade_rad * knobs.grade_scale)
    d = build_plant(truth, cycle).demand
    fuel = d.engine_fuel_power_w / truth.engine.fuel_lhv_j_per_kg * 1000.0
    on = np.ones(d.n_steps)
    if knobs.cold_penalty > 0.0:
        fuel = fuel * (1.0 + knobs.cold_penalty * (1.0 - engine_warmth(on, d.dt_s,
                                                                        knobs.warmup_s)))
    out = {}
    for name in names:
        if name == "fuel_rate_gps":
            out[name] = fuel
        elif name == "fuel_mass_g":
            out[name] = np.cumsum(fuel * d.dt_s)
        elif name in ("fc_command_w", "apu_command_w", "ambient_temp_c", "elevation_m"):
            continue
        else:
            raise EmsInputError(f"a conventional vehicle has no signal {name!r}",
                                parameter="signals")
    out["_apu_on"] = on
    bad = np.asarray(d.infeasible, bool)
    out["_infeasible_steps"] = int(bad.sum())
    out["_infeasible_reason"] = (f"engine: {d.reason[int(np.argmax(bad))] or 'beyond its map'}"
                                 if bad.any() else "")
    return out


def synthesize(vehicle, cycle, effects: dict | None = None, *, noise: str = "default",
               seed: int = 0, sample_time_s: float = 1.0, fine_step_s: float = 0.1,
               initial_soc: float | None = None, ambient_temp_c: float = 25.0,
               apu_power_w: float | None = None, grade_amplitude_m: float = 0.0,
               grade_wavelength_m: float = 800.0, signals=None,
               generator=plant_generator) -> SynthRun:
    """Measured-like data of ``vehicle`` on ``cycle`` with hidden ``effects``.

    Parameters
    ----------
    vehicle : Vehicle
    cycle : DriveCycle or str
    effects : dict
        {candidate name: {parameter: value}} (see :func:`parse_effects`).
        ``road_grade`` makes the road hilly: an elevation profile of
        ``grade_amplitude_m`` (default 6 m with the effect) over
        ``grade_wavelength_m`` that the truth drives on and the log records.
    noise : {"default", "none"}
        Sensor noise, quantisation and sample-time jitter, or none.
    seed : int
        Random seed of the noise and jitter.
    sample_time_s, fine_step_s : float
        Logging interval and generator step [s].
    ambient_temp_c : float
        Ambient (and initial battery) temperature [degC].
    apu_power_w : float, optional
        APU power command (fuel cell: fixed power, default 6 kW, at which the han_agv converter converts; genset:
        on/off blocks at this power, default 15 kW).
    signals : list of str, optional
        Columns to write (default :func:`default_signals`).
    generator : callable
        See :func:`plant_generator` (the hook for a forward-dynamic model).
    """
    if noise not in NOISE:
        raise EmsInputError(f"noise must be one of {', '.join(NOISE)}, got {noise!r}",
                            parameter="--noise")
    if not 0 < fine_step_s <= sample_time_s:
        raise EmsInputError("need 0 < fine step <= sample time", parameter="fine_step_s")
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    effects = complete_effects(effects or {}, vehicle)
    rng = np.random.default_rng(seed)
    fine = cycle.resample(fine_step_s)
    # A real vehicle cannot follow a piecewise-linear trace (steps in the
    # acceleration): the driver smooths it over about a second.
    w = max(int(round(1.0 / fine_step_s)), 1)
    smooth = np.convolve(np.pad(fine.speed_mps, (w // 2, w - 1 - w // 2), mode="edge"),
                         np.ones(w) / w, mode="valid")
    fine = DriveCycle(fine.name, fine.time_s - fine.time_s[0], np.maximum(smooth, 0.0))
    names = list(signals or default_signals(vehicle))
    soc0 = vehicle.initial_soc if initial_soc is None else float(initial_soc)
    ambient_k = ambient_temp_c + KELVIN
    # Elevation along the distance driven.
    dist = fine.cumulative_distance_m()
    amplitude = grade_amplitude_m or (6.0 if "road_grade" in effects else 0.0)
    elevation = 100.0 + amplitude * (np.sin(2 * np.pi * dist / grade_wavelength_m)
                                     + 0.4 * np.sin(2 * np.pi * dist / (0.37 * grade_wavelength_m)))
    k1, k2 = 2 * np.pi / grade_wavelength_m, 2 * np.pi / (0.37 * grade_wavelength_m)
    grade = np.arctan(amplitude * (k1 * np.cos(k1 * dist) + 0.4 * k2 * np.cos(k2 * dist))) \
        if amplitude else None
    knobs = knobs_for({k: v for k, v in effects.items() if k != "road_grade"})
    if "road_grade" in effects:
        from dataclasses import replace
        knobs = replace(knobs, grade_scale=effects["road_grade"].get("grade_scale", 1.0))
    control = default_command(vehicle, fine.time_s, apu_power_w)
    if vehicle.kind == "conventional" and generator is plant_generator:
        generator = conventional_generator
    fine_out = generator(fine, vehicle, knobs, control, soc0, ambient_k, ambient_k,
                         grade, names,
                         vehicle.battery.capacity_c if vehicle.battery is not None else 0.0)
    # Log times: the nominal grid with jitter.
    n_log = int(np.floor(fine.time_s[-1] / sample_time_s + 1e-9))
    jitter = JITTER_FRACTION[noise] * sample_time_s
    t_log = sample_time_s * np.arange(n_log + 1) + rng.uniform(-jitter, jitter, n_log + 1)
    t_log = np.clip(t_log, 0.0, fine.time_s[-1])
    t_log[0] = 0.0
    # Step signals: the fine step that contains the log time; states: interpolated.
    step_idx = np.clip(np.searchsorted(fine.time_s, t_log, side="left") - 1, 0,
                       fine.time_s.size - 2)
    out = {}
    for name in names:
        if name == "fc_command_w" or name == "apu_command_w":
            out[name] = control[1][step_idx]
        elif name == "ambient_temp_c":
            out[name] = np.full(t_log.size, ambient_temp_c)
        elif name == "elevation_m":
            out[name] = np.interp(t_log, fine.time_s, elevation)
        elif name in ("soc", "battery_temp_c", "h2_mass_g", "fuel_mass_g"):
            values = fine_out[name]
            start = soc0 if name == "soc" else (ambient_temp_c if name == "battery_temp_c"
                                                else 0.0)
            out[name] = np.interp(t_log, fine.time_s, np.concatenate(([start], values)))
        else:
            out[name] = fine_out[name][step_idx]
    if "speed_mps" in fine_out:  # the speed a forward model actually drove
        driven = np.concatenate(([fine.speed_mps[0]], fine_out["speed_mps"]))
        speed = np.interp(t_log, fine.time_s, driven)
    else:
        speed = np.interp(t_log, fine.time_s, fine.speed_mps)
    sensors = NOISE[noise]

    def sense(name, x):
        sd, q = sensors.get(name, (0.0, 0.0))
        if sd:
            x = x + rng.normal(0.0, sd, x.size)
        if q:
            x = np.round(x / q) * q
        return x

    speed = np.maximum(sense("speed_mps", speed), 0.0)
    out = {k: sense(k, v) for k, v in out.items()}
    if "soc" in out:
        out["soc"] = np.clip(out["soc"], 0.0, 1.0)
    for name in ("h2_rate_gps", "fuel_rate_gps", "fc_current_a"):
        if name in out:
            out[name] = np.maximum(out[name], 0.0)  # a flow meter does not read below 0
    if "engine_on" in out:
        out["engine_on"] = np.round(np.clip(out["engine_on"], 0, 1))
    meta = {"vehicle": vehicle.name, "cycle": cycle.name, "initial_soc": f"{soc0:g}",
            "sample_time_s": f"{sample_time_s:g}",
            "effect": "; ".join(f"{k}:" + ",".join(f"{p}={v:.6g}" for p, v in vals.items())
                                for k, vals in effects.items()) or "none",
            "noise": noise, "seed": str(seed),
            "description": f"synthetic: ems synth, generator step {fine_step_s:g} s"}
    if control is not None:
        meta["impose"] = "fc_command_w" if vehicle.kind == "fuel_cell" else "apu_command_w"
        if meta["impose"] not in out:
            meta["impose"] = "none"
            if vehicle.kind == "fuel_cell":
                meta["strategy"] = "fixed_power"
                meta["strategy_params"] = f"power_w={control[1][0]:g}"
    infeasible = fine_out.get("_infeasible_steps")
    if infeasible is None:
        infeasible = int(np.count_nonzero(fine_out.get("_codes", np.zeros(0))))
    return SynthRun(t_log, speed, out, meta, effects, int(infeasible),
                    fine_out.get("_infeasible_reason", ""))


class _TimedCommand:
    """A supervisor that replays a fixed (on, command) schedule (the forward generator's APU).

    The forward model closes its loop through a supervisor; the diagnosis
    replays the logged command, so the truth must run exactly that command.
    """

    name = "logged_command"
    applies_to = ("fuel_cell", "series")

    def __init__(self, time_s, on, command_w):
        self.time_s = np.asarray(time_s, float)
        self.on = np.asarray(on, float)
        self.command_w = np.asarray(command_w, float)

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        k = int(np.clip(np.searchsorted(self.time_s, obs.time_s - 1e-9) - 1, 0,
                        self.on.size - 1))
        on = float(self.on[k] > 0.5)
        return np.array([on, on * self.command_w[k], on])


def forward_generator(cycle, vehicle, knobs, control, initial_soc, initial_temp_k,
                      ambient_temp_k, grade_rad, names, rated_capacity_c, dynamics=None):
    """A generator that is not the replay: the forward-dynamic model (``ems.forward``).

    The PI driver follows the (smoothed) trace and the speed it actually
    drives is what the log records; the forward dynamics (fuel-cell power
    lag, APU start-up, genset speed ramp and inertia, compressor limit) are
    on. The effect's component changes are applied to the vehicle
    (:func:`ems.diagnosis.replay.modified_vehicle`), a lagging APU through
    the forward model's own fuel-cell lag, the OCV hysteresis and the sensor
    effects (current offset, current gain, BMS count) by
    :func:`ems.diagnosis.replay.sensor_outputs`, as in the replay.
    The motor-efficiency knob has no forward counterpart here and is refused.

    Same signature and return as :func:`plant_generator`, plus ``speed_mps``
    (the speed driven) and ``_infeasible_steps``.
    """
    from types import SimpleNamespace

    from ems.diagnosis.replay import modified_vehicle
    from ems.forward import ForwardDynamics, simulate_forward
    from ems.powertrains.plant import SIGNALS

    if knobs.motor_efficiency_scale != 1.0:
        raise EmsInputError("the forward generator has no motor-efficiency effect; use the "
                            "plant generator", parameter="generator")
    truth = modified_vehicle(vehicle, knobs, ambient_temp_k)
    if truth.battery is not None and initial_temp_k is not None:
        from dataclasses import replace as _replace
        truth = _replace(truth, battery=_replace(truth.battery, ambient_temp_k=ambient_temp_k))
    dyn = ForwardDynamics() if dynamics is None else dynamics
    if knobs.apu_tau_s > 0:
        from dataclasses import replace as _replace
        dyn = _replace(dyn, fuel_cell_lag=True, fuel_cell_time_constant_s=knobs.apu_tau_s)
    if grade_rad is not None and knobs.grade_scale:
        cycle = DriveCycle(cycle.name, cycle.time_s, cycle.speed_mps,
                           grade_rad=grade_rad * knobs.grade_scale)
    # The forward loop splits each cycle step into fine steps; the cycle is
    # already at the generator's step, so one fine step per cycle step.
    dt = float(np.min(np.diff(cycle.time_s)))
    strategy = None
    if truth.kind in ("fuel_cell", "series") and control is not None:
        strategy = _TimedCommand(cycle.time_s[1:], *control)
    res = simulate_forward(truth, cycle, strategy, dt_s=dt, dynamics=dyn,
                           initial_soc=initial_soc, loop="python" if strategy is not None
                           else "auto", store_fine=True)
    fine = res.fine
    n = res.fine_time_s.size - 1
    sig = np.column_stack([np.asarray(fine[s], float) for s in SIGNALS])
    states = np.asarray(res.fine_state, float)
    demand = SimpleNamespace(dt_s=np.diff(res.fine_time_s),
                             auxiliary_power_w=np.asarray(fine["auxiliary_power_w"], float))
    wanted = [nm for nm in names if nm not in ("fc_command_w", "apu_command_w",
                                               "ambient_temp_c", "elevation_m")]
    out = sensor_outputs(sig, states, demand, knobs, wanted, initial_soc, rated_capacity_c,
                         vehicle.battery)
    out["_apu_on"] = sig[:, S_APU_ON]
    out["speed_mps"] = np.asarray(fine["speed_mps"], float)
    out["_infeasible_steps"] = int(np.count_nonzero(res.result.codes))
    assert out["speed_mps"].size == n
    return out


#: Generators by name (``ems synth --generator``).
GENERATORS = {"plant": plant_generator, "forward": forward_generator}
