"""Replay of a conventional (engine-only) vehicle: speed in, fuel flow (and engine speed) out.

:class:`ConventionalReplayModel` has the interface of
:class:`ems.diagnosis.replay.ReplayModel` (``vehicle``, ``data``,
``compared``, ``targets``, ``masks``, ``outputs(knobs)``), so the candidate
fits, the held-out ranking and the report apply unchanged. The physics is the
plant's own cycle-only part: :func:`ems.powertrains.demand.cycle_demand` on
the measured speed (road load through :func:`ems.components.road_load.road_load_force_n`,
gearbox, engine through :func:`ems.components.engine.vehicle_engine_fuel_power_w`);
the knobs change the vehicle's component parameters, nothing is re-typed here.

Signals used when the file has them:

* ``fuel_rate_gps`` / ``fuel_mass_g``: compared (the fuel the engine burns);
* ``engine_speed_rad_s``: compared (it tells the gear choice and the shift
  behaviour apart from the engine's efficiency);
* ``gear``: imposed (the transmission follows it instead of choosing);
* ``coolant_temp_c``: drives the ``coolant`` warm-up form of the warm-up
  candidate (instead of running time).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ems.components.warmup import WarmUp, warmup_fuel_factor
from ems.cycles import DriveCycle
from ems.diagnosis.replay import KELVIN, NOMINAL, Knobs, modified_body
from ems.errors import EmsInputError
from ems.powertrains.demand import cycle_demand

#: Compared signals of an engine-only vehicle and their alignment (interval means).
CONVENTIONAL_ALIGNMENT = {"fuel_rate_gps": "step", "fuel_mass_g": "cumulative",
                          "engine_speed_rad_s": "step"}


def modified_conventional(vehicle, knobs: Knobs):
    """The engine-only vehicle with the knobs' component changes."""
    from ems.components.engine import EngineOnVehicle
    changes = {}
    body = modified_body(vehicle.body, knobs)
    if body is not vehicle.body:
        changes["body"] = body
    tr = {}
    if knobs.transmission_efficiency_scale != 1.0:
        tr["efficiency"] = min(vehicle.transmission.efficiency
                               * knobs.transmission_efficiency_scale, 1.0)
    if knobs.converter_slip_speed_rad_s is not None:
        tr["converter_slip_speed_rad_s"] = knobs.converter_slip_speed_rad_s
    if knobs.lockup_min_speed_mps is not None:
        tr["lockup_min_speed_mps"] = knobs.lockup_min_speed_mps
    if tr:
        changes["transmission"] = replace(vehicle.transmission, **tr)
    e = vehicle.engine
    ov = e.on_vehicle or EngineOnVehicle(idle_at_standstill=False)
    new_ov = {}
    if knobs.engine_efficiency_scale != 1.0:
        new_ov["efficiency_scale"] = ov.efficiency_scale * knobs.engine_efficiency_scale
    if knobs.engine_friction_nm:
        new_ov["friction_torque_nm"] = ov.friction_torque_nm + knobs.engine_friction_nm
    if knobs.accessory_load_w:
        new_ov["accessory_load_w"] = max(ov.accessory_load_w + knobs.accessory_load_w, 0.0)
    if knobs.cutoff_min_speed_rad_s is not None:
        new_ov["cutoff_min_speed_rad_s"] = knobs.cutoff_min_speed_rad_s
    if knobs.shift_min_speed_rad_s is not None:
        new_ov["min_speed_in_gear_rad_s"] = knobs.shift_min_speed_rad_s
    if knobs.cold_penalty > 0.0:
        new_ov["warmup"] = _running_form(knobs)
    engine = {}
    if new_ov:
        engine["on_vehicle"] = replace(ov, **new_ov)
    if knobs.idle_fuel_scale != 1.0:
        engine["idle_power_w"] = e.idle_power_w * knobs.idle_fuel_scale
    if engine:
        changes["engine"] = replace(e, **engine)
    return replace(vehicle, **changes) if changes else vehicle


