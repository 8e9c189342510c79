"""The extended model: the vehicle file of the diagnosed vehicle with the fitted effects.

:func:`extended_vehicle` applies the winning knobs once, with the replays'
own functions, and :func:`extended_vehicle_data` writes that vehicle through
``Vehicle.to_dict`` (:mod:`ems.powertrains.serialise`), so that ``ems
simulate`` and ``ems bench`` run exactly the fitted model like any preset:
battery resistance, capacity, OCV, polarisation branch and electro-thermal
level; body mass, rolling resistance and drag; auxiliaries; regenerative
braking; the converter bypass; the fuel-cell curve; the motor efficiency;
the OCV hysteresis (``battery.hysteresis_v``: the replay applies it, the
quasi-static plant has no state for it, and a note says so); an engine's
on-vehicle behaviour and the transmission. Effects that are not vehicle
parameters (road grade, APU ramp, a genset's cold start, a current sensor's
offset and gain) are returned as notes: the grade goes into a cycle CSV, the
others belong to the supervisor or the sensor.
"""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from ems.components.electric_machine import efficiency_scaled
from ems.diagnosis.replay import NOMINAL, Knobs, modified_vehicle

NOT_IN_TOML = {
    "grade_scale": "road grade is a property of the route: written as grade_rad into "
                   "cycle_with_grade.csv (from the measured elevation)",
    "apu_tau_s": "APU ramp: a supervisor/actuator dynamic, not a vehicle parameter (the "
                 "thermostatic supervisor has a generator ramp parameter)",
    "current_offset_a": "current-sensor offset: a measurement error; recalibrate the sensor "
                        "(the vehicle model is unchanged)",
    "current_gain": "current-sensor gain: a measurement error; recalibrate the sensor (the "
                    "vehicle model is unchanged)",
    "hysteresis_v": "OCV hysteresis: written as battery.hysteresis_v / hysteresis_charge_ah; "
                    "the diagnosis replay applies it, the quasi-static plant of ems simulate "
                    "carries no hysteresis state and runs the pack without it",
    "cold_penalty": "engine warm-up fuel penalty: in the vehicle schema for conventional "
                    "vehicles only (engine.cold_fuel_factor); for a genset the fitted values "
                    "are in the report",
}


def extended_vehicle(vehicle, knobs: Knobs, ambient_temp_k: float | None = None):
    """The model the diagnosis fitted: ``vehicle`` with every knob that is a vehicle parameter.

    The replays' own functions apply the knobs (:func:`ems.diagnosis.replay.modified_vehicle`,
    :func:`ems.diagnosis.conventional.modified_conventional` for an engine on the
    wheels), so what is written is what was fitted. The one knob the battery
    replay applies outside the vehicle, the motor/inverter efficiency (to the
    DC-bus demand, :func:`ems.diagnosis.replay.bus_power_w`), is written into
    the motor map by the same rule (:func:`ems.components.electric_machine.efficiency_scaled`).
    """
    if vehicle.kind == "conventional":
        from ems.diagnosis.conventional import modified_conventional
        return modified_conventional(vehicle, knobs)
    out = modified_vehicle(vehicle, knobs, ambient_temp_k)
    if knobs.motor_efficiency_scale != 1.0 and out.motor is not None:
        out = replace(out, motor=efficiency_scaled(out.motor, knobs.motor_efficiency_scale))
    return out


def _changed_knobs(knobs: Knobs) -> str:
    return ", ".join(f"{f.name} = {getattr(knobs, f.name):.4g}" if isinstance(
        getattr(knobs, f.name), float) else f"{f.name} = {getattr(knobs, f.name)}"
        for f in fields(knobs) if getattr(knobs, f.name) != getattr(NOMINAL, f.name))


def extended_vehicle_data(data: dict, vehicle, knobs: Knobs, *, name: str,
                          evidence: str, ambient_temp_k: float | None = None):
    """The vehicle file of the extended model (:func:`extended_vehicle`); (data, notes).

    Written through :meth:`ems.powertrains.vehicle.Vehicle.to_dict` (every
    component in its table form, so it reads back as the fitted vehicle). From
    ``data``, the parsed file of the model under diagnosis, come its
    description and sources; every value the fit changed gets a source naming
    the fitted knobs. ``notes`` lists the fitted effects that are not vehicle
    parameters.
    """
    ext = extended_vehicle(vehicle, knobs, ambient_temp_k)
    out = ext.to_dict()
    out["name"] = name
    out["description"] = (data.get("description", vehicle.description) + " (extended by ems "
                          f"diagnose: {evidence})").strip()
    nominal = vehicle.to_dict()
    sources = {**dict(data.get("sources", {})), **out.get("sources", {})}
    fitted = f"ems diagnose: fitted ({_changed_knobs(knobs)})"
    for section, values in out.items():
        if isinstance(values, dict) and section != "sources":
            for key, value in values.items():
                if nominal.get(section, {}).get(key) != value:
                    sources[f"{section}.{key}"] = fitted
    out["sources"] = sources
    notes = []
    for knob, text in NOT_IN_TOML.items():
        if knob == "cold_penalty" and vehicle.kind == "conventional":
            continue  # the engine's warm-up (engine.cold_fuel_factor)
        if getattr(knobs, knob) != getattr(NOMINAL, knob):
            notes.append(text)
    return out, notes


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if v == float("inf"):
            return "inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def write_vehicle_toml(data: dict, path, header: str = "") -> Path:
    """Write vehicle TOML data (scalars first, then sections; ``sources`` last)."""
    path = Path(path)
    lines = [f"# {line}" for line in header.splitlines()]
    for key, value in data.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {_toml_value(value)}")
    def table(name, values):
        lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in values.items()
                     if not isinstance(v, dict))
        for k, v in values.items():  # nested tables ([variants.fit.motor])
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for key, value in data.items():
        if isinstance(value, dict) and key != "sources":
            table(key, value)
    if "sources" in data:
        lines.append("")
        lines.append("[sources]")
        for k, v in data["sources"].items():
            lines.append(f"{json.dumps(k)} = {json.dumps(v)}")
    path.write_text("\n".join(lines) + "\n")
    return path
