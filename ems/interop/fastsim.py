"""FASTSim 3 cycle and vehicle files, read into ems and written back.

FASTSim 3 (NREL, ``fastsim.Cycle.from_file``, ``fastsim.Vehicle.from_file``)
keeps a drive cycle as CSV with the columns ``time_seconds`` and
``speed_meters_per_second`` and an optional ``grade`` (rise over run, a
decimal, not an angle), or as JSON/YAML with the same names as lists; a
vehicle as YAML or JSON with a ``chassis`` section, a total
``mass_kilograms``, ``pwr_aux_base_watts`` and a powertrain under
``pt_type`` (``BEV``: ``res`` battery, ``em`` motor, ``transmission``;
``Conv``: ``fc`` engine, ``fs`` fuel store; ``HEV``: both).

What maps (see :class:`ImportReport`, which lists every field that did not):

* chassis → :class:`~ems.components.road_load.VehicleBody` (drag, area,
  rolling resistance, wheel radius, wheel inertia scaled to ems' four wheels),
  air density fixed at FASTSim's default ambient (:data:`FASTSIM_AIR_DENSITY_KG_M3`);
* ``res`` → a one-resistance battery of the same energy, SOC window and
  power limit; FASTSim has no voltage, so the pack voltage is assumed
  (:data:`ASSUMED_PACK_VOLTAGE_V`) and the constant efficiency becomes the
  resistance that loses the same share at :data:`REFERENCE_BATTERY_POWER_W`;
* ``em`` → a motor map whose efficiency follows FASTSim's efficiency against
  the fraction of rated output power, in both quadrants; FASTSim has no
  motor speed, so a single reduction (:data:`ASSUMED_GEAR_RATIO`) and speed and torque
  limits that let only the power limit bind are assumed;
* ``transmission.eff_interp`` → the transmission's constant efficiency.

Not mapped: engines (``fc``: FASTSim tabulates efficiency against power
without a speed axis, ems needs a speed-torque fuel map), parallel hybrids
(ems has series hybrids), thermal models, cabin and HVAC.

YAML needs PyYAML (``pip install "ems[fastsim]"``); JSON and CSV need nothing.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ems.errors import EmsInputError

TIME = "time_seconds"
SPEED = "speed_meters_per_second"
GRADE = "grade"
#: Optional FASTSim cycle columns ems has no use for (ignored with a note).
IGNORED_CYCLE_FIELDS = ("pwr_max_charge_watts", "pwr_max_chrg_watts", "temp_amb_air_kelvin",
                        "pwr_solar_load_watts", "init_elev_meters", "dist_meters",
                        "elev_meters", "grade_interp", "elev_interp")
#: Air density of FASTSim 3's default ambient (its altitude and temperature defaults) [kg/m^3].
FASTSIM_AIR_DENSITY_KG_M3 = 1.173
#: Pack voltage assumed for a FASTSim battery, which has none [V].
ASSUMED_PACK_VOLTAGE_V = 350.0
#: Power at which the ems resistance loses FASTSim's constant efficiency share [W].
REFERENCE_BATTERY_POWER_W = 20_000.0
#: Single reduction assumed between motor and wheels (FASTSim has no motor speed) [-].
ASSUMED_GEAR_RATIO = 9.0
#: Top vehicle speed of the assumed motor speed range [m/s] (250 km/h).
ASSUMED_TOP_SPEED_MPS = 250 / 3.6


@dataclass
class ImportReport:
    """What a FASTSim file became in ems.

    Attributes
    ----------
    source : str
    mapped : dict of str -> str
        ems field -> the FASTSim field(s) it came from.
    assumed : dict of str -> str
        ems field -> why a value had to be assumed (FASTSim has no such datum).
    not_mapped : dict of str -> str
        FASTSim field -> why it was not carried over.
    """

    source: str
    mapped: dict = field(default_factory=dict)
    assumed: dict = field(default_factory=dict)
    not_mapped: dict = field(default_factory=dict)

    def __str__(self) -> str:
        lines = [f"FASTSim import of {self.source}"]
        for title, items in (("mapped", self.mapped), ("assumed", self.assumed),
                             ("not mapped", self.not_mapped)):
            lines.append(f"{title} ({len(items)}):")
            lines += [f"  {k}: {v}" for k, v in items.items()]
        return "\n".join(lines)


# ------------------------------------------------------------------- files
def _load_mapping(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise EmsInputError(f"not valid JSON: {exc}", source=str(path)) from None
    if suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise EmsInputError("reading FASTSim YAML needs PyYAML: pip install 'ems[fastsim]'",
                                source=str(path)) from None
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise EmsInputError(f"not valid YAML: {exc}", source=str(path)) from None
    raise EmsInputError(f"unknown FASTSim file type '{path.suffix}' (use .csv, .json, .yaml)",
                        source=str(path))


def _dump_mapping(data: dict, path: Path) -> Path:
    suffix = path.suffix.lower()
    if suffix == ".json":
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    elif suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise EmsInputError("writing FASTSim YAML needs PyYAML: pip install 'ems[fastsim]'",
                                source=str(path)) from None
        path.write_text("---\n" + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    else:
        raise EmsInputError(f"unknown FASTSim file type '{path.suffix}' (use .json or .yaml)",
                            source=str(path))
    return path


# ------------------------------------------------------------------ cycles
def read_cycle(path, *, name: str | None = None):
    """A :class:`~ems.cycles.DriveCycle` from a FASTSim 3 cycle file (CSV, JSON or YAML).

    Parameters
    ----------
    path : str or Path
        CSV with ``time_seconds``, ``speed_meters_per_second`` and optional
        ``grade`` (rise/run [-]); or JSON/YAML with those keys as lists.
    name : str, optional
        Cycle name; default the file's ``name`` field or its stem.

    Returns
    -------
    DriveCycle
        Grade converted to an angle [rad]; columns ems does not use are
        listed in ``provenance["ignored"]``.
    """
    from ems.cycles import DriveCycle
    path = Path(path)
    if not path.is_file():
        raise EmsInputError("no such file", source=str(path))
    if path.suffix.lower() == ".csv":
        columns = _read_csv_columns(path)
        file_name = None
    else:
        data = _load_mapping(path)
        if not isinstance(data, dict):
            raise EmsInputError("expected a mapping of column name to list", source=str(path))
        file_name = data.get("name") or None
        columns = {k: v for k, v in data.items() if k != "name"}
    for needed in (TIME, SPEED):
        if needed not in columns:
            raise EmsInputError(f"a FASTSim cycle needs the column '{needed}' (found "
                                f"{', '.join(columns) or 'none'})", source=str(path),
                                parameter=needed)
    try:
        t = np.asarray(columns[TIME], dtype=float)
        v = np.asarray(columns[SPEED], dtype=float)
        grade = np.asarray(columns[GRADE], dtype=float) if columns.get(GRADE) is not None \
            and len(columns[GRADE]) else None
    except (TypeError, ValueError) as exc:
        raise EmsInputError(f"non-numeric cycle data: {exc}", source=str(path)) from None
    ignored = [k for k in columns if k not in (TIME, SPEED, GRADE)]
    provenance = {"source": f"FASTSim 3 cycle file {path.name}",
                  "format": "fastsim3"}
    if ignored:
        provenance["ignored"] = ", ".join(ignored) + " (not used by ems)"
    grade_rad = np.arctan(grade) if grade is not None and np.any(grade != 0) else None
    return DriveCycle(name or file_name or path.stem, t, v, grade_rad=grade_rad,
                      provenance=provenance)


def _read_csv_columns(path: Path) -> dict:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    if not rows:
        raise EmsInputError("empty cycle file", source=str(path))
    header = [h.strip() for h in rows[0]]
    columns: dict = {h: [] for h in header}
    for line_no, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise EmsInputError(f"line {line_no}: {len(row)} cells, header has {len(header)}",
                                source=str(path))
        for h, cell in zip(header, row):
            columns[h].append(cell.strip())
    for h in (TIME, SPEED, GRADE):
        if h in columns:
            try:
                columns[h] = [float(c) for c in columns[h]]
            except ValueError as exc:
                raise EmsInputError(f"column '{h}': {exc}", source=str(path),
                                    parameter=h) from None
    return columns


def write_cycle(cycle, path) -> Path:
    """Write an ems cycle in FASTSim 3's format (``.csv``, ``.json`` or ``.yaml`` by suffix).

    Grade is written as rise/run (``tan`` of the ems angle), omitted for a flat cycle.
    """
    path = Path(path)
    t = np.asarray(cycle.time_s, dtype=float)
    v = np.asarray(cycle.speed_mps, dtype=float)
    grade = None if cycle.grade_rad is None else np.tan(np.asarray(cycle.grade_rad, float))
    if path.suffix.lower() == ".csv":
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow([TIME, SPEED] + ([GRADE] if grade is not None else []))
            for k in range(t.size):
                writer.writerow([repr(float(t[k])), repr(float(v[k]))]
                                + ([repr(float(grade[k]))] if grade is not None else []))
        return path
    data = {"name": cycle.name, TIME: t.tolist(), SPEED: v.tolist()}
    if grade is not None:
        data[GRADE] = grade.tolist()
    return _dump_mapping(data, path)


# ---------------------------------------------------------------- vehicles
def _interp_table(entry, where):
    """(x, y) of a FASTSim interpolator: ``{Constant: c}``, a number, or ``{data: {grid, values}}``."""
    if isinstance(entry, (int, float)):
        return None, float(entry)
    if isinstance(entry, dict) and "Constant" in entry:
        return None, float(entry["Constant"])
    try:
        data = entry["data"]
        grid = data["grid"][0]
        x = grid["data"] if isinstance(grid, dict) else grid
        values = data["values"]
        y = values["data"] if isinstance(values, dict) else values
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    except (KeyError, TypeError, IndexError):
        raise EmsInputError(f"{where}: unrecognised FASTSim interpolator", parameter=where) \
            from None


@dataclass
class FastsimVehicle:
    """A FASTSim vehicle read into ems.

    Attributes
    ----------
    vehicle : Vehicle or None
        The ems vehicle, when the powertrain maps (battery-electric).
    report : ImportReport
    fastsim_kind : str
        FASTSim's ``pt_type`` key (``BEV``, ``Conv``, ``HEV``, ...).
    """

    vehicle: object
    report: ImportReport
    fastsim_kind: str


def read_vehicle(path, *, name: str | None = None) -> FastsimVehicle:
    """Read a FASTSim 3 vehicle file (YAML or JSON) into an ems vehicle and a report.

    Parameters
    ----------
    path : str or Path
    name : str, optional
        ems name; default FASTSim's ``name`` with spaces as underscores.

    Returns
    -------
    FastsimVehicle
        ``vehicle`` is None when the powertrain does not map (conventional or
        parallel-hybrid FASTSim vehicles); the report says what did.
    """
    path = Path(path)
    if not path.is_file():
        raise EmsInputError("no such file", source=str(path))
    data = _load_mapping(path)
    if not isinstance(data, dict) or "chassis" not in data or "pt_type" not in data:
        raise EmsInputError("not a FASTSim 3 vehicle: needs 'chassis' and 'pt_type'",
                            source=str(path))
    report = ImportReport(str(path))
    kind_key, pt = next(iter(data["pt_type"].items()))
    ems_name = name or str(data.get("name") or path.stem).replace(" ", "_")
    body = _body(data, report)
    aux = _auxiliary(data, report)
    for key in ("cabin", "hvac"):
        if data.get(key) not in (None, "None"):
            report.not_mapped[key] = "no cabin thermal model in ems"
    if kind_key != "BEV":
        for part in pt:
            report.not_mapped[f"pt_type.{kind_key}.{part}"] = (
                "only battery-electric FASTSim vehicles map to an ems vehicle: engines ('fc') "
                "are tabulated against power without a speed axis, and ems hybrids are series")
        return FastsimVehicle(None, report, kind_key)
    from ems.components.transmission import Transmission
    from ems.powertrains.vehicle import RegenerativeBraking, Vehicle
    battery = _battery(pt["res"], report)
    motor = _motor(pt["em"], body.wheel_radius_m, report)
    _, eff = _interp_table(pt["transmission"].get("eff_interp", 1.0),
                           "pt_type.BEV.transmission.eff_interp")
    if not np.isscalar(eff):
        report.not_mapped["pt_type.BEV.transmission.eff_interp"] = (
            "a table: ems uses its mean as a constant efficiency")
        eff = float(np.mean(eff))
    else:
        report.mapped["transmission.efficiency"] = "pt_type.BEV.transmission.eff_interp"
    transmission = Transmission(gear_ratios=(ASSUMED_GEAR_RATIO,), efficiency=float(eff))
    report.assumed["transmission.gear_ratios"] = (
        f"[{ASSUMED_GEAR_RATIO}]: FASTSim has no motor speed; the motor limits are set so that "
        "only its power limit binds")
    report.assumed["regen.fraction"] = "1.0: FASTSim offers all braking to the motor up to its power"
    soc = pt["res"].get("state", {}).get("soc")
    initial = float(soc) if soc is not None else 0.95
    report.assumed["initial_soc"] = (f"{initial}: the file's res.state.soc" if soc is not None
                                     else "0.95")
    for key in ("thrml",):
        if pt["res"].get(key) not in (None, "None"):
            report.not_mapped[f"pt_type.BEV.res.{key}"] = "no FASTSim thermal model in ems"
    report.not_mapped.setdefault("pt_type.BEV.res.aux_supply_eff",
                                 "ems supplies the auxiliaries from the DC bus without a loss")
    vehicle = Vehicle(ems_name, "bev", body, transmission, motor=motor, battery=battery,
                      auxiliary=aux, regen=RegenerativeBraking(1.0),
                      initial_soc=min(max(initial, battery.soc_min), battery.soc_max),
                      sources={"fastsim_file": str(path)},
                      description=f"FASTSim 3 vehicle {data.get('name', path.stem)} (translated)")
    return FastsimVehicle(vehicle, report, kind_key)


def _body(data, report):
    from ems.components.road_load import VehicleBody
    ch = data["chassis"]
    mass = data.get("mass_kilograms")
    if mass in (None, "~"):
        mass = (ch.get("glider_mass_kilograms") or 0.0) + (ch.get("cargo_mass_kilograms") or 0.0)
        report.mapped["body.mass_kg"] = ("chassis.glider_mass_kilograms + cargo_mass_kilograms "
                                         "(no total mass_kilograms; component masses left out)")
    else:
        report.mapped["body.mass_kg"] = "mass_kilograms"
    wheels = int(ch.get("num_wheels", 4) or 4)
    inertia = float(ch.get("wheel_inertia_kilogram_square_meters", 0.0) or 0.0) * wheels / 4.0
    body = VehicleBody(mass_kg=float(mass), drag_coefficient=float(ch["drag_coef"]),
                       frontal_area_m2=float(ch["frontal_area_square_meters"]),
                       rolling_resistance_coefficient=float(ch["wheel_rr_coef"]),
                       wheel_radius_m=float(ch["wheel_radius_meters"]),
                       wheel_inertia_kg_m2=inertia, air_density_kg_m3=FASTSIM_AIR_DENSITY_KG_M3)
    report.mapped.update({
        "body.drag_coefficient": "chassis.drag_coef",
        "body.frontal_area_m2": "chassis.frontal_area_square_meters",
        "body.rolling_resistance_coefficient": "chassis.wheel_rr_coef",
        "body.wheel_radius_m": "chassis.wheel_radius_meters",
        "body.wheel_inertia_kg_m2": f"chassis.wheel_inertia_kilogram_square_meters x "
                                    f"{wheels} wheels / 4 (ems counts four)"})
    report.assumed["body.air_density_kg_m3"] = (
        f"{FASTSIM_AIR_DENSITY_KG_M3}: FASTSim's default ambient (its altitude and temperature)")
    for key in ("cg_height_meters", "wheel_fric_coef", "drive_type", "drive_axle_weight_frac",
                "wheel_base_meters", "tire_code"):
        if ch.get(key) is not None:
            report.not_mapped[f"chassis.{key}"] = "no traction limit or axle loads in ems"
    return body


def _auxiliary(data, report):
    from ems.components.auxiliaries import AuxiliaryLoad
    report.mapped["auxiliary.constant_power_w"] = "pwr_aux_base_watts"
    return AuxiliaryLoad(constant_power_w=float(data.get("pwr_aux_base_watts", 0.0) or 0.0))


def _battery(res, report):
    from ems.components.battery import BatteryParams
    energy = float(res["energy_capacity_joules"])
    u = ASSUMED_PACK_VOLTAGE_V
    _, eff = _interp_table(res.get("eff_interp", {"Constant": 1.0}), "pt_type.BEV.res.eff_interp")
    if not np.isscalar(eff):
        report.not_mapped["pt_type.BEV.res.eff_interp"] = "a table: ems uses its mean"
        eff = float(np.mean(eff))
    # Loss share (1 - eff) at the reference power: R P / U^2 = 1 - eff.
    r = max((1.0 - float(eff)) * u ** 2 / REFERENCE_BATTERY_POWER_W, 1e-6)
    p_max = float(res.get("pwr_out_max_watts", np.inf) or np.inf)
    i_max = p_max / u if np.isfinite(p_max) else np.inf
    report.mapped["battery.capacity_ah"] = (f"pt_type.BEV.res.energy_capacity_joules / "
                                            f"{u:g} V / 3600")
    report.mapped["battery.soc_min, soc_max"] = "pt_type.BEV.res.min_soc, max_soc"
    report.mapped["battery.max_*_current_a"] = f"pt_type.BEV.res.pwr_out_max_watts / {u:g} V"
    report.assumed["battery.ocv_v"] = f"{u:g} V constant: a FASTSim battery has no voltage"
    report.assumed["battery.r_*_ohm"] = (
        f"{r:.4g} Ohm: loses FASTSim's constant 1 - eff = {1 - eff:.4f} at "
        f"{REFERENCE_BATTERY_POWER_W / 1e3:g} kW (ems' loss grows with the current, FASTSim's "
        "is proportional to the power)")
    return BatteryParams(level="rint", capacity_ah=energy / u / 3600.0,
                         soc_grid=np.array([0.0, 1.0]), ocv_v=np.array([u, u]),
                         r_discharge_ohm=np.array([r, r]), r_charge_ohm=np.array([r, r]),
                         soc_min=float(res.get("min_soc", 0.0)),
                         soc_max=float(res.get("max_soc", 1.0)),
                         max_discharge_current_a=i_max, max_charge_current_a=i_max,
                         description="FASTSim 3 res (translated)")


def _motor(em, wheel_radius_m, report):
    from ems.components.electric_machine import FACTOR, MachineMap
    p_max = float(em["pwr_out_max_watts"])
    frac, eff = _interp_table(em["eff_interp_achieved"], "pt_type.BEV.em.eff_interp_achieved")
    if frac is None:
        frac, eff = np.array([0.0, 1.0]), np.array([eff, eff])
    w_max = ASSUMED_TOP_SPEED_MPS / wheel_radius_m * ASSUMED_GEAR_RATIO
    # Base speed at 5 km/h: below it the torque limit, above it the power limit binds.
    t_max = p_max / (5 / 3.6 / wheel_radius_m * ASSUMED_GEAR_RATIO)
    # Grids dense where the power fraction changes fastest (low torque, low speed): the
    # table is bilinear in speed and torque, FASTSim's efficiency a function of their product.
    w_base = p_max / t_max
    w_grid = np.unique(np.concatenate(([0.0, w_base], np.geomspace(2.0, w_max, 90))))
    t_pos = np.geomspace(0.2, t_max, 110)
    tiny = 1e-9 * t_max
    t_grid = np.concatenate((-t_pos[::-1], [-tiny, tiny], t_pos))
    w_mesh, t_mesh = np.meshgrid(w_grid, t_grid, indexing="ij")
    fraction = np.clip(np.abs(w_mesh * t_mesh) / p_max, frac[0], frac[-1])
    e = np.interp(fraction, frac, eff)
    # FASTSim clamps a negative output fraction to 0 when its grid starts at 0, so it
    # regenerates at one constant efficiency: the curve's first value.
    e_regen = np.interp(np.clip(-np.abs(w_mesh * t_mesh) / p_max, frac[0], frac[-1]), frac, eff)
    table = np.where(t_mesh > 0, 1.0 / e, e_regen)
    limit = np.minimum(t_max, p_max / np.maximum(w_grid, 1e-9))
    report.mapped["motor.max_power_w"] = "pt_type.BEV.em.pwr_out_max_watts"
    report.mapped["motor efficiency"] = (
        "pt_type.BEV.em.eff_interp_achieved against the fraction of rated output power; "
        "regenerating at the curve's value at the most negative fraction it has (FASTSim "
        f"clamps below the grid: {float(eff[0]):.3f} for a grid from 0)")
    report.assumed["motor.max_speed_rad_s, max_torque_nm"] = (
        f"{w_max:.0f} rad/s (250 km/h) and {t_max:.0f} N m (rated power at 5 km/h): FASTSim "
        "limits the motor's power only")
    report.not_mapped["pt_type.BEV.em.eff_interp_at_max_input"] = (
        "FASTSim's efficiency at the input limit; ems limits the output power")
    return MachineMap(w_grid, t_grid, table, FACTOR, w_grid, limit, float(w_max), 0.0,
                      "FASTSim 3 em (translated)")


def write_vehicle(vehicle, path) -> tuple[Path, ImportReport]:
    """Write an ems vehicle as a FASTSim 3 vehicle file (YAML or JSON by suffix).

    The chassis, total mass, auxiliary power and, for a battery-electric
    vehicle, battery, motor and transmission are written; an APU (genset or
    fuel cell) and an engine have no FASTSim counterpart here and are listed
    in the returned report. Efficiencies FASTSim holds as constants or
    curves against power are taken from the ems components: the battery at
    :data:`REFERENCE_BATTERY_POWER_W`, the motor along its rated-power range at
    the speed of 50 km/h.

    Returns
    -------
    (Path, ImportReport)
        The file, and what was written from what (``not_mapped``: ems parts
        without a FASTSim field).
    """
    from ems.components.electric_machine import electrical_power_w
    path = Path(path)
    report = ImportReport(vehicle.name)
    b = vehicle.body
    chassis = {"drag_coef": b.drag_coefficient, "frontal_area_square_meters": b.frontal_area_m2,
               "wheel_rr_coef": b.rolling_resistance_coefficient,
               "wheel_inertia_kilogram_square_meters": b.wheel_inertia_kg_m2
               + b.rotating_mass_fraction * b.mass_kg * b.wheel_radius_m ** 2 / 4.0,
               "num_wheels": 4, "wheel_radius_meters": b.wheel_radius_m,
               "cg_height_meters": 0.53, "wheel_fric_coef": 0.8, "drive_type": "FWD",
               "drive_axle_weight_frac": 0.6, "wheel_base_meters": 2.6,
               "glider_mass_kilograms": b.mass_kg, "cargo_mass_kilograms": 0.0}
    report.mapped["chassis"] = "body (rotating_mass_fraction as extra wheel inertia)"
    report.assumed["chassis.cg_height_meters, wheel_fric_coef, drive_type, ..."] = (
        "FASTSim's example values: ems has no traction limit")
    if b.air_density_kg_m3 != FASTSIM_AIR_DENSITY_KG_M3:
        report.not_mapped["body.air_density_kg_m3"] = (
            f"{b.air_density_kg_m3}: FASTSim computes air density from its ambient")
    pt: dict = {}
    if vehicle.kind == "bev":
        bat = vehicle.battery
        u = float(np.mean(bat.ocv_v))
        i_ref = REFERENCE_BATTERY_POWER_W / u
        r = float(np.mean(bat.r_discharge_ohm))
        eff = 1.0 - r * i_ref ** 2 / REFERENCE_BATTERY_POWER_W
        pt["BEV"] = {
            "res": {"thrml": "None", "pwr_out_max_watts": float(min(
                        bat.max_discharge_current_a * u, 1e7)),
                    "energy_capacity_joules": float(bat.nominal_energy_j),
                    "eff_interp": {"Constant": eff}, "min_soc": bat.soc_min,
                    "max_soc": bat.soc_max, "save_interval": 1},
            "em": _fastsim_motor(vehicle, electrical_power_w),
            "transmission": {"eff_interp": vehicle.transmission.efficiency, "save_interval": 1}}
        report.mapped["pt_type.BEV"] = "battery, motor, transmission"
        report.assumed["pt_type.BEV.res.eff_interp"] = (
            f"Constant {eff:.4f}: the ems resistance's loss share at "
            f"{REFERENCE_BATTERY_POWER_W / 1e3:g} kW")
    else:
        for part in ("genset", "engine", "fuel_cell", "dcdc"):
            if getattr(vehicle, part) is not None:
                report.not_mapped[part] = f"a {vehicle.kind} ems vehicle has no FASTSim 3 " \
                                          "counterpart written here (BEV only)"
        raise EmsInputError(f"writing FASTSim vehicles covers battery-electric ones; "
                            f"'{vehicle.name}' is {vehicle.kind}", parameter="vehicle")
    data = {"name": vehicle.name, "min_fastsim_version": "3.1.0", "doc": vehicle.description
            or None, "year": None, "make": None, "model": None, "trim": None, "pt_type": pt,
            "chassis": chassis, "cabin": "None", "hvac": "None", "mass_kilograms": b.mass_kg,
            "pwr_aux_base_watts": vehicle.auxiliary.constant_power_w, "save_interval": 1}
    report.mapped["pwr_aux_base_watts"] = "auxiliary.constant_power_w (its mean for a cycling load)"
    return _dump_mapping(data, path), report


def _fastsim_motor(vehicle, electrical_power_w):
    m = vehicle.motor
    ratio = vehicle.transmission.gear_ratios[0] * vehicle.transmission.final_drive_ratio
    w = min(50 / 3.6 / vehicle.body.wheel_radius_m * ratio, 0.9 * m.max_speed_rad_s)
    p_max = float(m.max_power_w)
    frac = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0])
    t = np.maximum(frac, 1e-3) * p_max / w
    t = np.minimum(t, float(m.max_torque_nm(np.array([w]))[0]))
    p_el, _ = electrical_power_w(m, np.full(t.size, w), t)
    eff = np.clip(w * t / np.maximum(p_el, 1e-9), 0.01, 1.0)
    table = {"data": {"grid": [{"v": 1, "dim": [frac.size], "data": frac.tolist()}],
                      "values": {"v": 1, "dim": [frac.size], "data": eff.tolist()}},
             "strategy": "Linear", "extrapolate": "Error"}
    return {"eff_interp_achieved": table, "eff_interp_at_max_input": table,
            "pwr_out_max_watts": p_max, "save_interval": 1}