class ConventionalReplayModel:
    """An engine-only vehicle replaying a measured run (module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        ``kind = "conventional"``.
    data : MeasuredData
    """

    impose = None
    has_elevation = False
    grade_rad = None
    initial_soc = float("nan")

    def __init__(self, vehicle, data, initial_soc=None, **_ignored):
        if vehicle.kind != "conventional":
            raise EmsInputError(f"{vehicle.name} is {vehicle.kind}, not conventional",
                                parameter="vehicle")
        self.vehicle = vehicle
        self.data = data
        if data.meta.get("impose", "none").strip().lower() != "none":
            raise EmsInputError(f"impose: {data.meta['impose']}: a conventional vehicle has no "
                                "APU input to impose", source=data.source, parameter="impose")
        amb = data.signals.get("ambient_temp_c")
        self.ambient_temp_k = (float(np.nanmean(amb)) + KELVIN) if amb is not None and \
            np.isfinite(amb).any() else 298.15
        gear = None
        if "gear" in data.signals and data.valid["gear"].mean() > 0.95:
            g = data.signals["gear"]
            gear = np.rint(np.where(np.isfinite(g), g, 0)).astype(np.int64)
        self.gear_logged = gear is not None
        self.cycle = DriveCycle(name=data.meta.get("cycle", "measured"), time_s=data.time_s,
                                speed_mps=data.speed_mps, gear=gear)
        cool = data.signals.get("coolant_temp_c")
        self.coolant_temp_c = None
        if cool is not None and data.valid["coolant_temp_c"].any():
            c = 0.5 * (cool[1:] + cool[:-1])
            self.coolant_temp_c = np.where(np.isfinite(c), c, np.nan)
        self.initial_warmth = 0.0
        if "initial_warmth" in data.meta:
            from ems.diagnosis.replay import _meta_float
            self.initial_warmth = _meta_float(data.meta, "initial_warmth")
            if not 0.0 <= self.initial_warmth <= 1.0:
                raise EmsInputError(f"initial_warmth must be in [0, 1], got "
                                    f"{self.initial_warmth}", source=data.source,
                                    parameter="initial_warmth")
        self.targets, self.masks = self._targets()
        self.compared = list(self.targets)
        if not any(n in self.compared for n in ("fuel_rate_gps", "fuel_mass_g")):
            raise EmsInputError("diagnosing a conventional vehicle needs a measured fuel flow "
                                "(fuel_rate_gps) or fuel used (fuel_mass_g)", source=data.source)
        self.n_evaluations = 0
        self._cache: dict = {}

    def _targets(self):
        data = self.data
        targets, masks = {}, {}
        for name, kind in CONVENTIONAL_ALIGNMENT.items():
            if name not in data.signals or not data.valid[name].any():
                continue
            values, ok = data.signals[name], data.valid[name]
            if kind == "step":
                targets[name] = 0.5 * (values[1:] + values[:-1])
                masks[name] = ok[1:] & ok[:-1]
            else:
                if not ok[0]:
                    continue
                targets[name] = values[1:] - values[0]
                masks[name] = ok[1:].copy()
            if name == "engine_speed_rad_s":
                # Stopped or declutched, the model's shaft speed is not the engine's.
                masks[name] &= 0.5 * (data.speed_mps[1:] + data.speed_mps[:-1]) > 1.0
            targets[name] = np.where(masks[name], targets[name], 0.0)
        return targets, masks

    def run(self, knobs: Knobs = NOMINAL):
        """The demand of the modified vehicle on the measured speed (and gear), without the
        warm-up knob (:meth:`fuel_rate_gps` applies it).

        The warm-up factor multiplies the fuel of every gear alike, so the gear
        choice and everything else in the demand do not depend on it: the demand
        is computed once per other knobs (a small cache) while a warm-up is fitted.
        """
        self.n_evaluations += 1
        base = replace(knobs, cold_penalty=0.0, warmup_s=NOMINAL.warmup_s)
        hit = self._cache.get(base)
        if hit is None:
            if len(self._cache) > 4:  # bounded memory on a long log
                self._cache.clear()
            hit = self._cache[base] = cycle_demand(modified_conventional(self.vehicle, base),
                                                   self.cycle)
        return hit

    def fuel_rate_gps(self, demand, knobs: Knobs = NOMINAL):
        """Modelled fuel flow per step [g/s], with the knobs' warm-up penalty.

        The penalty is :func:`ems.components.warmup.warmup_fuel_factor` (the
        engine runs all the time): the running-time form, or the coolant form
        when ``coolant_temp_c`` is logged.
        """
        lhv = self.vehicle.engine.fuel_lhv_j_per_kg
        rate = demand.engine_fuel_power_w / lhv * 1000.0
        if knobs.cold_penalty > 0.0:
            running = np.ones(rate.size, bool)
            if self.coolant_temp_c is not None:
                warm = WarmUp(cold_fuel_factor=knobs.cold_penalty, model="coolant",
                              warmup_s=knobs.warmup_s)
                rate = rate * warmup_fuel_factor(warm, running, demand.dt_s, self.coolant_temp_c)
            else:
                rate = rate * warmup_fuel_factor(_running_form(knobs, self.initial_warmth),
                                                 running, demand.dt_s)
        return rate

    def outputs(self, knobs: Knobs = NOMINAL) -> dict:
        """Model values aligned with :attr:`targets` (same keys and lengths)."""
        d = self.run(knobs)
        out = {}
        rate = self.fuel_rate_gps(d, knobs)
        for name in self.compared:
            if name == "fuel_rate_gps":
                out[name] = rate
            elif name == "fuel_mass_g":
                out[name] = np.cumsum(rate * d.dt_s)
            elif name == "engine_speed_rad_s":
                out[name] = d.shaft_speed_rad_s
        return out


def _running_form(knobs, initial_warmth=0.0):
    """The warm-up knobs as the component's running-time form (cooling 10x slower)."""
    return WarmUp(cold_fuel_factor=knobs.cold_penalty, warmup_s=knobs.warmup_s,
                  cooling_s=10.0 * knobs.warmup_s, initial_warmth=initial_warmth)


def replay_model(vehicle, data, initial_soc=None, **kwargs):
    """The replay model the vehicle's kind needs: conventional or with a battery."""
    if vehicle.kind == "conventional":
        return ConventionalReplayModel(vehicle, data, initial_soc)
    from ems.diagnosis.replay import ReplayModel
    return ReplayModel(vehicle, data, initial_soc=initial_soc, **kwargs)
