"""Vehicle files (TOML): schema, validation and the shipped presets.

A vehicle file has top-level ``name``, ``kind``, ``description``,
``initial_soc`` and sections ``[body]``, ``[transmission]``, ``[motor]``,
``[battery]``, ``[engine]``, ``[generator]``, ``[genset_transmission]``,
``[fuel_cell]``, ``[dcdc]``, ``[auxiliary]``, ``[regen]``, ``[tank]``, ``[planetary]``
(power split only) and ``[sources]``
(parameter -> source, e.g. ``"body.mass_kg" = "seed 003 Table 1"`` or
``"estimate: ..."``). Unknown keys are rejected with the closest valid name,
missing keys, wrong types and impossible values with the key named. Paths
(QSS map files) are relative to the TOML file.

The battery level is one key: ``battery.level = "rint" | "thevenin" |
"thermal"`` (the multi-level idea of seed 001).

Map files: ``map_file = "ems:qss/em_eta_map_qss_original.csv"`` names a
map shipped inside the package (``ems/data/qss``, the QSS-Toolbox maps
under their MPL-2.0 notice); any other path is relative to the TOML file.

Variants: a ``[variants.NAME]`` table holds a ``description`` and partial
sections that override the base file's (``[variants.fit.motor]``); a
section whose ``model`` differs from the base's replaces it wholesale,
otherwise its keys update the base's. ``NAME@VARIANT`` (``series_phev@fit``)
loads a variant wherever a vehicle name or TOML path is accepted. Its
sources are keyed ``"variants.NAME.section.key"``.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import replace
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from ems.components.auxiliaries import AuxiliaryLoad
from ems.components.battery import BatteryParams, pack_from_cells, qss_battery
from ems.components.converter import DcDcConverter
from ems.components.electric_machine import (MachineMap, constant_efficiency_machine,
                                             loss_model_machine, machine_from_qss_csv)
from ems.components.engine import EngineMap, Genset, engine_from_qss_csv, willans_engine
from ems.components.fuel_cell import FuelCellSystem, PolarisationParams, fuel_cell_from_equation
from ems.components.road_load import VehicleBody
from ems.components.tank import Tank
from ems.components.transmission import Transmission
from ems.errors import EmsInputError
from ems.powertrains.vehicle import KINDS, RegenerativeBraking, Vehicle

NUM = (int, float)
LIST = (list,)
STR = (str,)
BOOL = (bool,)

# key: (types, required, check) ; check(value) -> error text or None
POSITIVE = (lambda v: None if v > 0 else "must be > 0")
NONNEG = (lambda v: None if v >= 0 else "must be >= 0")
FRACTION = (lambda v: None if 0 <= v <= 1 else "must be in [0, 1]")
EFFICIENCY = (lambda v: None if 0 < v <= 1 else "must be in (0, 1]")
ANY = (lambda v: None)

SCHEMA = {
    "": {"name": (STR, True, ANY), "kind": (STR, True, lambda v: None if v in KINDS else
                                              f"must be one of {', '.join(KINDS)}"),
         "description": (STR, False, ANY), "initial_soc": (NUM, False, FRACTION),
         # The cycle the CLI runs when none is given (ems.arguments.default_cycle).
         "default_cycle": (STR, False, ANY)},
    "body": {"mass_kg": (NUM, True, POSITIVE), "drag_coefficient": (NUM, True, NONNEG),
             "frontal_area_m2": (NUM, True, POSITIVE),
             "rolling_resistance_coefficient": (NUM, True, NONNEG),
             "wheel_radius_m": (NUM, True, POSITIVE),
             "rotating_mass_fraction": (NUM, False, NONNEG),
             "wheel_inertia_kg_m2": (NUM, False, NONNEG),
             "air_density_kg_m3": (NUM, False, POSITIVE),
             "road_load_a_n": (NUM, False, NONNEG), "road_load_b_n_per_mps": (NUM, False, ANY),
             "road_load_c_n_per_mps2": (NUM, False, NONNEG),
             "coastdown_a_lbf": (NUM, False, NONNEG), "coastdown_b_lbf_per_mph": (NUM, False, ANY),
             "coastdown_c_lbf_per_mph2": (NUM, False, NONNEG),
             "extra_force_n": (NUM, False, ANY), "extra_force_per_mps2": (NUM, False, ANY)},
    "transmission": {"gear_ratios": (LIST, True, ANY), "final_drive_ratio": (NUM, False, POSITIVE),
                     "efficiency": (NUM, False, EFFICIENCY), "idle_loss_w": (NUM, False, NONNEG),
                     "min_output_speed_rad_s": (NUM, False, NONNEG),
                     "converter_slip_speed_rad_s": (NUM, False, NONNEG),
                     "lockup_min_speed_mps": (NUM, False, NONNEG),
                     "gear_rule": (STR, False, lambda v: None if v in
                                   ("auto", "cycle", "least_loss") else
                                   "must be auto, cycle or least_loss")},
    "motor": {"model": (STR, True, lambda v: None if v in ("constant", "loss_model", "qss_map",
                                                           "table")
                        else "must be constant, loss_model, qss_map or table"),
              "speed_grid_rad_s": (LIST, False, ANY), "torque_grid_nm": (LIST, False, ANY),
              "table": (LIST, False, ANY), "map_kind": (STR, False, lambda v: None if v in
                                                          ("factor", "power") else
                                                          "must be factor or power"),
              "limit_speed_rad_s": (LIST, False, ANY), "limit_torque_nm": (LIST, False, ANY),
              "name": (STR, False, ANY),
              "efficiency": (NUM, False, EFFICIENCY), "loss_coefficients": (LIST, False, ANY),
              "max_power_w": (NUM, False, POSITIVE), "max_torque_nm": (NUM, False, POSITIVE),
              "max_speed_rad_s": (NUM, False, POSITIVE), "inertia_kg_m2": (NUM, False, NONNEG),
              "map_file": (STR, False, ANY), "limits_file": (STR, False, ANY),
              "scaling_factor": (NUM, False, POSITIVE)},
    "battery": {"level": (STR, True, lambda v: None if v in ("rint", "thevenin", "thermal") else
                          "must be rint, thevenin or thermal"),
                "model": (STR, True, lambda v: None if v in ("qss", "table", "cells") else
                          "must be qss, table or cells"),
                "capacity_ah": (NUM, False, POSITIVE),
                "qss_discharge_coefficients": (LIST, False, ANY),
                "qss_charge_coefficients": (LIST, False, ANY),
                "soc_grid": (LIST, False, ANY), "ocv_v": (LIST, False, ANY),
                "r_discharge_ohm": (LIST, False, ANY), "r_charge_ohm": (LIST, False, ANY),
                "cells_series": ((int,), False, POSITIVE), "cells_parallel": ((int,), False, POSITIVE),
                "cell_capacity_ah": (NUM, False, POSITIVE), "cell_ocv_v": (LIST, False, ANY),
                "cell_r_discharge_ohm": (LIST, False, ANY), "cell_r_charge_ohm": (LIST, False, ANY),
                "cell_r1_ohm": (NUM, False, NONNEG), "cell_c1_f": (NUM, False, POSITIVE),
                "r1_ohm": (NUM, False, NONNEG), "c1_f": (NUM, False, POSITIVE),
                "soc_min": (NUM, False, FRACTION), "soc_max": (NUM, False, FRACTION),
                "max_discharge_current_a": (NUM, False, POSITIVE),
                "max_charge_current_a": (NUM, False, POSITIVE),
                "heat_capacity_j_per_k": (NUM, False, POSITIVE),
                "thermal_conductance_w_per_k": (NUM, False, NONNEG),
                "ambient_temp_k": (NUM, False, POSITIVE),
                "resistance_temp_coefficient_per_k": (NUM, False, NONNEG),
                "reference_temp_k": (NUM, False, POSITIVE),
                "min_voltage_v": (NUM, False, NONNEG), "max_voltage_v": (NUM, False, POSITIVE),
                "hysteresis_v": (NUM, False, NONNEG),
                "hysteresis_charge_ah": (NUM, False, POSITIVE)},
    "engine": {"model": (STR, True, lambda v: None if v in ("willans", "qss_map", "table") else
                         "must be willans, qss_map or table"),
               "displacement_l": (NUM, False, POSITIVE),
               "speed_grid_rad_s": (LIST, False, ANY), "torque_grid_nm": (LIST, False, ANY),
               "fuel_rate_kg_s": (LIST, False, ANY), "limit_speed_rad_s": (LIST, False, ANY),
               "limit_torque_nm": (LIST, False, ANY), "name": (STR, False, ANY),
               "efficiency_coefficients": (LIST, False, ANY),
               "friction_pme_coefficients_pa": (LIST, False, ANY),
               "max_bmep_coefficients_pa": (LIST, False, ANY),
               "speed_range_rad_s": (LIST, False, ANY),
               "idle_speed_rad_s": (NUM, True, POSITIVE), "idle_power_w": (NUM, True, NONNEG),
               "cutoff_torque_nm": (NUM, True, NONNEG), "auxiliary_power_w": (NUM, False, NONNEG),
               "fuel_lhv_j_per_kg": (NUM, False, POSITIVE),
               "fuel_density_kg_per_l": (NUM, False, POSITIVE),
               "inertia_kg_m2": (NUM, False, NONNEG), "map_file": (STR, False, ANY),
               "limits_file": (STR, False, ANY), "scaling_factor": (NUM, False, POSITIVE),
               "fuel_scales_with_displacement": (BOOL, False, ANY),
               "map_axis": (STR, False, lambda v: None if v in ("pme", "torque") else
                            "must be pme (Otto map on mean effective pressure) or torque"),
               # The engine on a vehicle (conventional kind only; ems.components.engine.
               # EngineOnVehicle and ems.components.warmup.WarmUp).
               "idle_at_standstill": (BOOL, False, ANY),
               "cutoff_min_speed_rad_s": (NUM, False, NONNEG),
               "accessory_load_w": (NUM, False, NONNEG), "friction_torque_nm": (NUM, False, ANY),
               "efficiency_scale": (NUM, False, POSITIVE),
               "min_speed_in_gear_rad_s": (NUM, False, NONNEG),
               "warmup_model": (STR, False, lambda v: None if v in ("running_time", "coolant",
                                                                  "factor")
                                else "must be running_time, coolant or factor"),
               "cold_fuel_factor": (NUM, False, NONNEG), "warmup_s": (NUM, False, POSITIVE),
               "cooling_s": (NUM, False, POSITIVE), "initial_warmth": (NUM, False, FRACTION),
               "cold_temp_c": (NUM, False, ANY), "warm_temp_c": (NUM, False, ANY)},
    "generator": {"model": (STR, True, lambda v: None if v in ("loss_model", "qss_map",
                                                               "constant", "table") else
                            "must be loss_model, qss_map, constant or table"),
                  "inertia_kg_m2": (NUM, False, NONNEG),
                  "speed_grid_rad_s": (LIST, False, ANY), "torque_grid_nm": (LIST, False, ANY),
                  "table": (LIST, False, ANY), "map_kind": (STR, False, lambda v: None if v in
                                                              ("factor", "power") else
                                                              "must be factor or power"),
                  "limit_speed_rad_s": (LIST, False, ANY), "limit_torque_nm": (LIST, False, ANY),
                  "name": (STR, False, ANY),
                  "loss_coefficients": (LIST, False, ANY), "efficiency": (NUM, False, EFFICIENCY),
                  "max_power_w": (NUM, False, POSITIVE), "max_torque_nm": (NUM, False, POSITIVE),
                  "max_speed_rad_s": (NUM, False, POSITIVE), "map_file": (STR, False, ANY),
                  "limits_file": (STR, False, ANY), "scaling_factor": (NUM, False, POSITIVE)},
    "genset_transmission": {"ratio": (NUM, False, POSITIVE), "efficiency": (NUM, False, EFFICIENCY),
                            "idle_loss_w": (NUM, False, NONNEG),
                            "min_speed_rad_s": (NUM, False, NONNEG)},
    "fuel_cell": {"model": (STR, True, lambda v: None if v in ("equation", "table") else
                            "must be equation or table"),
                  "n_cells": ((int,), True, POSITIVE), "cell_area_m2": (NUM, True, POSITIVE),
                  "current_density_a_m2": (LIST, False, ANY), "cell_voltage_v": (LIST, False, ANY),
                  "e0_v": (NUM, False, POSITIVE), "temperature_k": (NUM, False, POSITIVE),
                  "p_h2_atm": (NUM, False, POSITIVE), "p_o2_atm": (NUM, False, POSITIVE),
                  "p_h2o_atm": (NUM, False, POSITIVE), "alpha": (NUM, False, POSITIVE),
                  "i0_a_m2": (NUM, False, POSITIVE), "i_loss_a_m2": (NUM, False, NONNEG),
                  "asr_ohm_m2": (NUM, False, NONNEG), "m_v": (NUM, False, NONNEG),
                  "k": (NUM, False, POSITIVE), "i_limit_a_m2": (NUM, False, POSITIVE),
                  "bop_constant_w": (NUM, False, NONNEG), "bop_per_ampere_w": (NUM, False, NONNEG),
                  "idle_power_w": (NUM, False, NONNEG), "max_net_power_w": (NUM, False, POSITIVE),
                  "name": (STR, False, ANY)},
    "dcdc": {"efficiency": (NUM, False, EFFICIENCY), "step_up_bypass": (BOOL, False, ANY),
             "present": (BOOL, False, ANY)},
    "auxiliary": {"constant_power_w": (NUM, False, NONNEG), "low_power_w": (NUM, False, NONNEG),
                  "high_power_w": (NUM, False, NONNEG), "period_s": (NUM, False, POSITIVE),
                  "duty": (NUM, False, FRACTION), "phase_s": (NUM, False, NONNEG)},
    "tank": {"capacity_kg": (NUM, True, POSITIVE), "initial_level": (NUM, False, FRACTION)},
    "regen": {"fraction": (NUM, False, FRACTION), "min_speed_mps": (NUM, False, NONNEG),
              "max_power_w": (NUM, False, POSITIVE)},
    # The planetary set of a power-split hybrid (ems.components.planetary.PowerSplitGear).
    "planetary": {"sun_teeth": ((int,), True, POSITIVE), "ring_teeth": ((int,), True, POSITIVE),
                  "mg2_ratio": (NUM, False, POSITIVE)},
}


def _positive_list(v):
    if not v:
        return "must list at least one gear ratio"
    bad = [x for x in v if not x > 0]
    return f"ratios must be > 0, got {bad[0]!r}" if bad else None


def _speed_range(v):
    if len(v) != 2:
        return f"must be [low, high] (two speeds), got {len(v)} value(s)"
    if not 0 < v[0] < v[1]:
        return f"must be 0 < low < high, got {v!r}"
    return None


#: Checks of list values (key "section.key"), beyond "a list of finite numbers".
LIST_CHECKS = {"transmission.gear_ratios": _positive_list,
               "engine.speed_range_rad_s": _speed_range}


def _check(data: dict, source: str) -> None:
    sections = set(SCHEMA) - {""} | {"sources", "variants"}
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in sections:
                _unknown(key, sorted(sections), source, "section")
            if key not in ("sources", "variants"):
                _check_section(key, value, source)
        elif key in sections:
            raise EmsInputError(f"'{key}' is a section: expected a table [{key}] of keys, got "
                                f"{type(value).__name__} {value!r}", source=source, parameter=key)
        elif key not in SCHEMA[""]:
            # A section key written at the top level ("mass_kg" outside [body])
            # is the likeliest typo: offer "section.key" names too.
            nested = [f"{sec}.{k}" for sec, keys in SCHEMA.items() if sec for k in keys]
            hint = difflib.get_close_matches(key, list(SCHEMA[""]) + sorted(sections), n=1)
            hint = hint or [n for n in nested if difflib.get_close_matches(
                key, [n.split(".", 1)[1]], n=1)][:1]
            tip = f"; did you mean '{hint[0]}'?" if hint else ""
            raise EmsInputError(f"unknown key '{key}'{tip}", source=source, parameter=key)
    _check_section("", {k: v for k, v in data.items() if not isinstance(v, dict)}, source)


def _unknown(key, valid, source, what):
    hint = difflib.get_close_matches(key, valid, n=1)
    tip = f"; did you mean '{hint[0]}'?" if hint else f"; valid: {', '.join(valid)}"
    raise EmsInputError(f"unknown {what} '{key}'{tip}", source=source, parameter=key)


def check_field(section: str, key: str, value, source: str = "<value>") -> None:
    """Check one vehicle value as a TOML file's would be (type, finiteness, range).

    The entry point for values that do not come from a file (``ems sweep``'s
    ``section.field`` values), so they pass the same checks.

    Raises
    ------
    EmsInputError
        For an unknown section or key, or a value the schema refuses.
    """
    if section not in SCHEMA or not section:
        _unknown(section, sorted(k for k in SCHEMA if k), source, "section")
    _check_section(section, {key: value}, source, required=False)


def _check_section(section, values, source, required=True):
    schema = SCHEMA[section]
    prefix = f"{section}." if section else ""
    for key, value in values.items():
        if key not in schema:
            _unknown(prefix + key, [prefix + k for k in schema], source, "key")
        types, _, check = schema[key]
        if isinstance(value, bool) and bool not in types:
            want = "a number" if float in types else types[0].__name__
            raise EmsInputError(f"expected {want}, got a boolean", source=source,
                                parameter=prefix + key)
        if not isinstance(value, types):
            raise EmsInputError(f"expected {' or '.join(t.__name__ for t in types)}, got "
                                f"{type(value).__name__} {value!r}", source=source,
                                parameter=prefix + key)
        if isinstance(value, list) and not all(isinstance(x, NUM) and not isinstance(x, bool)
                                               for x in value):
            raise EmsInputError("expected a list of numbers", source=source,
                                parameter=prefix + key)
        if isinstance(value, list) and not all(np.isfinite(x) for x in value):
            raise EmsInputError("list values must be finite", source=source,
                                parameter=prefix + key)
        if isinstance(value, list) and prefix + key in LIST_CHECKS:
            problem = LIST_CHECKS[prefix + key](value)
            if problem:
                raise EmsInputError(problem, source=source, parameter=prefix + key)
        if isinstance(value, NUM) and not isinstance(value, bool):
            if not np.isfinite(value):
                raise EmsInputError("must be finite", source=source, parameter=prefix + key)
            problem = check(value)
            if problem:
                raise EmsInputError(f"{value!r} {problem}", source=source, parameter=prefix + key)
        if isinstance(value, str):
            problem = check(value)
            if problem:
                raise EmsInputError(f"{value!r}: {problem}", source=source,
                                    parameter=prefix + key)
    for key, (_, needed, _) in schema.items():
        if required and needed and key not in values:
            raise EmsInputError(f"missing required key '{prefix + key}'", source=source,
                                parameter=prefix + key)


def _need(section: dict, key: str, source: str, name: str):
    if key not in section:
        raise EmsInputError(f"missing key '{name}.{key}' (needed by this model)", source=source,
                            parameter=f"{name}.{key}")
    return section[key]


#: Prefix of a map file shipped inside the package (``ems/data``).
BUNDLED_PREFIX = "ems:"


def bundled_data_path(relative: str) -> Path:
    """Path of a data file shipped inside the package (``"qss/<file>.csv"``)."""
    path = Path(str(resources.files("ems.data").joinpath(*relative.split("/"))))
    if not path.is_file():
        shipped = sorted(f"{BUNDLED_PREFIX}qss/{p.name}" for p in Path(str(
            resources.files("ems.data") / "qss")).glob("*.csv"))
        raise EmsInputError(f"no shipped data file '{BUNDLED_PREFIX}{relative}'; shipped maps: "
                            f"{', '.join(shipped)}", parameter="map_file")
    return path


#: Environment variable that lets ``map_file``/``limits_file`` point outside the TOML's folder
#: (set by ``ems --allow-map-paths``).
ALLOW_MAP_PATHS_ENV = "EMS_ALLOW_MAP_PATHS"


def _package_data_dir() -> Path:
    return Path(str(resources.files("ems.data"))).resolve()


def _path(base: Path, value: str, key: str = "map_file", source: str = "<vehicle>") -> Path:
    """A map file named in a TOML: inside the TOML's folder or the package's bundled data.

    Absolute paths and ``..`` paths that leave both are refused unless
    :data:`ALLOW_MAP_PATHS_ENV` is set (``ems --allow-map-paths``): a vehicle
    file from elsewhere must not make ems read arbitrary files.
    """
    import os

    if not value.strip():
        raise EmsInputError("must name a map file, got an empty string", source=source,
                            parameter=key)
    if value.startswith(BUNDLED_PREFIX):
        return bundled_data_path(value[len(BUNDLED_PREFIX):])
    p = Path(value)
    full = (p if p.is_absolute() else (base / p)).resolve()
    if os.environ.get(ALLOW_MAP_PATHS_ENV, "") not in ("", "0"):
        return full
    for root in (Path(base).resolve(), _package_data_dir()):
        if full == root or root in full.parents:
            return full
    raise EmsInputError(f"{value!r} is outside the vehicle file's folder ({Path(base)}); map "
                        "files must lie in it or below it (run with --allow-map-paths to allow "
                        "any path)", source=source, parameter=key)


def _qss_build(builder, section, source, *args, **kwargs):
    """Build a component from QSS map files; a file that is not a map is named, its content
    never shown (it may be any file the TOML points at)."""
    try:
        return builder(*args, **kwargs)
    except EmsInputError as exc:
        if exc.reason == "file not found":  # name the vehicle file and its key, not only the map
            raise EmsInputError(f"map file {exc.source} not found", source=source,
                                parameter=f"{section}.map_file") from None
        if "not a QSS matrix CSV" in exc.reason:
            raise EmsInputError("not a QSS map CSV (a header or cell is not a number; content "
                                "not shown)", source=exc.source or source,
                                parameter=f"{section}.map_file") from None
        raise
    except (ValueError, IndexError, UnicodeDecodeError, OSError):
        raise EmsInputError("map_file/limits_file are not a QSS map and limit-curve CSV "
                            "pair (content not shown)", source=source,
                            parameter=f"{section}.map_file") from None


def _grid_table(sec, source, name, key):
    """A 2-D table written flat, speed-major (``model = "table"``): reshaped on its grids."""
    w = np.asarray(_need(sec, "speed_grid_rad_s", source, name), float)
    t = np.asarray(_need(sec, "torque_grid_nm", source, name), float)
    flat = np.asarray(_need(sec, key, source, name), float)
    if flat.size != w.size * t.size:
        raise EmsInputError(f"{name}.{key} has {flat.size} values; the grids give "
                            f"{w.size} x {t.size} = {w.size * t.size}", source=source,
                            parameter=f"{name}.{key}")
    return w, t, flat.reshape(w.size, t.size)


def _machine(sec, source, base, name, generator=False):
    model = sec["model"]
    if model == "table":
        w, t, table = _grid_table(sec, source, name, "table")
        return MachineMap(w, t, table, _need(sec, "map_kind", source, name),
                          np.asarray(_need(sec, "limit_speed_rad_s", source, name), float),
                          np.asarray(_need(sec, "limit_torque_nm", source, name), float),
                          float(_need(sec, "max_speed_rad_s", source, name)),
                          inertia_kg_m2=sec.get("inertia_kg_m2", 0.0), name=sec.get("name", ""))
    if model == "qss_map":
        return _qss_build(machine_from_qss_csv, name, source,
                          _path(base, _need(sec, "map_file", source, name),
                                f"{name}.map_file", source),
                          _path(base, _need(sec, "limits_file", source, name),
                                f"{name}.limits_file", source),
                          sec.get("scaling_factor", 1.0), sec.get("inertia_kg_m2", 0.0))
    limits = [_need(sec, k, source, name) for k in ("max_power_w", "max_torque_nm",
                                                     "max_speed_rad_s")]
    if model == "constant":
        return constant_efficiency_machine(_need(sec, "efficiency", source, name), *limits,
                                           inertia_kg_m2=sec.get("inertia_kg_m2", 0.0))
    return loss_model_machine(_need(sec, "loss_coefficients", source, name), *limits,
                              inertia_kg_m2=sec.get("inertia_kg_m2", 0.0),
                              generator_only=generator, name=f"{name} loss model")


def _battery(sec, source) -> BatteryParams:
    common = {k: sec[k] for k in ("soc_min", "soc_max", "max_discharge_current_a",
                                  "max_charge_current_a", "heat_capacity_j_per_k",
                                  "thermal_conductance_w_per_k", "ambient_temp_k",
                                  "resistance_temp_coefficient_per_k", "reference_temp_k",
                                  "min_voltage_v", "max_voltage_v", "hysteresis_v",
                                  "hysteresis_charge_ah") if k in sec}
    common["level"] = sec["level"]
    model = sec["model"]
    if model == "qss":
        return qss_battery(_need(sec, "capacity_ah", source, "battery"),
                           _need(sec, "qss_discharge_coefficients", source, "battery"),
                           _need(sec, "qss_charge_coefficients", source, "battery"),
                           r1_ohm=sec.get("r1_ohm", 0.0), c1_f=sec.get("c1_f", 1.0), **common)
    if model == "table":
        r_dis = _need(sec, "r_discharge_ohm", source, "battery")
        return BatteryParams(capacity_ah=_need(sec, "capacity_ah", source, "battery"),
                             soc_grid=_need(sec, "soc_grid", source, "battery"),
                             ocv_v=_need(sec, "ocv_v", source, "battery"),
                             r_discharge_ohm=r_dis, r_charge_ohm=sec.get("r_charge_ohm", r_dis),
                             r1_ohm=sec.get("r1_ohm", 0.0), c1_f=sec.get("c1_f", 1.0), **common)
    return pack_from_cells(
        cells_series=_need(sec, "cells_series", source, "battery"),
        cells_parallel=_need(sec, "cells_parallel", source, "battery"),
        cell_capacity_ah=_need(sec, "cell_capacity_ah", source, "battery"),
        cell_soc_grid=_need(sec, "soc_grid", source, "battery"),
        cell_ocv_v=_need(sec, "cell_ocv_v", source, "battery"),
        cell_r_discharge_ohm=_need(sec, "cell_r_discharge_ohm", source, "battery"),
        cell_r_charge_ohm=sec.get("cell_r_charge_ohm"), cell_r1_ohm=sec.get("cell_r1_ohm", 0.0),
        cell_c1_f=sec.get("cell_c1_f", 1.0), **common)


_ON_VEHICLE = ("idle_at_standstill", "cutoff_min_speed_rad_s", "accessory_load_w",
               "friction_torque_nm", "efficiency_scale", "min_speed_in_gear_rad_s")
_WARMUP = {"warmup_model": "model", "cold_fuel_factor": "cold_fuel_factor",
           "warmup_s": "warmup_s", "cooling_s": "cooling_s", "initial_warmth": "initial_warmth",
           "cold_temp_c": "cold_temp_c", "warm_temp_c": "warm_temp_c"}


def _on_vehicle(sec, source):
    """The [engine] keys of an engine driving the wheels, or None when none is given."""
    from ems.components.engine import EngineOnVehicle
    from ems.components.warmup import WarmUp
    given = [k for k in (*_ON_VEHICLE, *_WARMUP) if k in sec]
    if not given:
        return None
    warm = None
    if any(k in sec for k in _WARMUP):
        if "cold_fuel_factor" not in sec:
            raise EmsInputError("an engine warm-up needs cold_fuel_factor (extra fuel fraction "
                                "of a cold engine)", source=source,
                                parameter="engine.cold_fuel_factor")
        warm = WarmUp(**{field: sec[key] for key, field in _WARMUP.items() if key in sec})
    return EngineOnVehicle(**{k: sec[k] for k in _ON_VEHICLE if k in sec}, warmup=warm)


def _engine(sec, source, base):
    kwargs = {k: sec[k] for k in ("fuel_lhv_j_per_kg", "fuel_density_kg_per_l",
                                  "auxiliary_power_w", "inertia_kg_m2") if k in sec}
    kwargs["on_vehicle"] = _on_vehicle(sec, source)
    common = dict(idle_speed_rad_s=sec["idle_speed_rad_s"], idle_power_w=sec["idle_power_w"],
                  cutoff_torque_nm=sec["cutoff_torque_nm"], **kwargs)
    if sec["model"] == "table":
        w, t, fuel = _grid_table(sec, source, "engine", "fuel_rate_kg_s")
        return EngineMap(w, t, fuel,
                         np.asarray(_need(sec, "limit_speed_rad_s", source, "engine"), float),
                         np.asarray(_need(sec, "limit_torque_nm", source, "engine"), float),
                         name=sec.get("name", ""), **common)
    if sec["model"] == "qss_map" and sec.get("map_axis", "pme") == "torque":
        from ems.components.engine import engine_from_qss_torque_csv
        return _qss_build(engine_from_qss_torque_csv, "engine", source,
                          _path(base, _need(sec, "map_file", source, "engine"),
                                "engine.map_file", source),
                          _path(base, _need(sec, "limits_file", source, "engine"),
                                "engine.limits_file", source),
                          scaling_factor=sec.get("scaling_factor", 1.0), **common)
    _need(sec, "displacement_l", source, "engine")
    if sec["model"] == "qss_map":
        return _qss_build(engine_from_qss_csv, "engine", source,
                                   _path(base, _need(sec, "map_file", source, "engine"),
                                         "engine.map_file", source),
                                   _path(base, _need(sec, "limits_file", source, "engine"),
                                         "engine.limits_file", source),
                                   displacement_l=sec["displacement_l"],
                                   scaling_factor=sec.get("scaling_factor", 1.0),
                                   fuel_scales_with_displacement=sec.get(
                                       "fuel_scales_with_displacement", False), **common)
    lo, hi = sec.get("speed_range_rad_s", [50.0, 850.0])
    speeds = np.linspace(lo, hi, 15)
    bmep = np.polyval(np.asarray(_need(sec, "max_bmep_coefficients_pa", source, "engine"),
                                 float)[::-1], speeds)
    return willans_engine(displacement_l=sec["displacement_l"],
                          efficiency_coefficients=_need(sec, "efficiency_coefficients", source,
                                                        "engine"),
                          friction_pme_coefficients_pa=_need(sec, "friction_pme_coefficients_pa",
                                                             source, "engine"),
                          max_bmep_speed_rad_s=speeds, max_bmep_pa=bmep, name="Willans line",
                          **common)


def _fuel_cell(sec) -> FuelCellSystem:
    system = {k: sec[k] for k in ("bop_constant_w", "bop_per_ampere_w", "idle_power_w",
                                  "max_net_power_w") if k in sec}
    if sec["model"] == "table":
        return FuelCellSystem(sec["n_cells"], sec["cell_area_m2"],
                              np.asarray(sec["current_density_a_m2"], float),
                              np.asarray(sec["cell_voltage_v"], float),
                              name=sec.get("name", "table"), **system)
    names = PolarisationParams.__dataclass_fields__
    params = PolarisationParams(**{k: sec[k] for k in names if k in sec})
    return fuel_cell_from_equation(params, n_cells=sec["n_cells"],
                                   cell_area_m2=sec["cell_area_m2"], name="polarisation equation",
                                   **system)


_COASTDOWN_LBF = ("coastdown_a_lbf", "coastdown_b_lbf_per_mph", "coastdown_c_lbf_per_mph2")
_COASTDOWN_SI = ("road_load_a_n", "road_load_b_n_per_mps", "road_load_c_n_per_mps2")


def _body_si(sec: dict, source: str) -> dict:
    """[body] keys as :class:`VehicleBody` fields: EPA lbf/mph coefficients converted to SI."""
    from ems.components.road_load import coastdown_si
    out = {k: v for k, v in sec.items() if k not in _COASTDOWN_LBF}
    lbf = [k for k in _COASTDOWN_LBF if k in sec]
    si = [k for k in _COASTDOWN_SI if k in sec]
    if lbf and si:
        raise EmsInputError(f"give the coast-down coefficients once: {lbf[0]} (lbf/mph) and "
                            f"{si[0]} (SI) both set", source=source, parameter=f"body.{lbf[0]}")
    if lbf:
        if "coastdown_a_lbf" not in sec:
            raise EmsInputError("coast-down coefficients need coastdown_a_lbf", source=source,
                                parameter="body.coastdown_a_lbf")
        a, b, c = coastdown_si(sec["coastdown_a_lbf"], sec.get("coastdown_b_lbf_per_mph", 0.0),
                               sec.get("coastdown_c_lbf_per_mph2", 0.0))
        out.update(road_load_a_n=a, road_load_b_n_per_mps=b, road_load_c_n_per_mps2=c)
    elif si and "road_load_a_n" not in sec:
        raise EmsInputError("coast-down coefficients need road_load_a_n", source=source,
                            parameter="body.road_load_a_n")
    return out


def vehicle_from_dict(data: dict, *, source: str = "<dict>", base_dir: Path | None = None) -> Vehicle:
    """Build and validate a :class:`Vehicle` from parsed TOML data.

    A ``[variants]`` table is checked (each variant must give a valid file)
    but not applied; :func:`apply_variant` applies one.
    """
    _check(data, source)
    for variant in data.get("variants", {}):
        _check(apply_variant(data, variant, source=source), f"{source}, variant '{variant}'")
    data = {k: v for k, v in data.items() if k != "variants"}
    base = base_dir or Path.cwd()
    kind = data["kind"]
    if "body" not in data or "transmission" not in data:
        raise EmsInputError("a vehicle needs [body] and [transmission] sections", source=source,
                            parameter="body")
    body = VehicleBody(**_body_si(data["body"], source))
    t = data["transmission"]
    transmission = Transmission(gear_ratios=tuple(float(x) for x in t["gear_ratios"]),
                                **{k: v for k, v in t.items() if k != "gear_ratios"})
    parts: dict = {}
    for section, builder in (("motor", lambda s: _machine(s, source, base, "motor")),
                             ("battery", lambda s: _battery(s, source)),
                             ("fuel_cell", _fuel_cell),
                             ("dcdc", lambda s: DcDcConverter(**s))):
        if section in data:
            parts[section] = builder(data[section])
    if "engine" in data:
        engine = _engine(data["engine"], source, base)
        if kind == "series" and engine.on_vehicle is not None:
            key = next(k for k in (*_ON_VEHICLE, *_WARMUP) if k in data["engine"])
            raise EmsInputError(f"engine.{key} describes an engine driving the wheels (kind "
                                "'conventional'); the series genset does not model it yet",
                                source=source, parameter=f"engine.{key}")
        if kind == "power_split":
            parts["engine"] = engine
            if "generator" in data:  # MG1: motors and generates (both quadrants)
                parts["generator"] = _machine(data["generator"], source, base, "generator")
        elif kind == "series":
            if "generator" not in data:
                raise EmsInputError("a series hybrid needs a [generator] section", source=source,
                                    parameter="generator")
            g = data.get("genset_transmission", {})
            coupling = Transmission(gear_ratios=(float(g.get("ratio", 1.0)),),
                                    efficiency=g.get("efficiency", 1.0),
                                    idle_loss_w=g.get("idle_loss_w", 0.0),
                                    min_output_speed_rad_s=g.get("min_speed_rad_s", 1.0))
            generator = _machine(data["generator"], source, base, "generator", generator=True)
            parts["genset"] = Genset(engine, generator, coupling)
        else:
            parts["engine"] = engine
    if "planetary" in data:
        if kind != "power_split":
            raise EmsInputError(f"[planetary] belongs to a power-split hybrid (kind "
                                f"'power_split'), not to kind '{kind}'", source=source,
                                parameter="planetary")
        from ems.components.planetary import PowerSplitGear
        parts["planetary"] = PowerSplitGear(**data["planetary"])
    aux = AuxiliaryLoad(**data.get("auxiliary", {}))
    regen = RegenerativeBraking(**data.get("regen", {}))
    tank = Tank(**data["tank"]) if "tank" in data else None
    return Vehicle(name=data["name"], kind=kind, body=body, transmission=transmission,
                   auxiliary=aux, regen=regen, tank=tank, initial_soc=data.get("initial_soc", 0.5),
                   sources=dict(data.get("sources", {})), description=data.get("description", ""),
                   **parts)


def _presets_dir():
    return resources.files("ems.data") / "vehicles"


def available() -> list[str]:
    """Names of the shipped vehicle presets."""
    return sorted(p.name[:-5] for p in _presets_dir().iterdir() if p.name.endswith(".toml"))


def read_vehicle_toml(path) -> dict:
    """Parse a vehicle TOML file into a dict (errors name the file)."""
    from ems.errors import refuse_special_file
    path = Path(path)
    refuse_special_file(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise EmsInputError("file not found", source=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise EmsInputError(f"not valid TOML: {exc}", source=str(path)) from None
    except UnicodeDecodeError as exc:
        raise EmsInputError(f"not a UTF-8 text file (byte {exc.start}): not a TOML file",
                            source=str(path)) from None
    except OSError as exc:
        raise EmsInputError(f"cannot read the file ({exc.strerror})", source=str(path)) from None


def apply_variant(data: dict, variant: str, *, source: str = "<dict>") -> dict:
    """The vehicle data with one of its ``[variants]`` applied (a new dict).

    A variant section whose ``model`` differs from the base section's
    replaces it; otherwise its keys update the base section's. The
    variant's sources (``"variants.NAME.section.key"``) replace the base's
    (a replaced section keeps the base's sources of the values it repeats),
    its description is appended, and the name becomes ``name@variant``.
    """
    table = data.get("variants", {})
    if not isinstance(table, dict) or variant not in table:
        names = ", ".join(sorted(table)) if isinstance(table, dict) and table else "none"
        raise EmsInputError(f"unknown variant '{variant}'; this vehicle's variants: {names}",
                            source=source, parameter="variant")
    spec = table[variant]
    if not isinstance(spec, dict):
        raise EmsInputError("a variant must be a table of sections", source=source,
                            parameter=f"variants.{variant}")
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items() if k != "variants"}
    for section, values in spec.items():
        if section == "description":
            continue
        if not isinstance(values, dict):
            raise EmsInputError("expected a table of keys", source=source,
                                parameter=f"variants.{variant}.{section}")
        base = out.get(section, {})
        replaces = "model" in values and values["model"] != base.get("model")
        out[section] = dict(values) if replaces else {**base, **values}
        if replaces:  # sources of the replaced section stay only for values it keeps
            out["sources"] = {k: v for k, v in out.get("sources", {}).items()
                              if not k.startswith(f"{section}.") or
                              base.get(k[len(section) + 1:], None) == values.get(
                                  k[len(section) + 1:], ...)}
    prefix = f"variants.{variant}."
    sources = {k: v for k, v in out.get("sources", {}).items() if not k.startswith("variants.")}
    sources.update({k[len(prefix):]: v for k, v in data.get("sources", {}).items()
                    if k.startswith(prefix)})
    out["sources"] = sources
    out["name"] = f"{data.get('name', '?')}@{variant}"
    if "description" in spec:
        out["description"] = f"{data.get('description', '')} ({spec['description']})".strip()
    return out


def variants(name_or_path) -> dict[str, str]:
    """The variants of a preset or TOML file: name -> description."""
    data = _raw_data(str(name_or_path))[0]
    return {k: v.get("description", "") for k, v in data.get("variants", {}).items()}


def looks_like_path(text: str) -> bool:
    """Whether a name given for a preset or a cycle is meant as a file path.

    A path has a folder part (``./NEDC``, ``data/x``) or a file suffix
    (``x.toml``, ``x.csv``); a bare word is a bundled name even when a file
    or folder of that name is in the working directory.
    """
    text = str(text)
    return ("/" in text or "\\" in text or text.startswith((".", "~"))
            or Path(text).suffix != "")


def _split_variant(text: str) -> tuple[str, str | None]:
    """``NAME@VARIANT`` -> (NAME, VARIANT); a variant is a plain word, so an ``@`` in a
    folder or file name (``runs@lab/car.toml``) is left alone."""
    import re
    base, at, variant = text.rpartition("@")
    if at and base and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", variant):
        return base, variant
    return text, None


def _raw_data(text: str) -> tuple[dict, str, Path]:
    """(parsed TOML, source label, base folder) of a preset name or TOML path, no variant."""
    path = Path(text)
    if looks_like_path(text) or (text not in available() and path.exists()):
        return read_vehicle_toml(path), str(path), path.resolve().parent
    if text not in available():
        hint = difflib.get_close_matches(text, available(), n=1)
        tip = f" Did you mean '{hint[0]}'?" if hint else ""
        raise EmsInputError(f"unknown vehicle '{text}'.{tip} Presets: "
                            f"{', '.join(available())}; or give a .toml path; "
                            "NAME@VARIANT for a variant", parameter="vehicle")
    with resources.as_file(_presets_dir() / f"{text}.toml") as p:
        return read_vehicle_toml(p), f"preset {text}", p.parent


def vehicle_data(name_or_path) -> dict:
    """The vehicle data of a preset, TOML path or ``NAME@VARIANT``, variant applied."""
    base, variant = _split_variant(str(name_or_path))
    data, source, _ = _raw_data(base)
    return apply_variant(data, variant, source=source) if variant else data


@lru_cache(maxsize=32)
def _load_preset(text: str) -> Vehicle:
    base, variant = _split_variant(text)
    data, source, folder = _raw_data(base)
    if variant:
        data = apply_variant(data, variant, source=source)
        source = f"{source}@{variant}"
    return vehicle_from_dict(data, source=source, base_dir=folder)


def load_vehicle(name_or_path) -> Vehicle:
    """A vehicle from a preset name, a TOML path, or either with ``@VARIANT``.

    A preset name wins over a same-named file in the working directory
    unless the argument looks like a path (:func:`looks_like_path`).
    Presets are cached (they are immutable); files are read on every call.
    """
    text = str(name_or_path)
    base, variant = _split_variant(text)
    if base in available() and not looks_like_path(base):
        return _load_preset(text)
    data, source, folder = _raw_data(base)
    if variant:
        data = apply_variant(data, variant, source=source)
    return vehicle_from_dict(data, source=source, base_dir=folder)


def preset_data(name: str) -> dict:
    """The parsed TOML of a preset (for display with sources), variants not applied."""
    with resources.as_file(_presets_dir() / f"{name}.toml") as path:
        return read_vehicle_toml(path)


def with_changes(vehicle: Vehicle, **changes) -> Vehicle:
    """A copy of ``vehicle`` with components or single fields replaced.

    ``with_changes(v, battery=other_battery)`` replaces a component;
    ``with_changes(v, **{"battery.capacity_ah": 160})`` replaces one field, by
    the dotted names ``ems sweep`` and the vehicle files use (any depth:
    ``"genset.engine.idle_power_w"``). A ``section.key`` the vehicle-file
    schema knows is checked as a file's value would be (type, finite, range).

    Raises
    ------
    EmsInputError
        For a section the vehicle does not have, an unknown field (with the
        closest name), or a value the schema or the component refuses.
    """
    changes = {k: _plain_number(v) for k, v in changes.items()}
    plain = {k: v for k, v in changes.items() if "." not in k}
    if plain:
        from dataclasses import fields
        names = [f.name for f in fields(vehicle)]
        for key, value in plain.items():
            if key not in names:
                hint = difflib.get_close_matches(key, names, n=1)
                tip = f"did you mean '{hint[0]}'? " if hint else ""
                raise EmsInputError(f"'{key}' is not a field of the vehicle; {tip}fields: "
                                    f"{', '.join(names)}", parameter=key or "''")
            _check_like(getattr(vehicle, key), value, key)
        try:
            vehicle = replace(vehicle, **plain)
        except TypeError as exc:
            raise EmsInputError(f"cannot change the vehicle: {exc}",
                                parameter=", ".join(plain)) from None
    for key, value in changes.items():
        if "." in key:
            parts = key.split(".")
            if not all(parts):
                raise EmsInputError(f"'{key}' has an empty name part; expected "
                                    "section.field (battery.capacity_ah)", parameter=key)
            section = _schema_section(parts)
            if section is not None:
                shown = _shown(value)
                check_field(section, parts[-1], value, source=f"value {key}={shown}")
            vehicle = _replace_path(vehicle, parts, value, key)
    return vehicle


#: Dataclass paths whose last field is a vehicle-file key of another section:
#: ``genset.engine.idle_power_w`` is the file's ``engine.idle_power_w``.
#: The genset's coupling is a Transmission: its file keys are [genset_transmission]'s,
#: its gear ratios checked as [transmission]'s.
_NESTED_SECTIONS = {("genset", "engine"): ("engine",), ("genset", "generator"): ("generator",),
                    ("genset", "transmission"): ("genset_transmission", "transmission")}


def _schema_section(parts):
    """The vehicle-file section whose schema checks the dotted field ``parts``, or None."""
    head = tuple(parts[:-1])
    sections = (parts[0],) if len(parts) == 2 else _NESTED_SECTIONS.get(head, ())
    for section in sections:
        if parts[-1] in SCHEMA.get(section, {}):
            return section
    return None


def _plain_number(value):
    """A numpy scalar as the Python number a TOML file would give (np.int64(3) -> 3)."""
    if isinstance(value, np.generic) and np.ndim(value) == 0:
        return value.item()
    return value


def _shown(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, (int, float)) else repr(value)


def _check_like(current, value, key):
    """Refuse a value of another kind than the field holds, and any NaN or infinity.

    The backstop for fields the vehicle-file schema does not name (a component's
    own fields, ``genset.engine.*`` ones it lacks): a number stays a finite
    number, a flag a flag, text text, a component a component of its type.
    """
    shown = _shown(value)
    if isinstance(value, float) and not np.isfinite(value):
        raise EmsInputError(f"{shown} is not a finite number", parameter=key)
    if current is None:
        return
    if isinstance(current, bool) or isinstance(value, bool):
        if not (isinstance(current, bool) and isinstance(value, bool)):
            want = "true or false" if isinstance(current, bool) else "a number"
            raise EmsInputError(f"expected {want}, got {shown}", parameter=key)
    elif isinstance(current, (int, float)):
        if not isinstance(value, (int, float)):
            raise EmsInputError(f"expected a number, got {type(value).__name__} {shown}",
                                parameter=key)
    elif isinstance(current, str):
        if not isinstance(value, str):
            raise EmsInputError(f"expected text, got {type(value).__name__} {shown}",
                                parameter=key)
    elif isinstance(current, np.ndarray):
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise EmsInputError(f"expected numbers, got {shown}", parameter=key) from None
        if not np.all(np.isfinite(array)):
            raise EmsInputError(f"{shown}: values must be finite", parameter=key)
    elif hasattr(current, "__dataclass_fields__") and not isinstance(value, type(current)):
        raise EmsInputError(f"expected a {type(current).__name__}, got "
                            f"{type(value).__name__} {shown}", parameter=key)


def _replace_path(obj, parts, value, key):
    from dataclasses import fields
    names = [f.name for f in fields(obj)]
    head = parts[0]
    owner = ".".join(key.split(".")[:-len(parts)]) or "vehicle"
    if head not in names:
        hint = difflib.get_close_matches(head, names, n=1)
        prefix = key[:len(key) - len(".".join(parts))]
        tip = f"; did you mean '{prefix}{hint[0]}'?" if hint else ""
        raise EmsInputError(f"'{key}' is not a field of {owner}{tip}", parameter=key)
    if len(parts) == 1:
        _check_like(getattr(obj, head), value, key)
        try:
            return replace(obj, **{head: value})
        except EmsInputError:
            raise  # already names the parameter and the reason
        except (ValueError, TypeError) as exc:
            raise EmsInputError(f"{_shown(value)} is refused: {exc}", parameter=key) from None
    part = getattr(obj, head)
    if part is None:
        raise EmsInputError(f"the vehicle has no [{head}] to change ('{key}')", parameter=key)
    return replace(obj, **{head: _replace_path(part, parts[1:], value, key)})


def with_qss_maps(name: str, qss_dir=None, *, fuel_scales_with_displacement: bool = False) -> Vehicle:
    """A seed 003 preset on the QSS-Toolbox maps (kept for old scripts).

    The presets ship on those maps now, so this is :func:`load_vehicle`:
    ``name`` with the map's efficiency kept, ``name@toolbox`` with the
    toolbox's literal displacement rule (``fuel_scales_with_displacement=False``).

    Parameters
    ----------
    name : str
        ``series_phev`` or ``ice_baseline``.
    qss_dir : path-like, optional
        A folder with your own export of the QSS map CSVs (same file names);
        default the maps shipped in ``ems/data/qss``.
    fuel_scales_with_displacement : bool
        True (as the shipped presets): the Otto map's fuel flow is
        scaled from its 0.708 L to the preset's 1.6 L, keeping its
        efficiency. False (default, as this function always read): the
        toolbox's rule, fuel flow kept.
    """
    text = name if fuel_scales_with_displacement else f"{name}@toolbox"
    if qss_dir is None:
        return load_vehicle(text)
    data = vehicle_data(text)
    for section in data.values():
        if isinstance(section, dict):
            for key in ("map_file", "limits_file"):
                if str(section.get(key, "")).startswith(f"{BUNDLED_PREFIX}qss/"):
                    section[key] = str(Path(qss_dir) / section[key].split("/", 1)[1])
    return vehicle_from_dict(data, source=f"{text} with QSS maps from {qss_dir}",
                             base_dir=Path(qss_dir))
