"""The KPIs of a run: the one place each figure is defined.

* :func:`compute_kpis`: consumption, SOC, APU use, energy by path and
  feasibility of a run, units in the keys, with the headline ageing figures
  (:func:`ems.ageing.run_ageing_kpis`); ``summary=True`` returns the
  headline subset (:data:`SUMMARY_KEYS`) of the same computation, as sweeps
  use it.
* :func:`consumption`: the headline consumption of a vehicle with its unit
  (:data:`CONSUMPTION_UNITS`): L/100km of gasoline, g H2/km, or battery
  Wh/km; :func:`unit_suffix` turns the unit into a field-name suffix.
* :func:`fuel_mass_kg`: fuel (or hydrogen) mass of a run; :func:`fuel_kpis`:
  the fuel figures of a mass over a distance (also for the convex bound).
* :func:`soc_correction` / :func:`soc_corrected_consumption`: the
  consumption with the final SOC brought back to a reference SOC.

SOC correction (used by ``ems bench``, ``ems sweep``, ``ems compare-forward``
and ``ems dp --compare``): the chemical energy between the final and the
reference SOC, E = C ∫ OCV(q) dq from SOC_final to SOC_ref (capacity C [A s],
OCV the battery's own table), is made up by the APU at its best efficiency
(the highest DC-bus energy per fuel energy on its table,
:attr:`ems.powertrains.apu.ApuTable.best_efficiency`), so that the correction
is the same for every strategy and does not reward a strategy for its own
efficiency. A battery-electric vehicle adds E / 3600 / km [Wh/km]; a parallel
hybrid prices E at its engine's best brake efficiency. See ``docs/kpis.md``.
"""

from __future__ import annotations

import numpy as np

from ems.components.tank import fuel_range_km, tank_level

#: Unit of :func:`consumption` per fuel.
CONSUMPTION_UNITS = {"gasoline": "L/100km", "hydrogen": "g H2/km", "electricity": "Wh/km"}
#: The KPI key holding that consumption.
CONSUMPTION_KEYS = {"gasoline": "fuel_l_per_100km", "hydrogen": "h2_g_per_km",
                    "electricity": "battery_wh_per_km"}
#: Field-name suffix of each unit (``consumption_<suffix>`` in files and JSON).
UNIT_SUFFIXES = {"L/100km": "l_per_100km", "g H2/km": "h2_g_per_km", "Wh/km": "wh_per_km"}

#: Unit-named field of each consumption figure, by the row's unit (benchmark and sweep rows).
UNIT_NAMED_FIELDS = {
    "consumption": {"L/100km": "fuel_l_per_100km", "g H2/km": "h2_g_per_km",
                    "Wh/km": "battery_wh_per_km"},
    "consumption_corrected": {"L/100km": "fuel_corrected_l_per_100km",
                              "g H2/km": "h2_corrected_g_per_km",
                              "Wh/km": "battery_corrected_wh_per_km"},
    "fuel_corrected": {"L/100km": "fuel_corrected_l_per_100km",
                       "g H2/km": "h2_corrected_g_per_km",
                       "Wh/km": "battery_corrected_wh_per_km"},
    "dp_at_final_soc": {"L/100km": "dp_at_final_soc_l_per_100km",
                        "g H2/km": "dp_at_final_soc_h2_g_per_km"},
}


#: The signals ``compute_kpis(..., summary=True)`` reads.
SUMMARY_SIGNALS = ("fuel_rate_kg_s", "apu_on")
#: What ``compute_kpis(..., summary=True)`` returns (those present for the vehicle).
SUMMARY_KEYS = ("distance_km", "initial_soc", "final_soc", "apu_on_fraction", "apu_starts",
                "feasible", "fuel_kg", "fuel_l_per_100km", "h2_g", "h2_g_per_km",
                "first_infeasible")


def consumption(vehicle, kpis) -> tuple[float, str]:
    """The headline consumption of a run and its unit.

    Returns
    -------
    value : float
        Fuel [L/100 km], hydrogen [g/km] or battery energy [Wh/km].
    unit : str
        ``"L/100km"``, ``"g H2/km"`` or ``"Wh/km"``.
    """
    key = CONSUMPTION_KEYS[vehicle.fuel]
    return float(kpis.get(key, 0.0)), CONSUMPTION_UNITS[vehicle.fuel]


def unit_suffix(unit: str) -> str:
    """``"L/100km"`` -> ``"l_per_100km"`` (field names carry their unit)."""
    return UNIT_SUFFIXES[unit]


def unit_named(row) -> dict:
    """A row for the files and ``--json``: consumption fields carry their unit in the name.

    The tables show one consumption column and a unit column (the benchmark
    mixes liquid fuel and hydrogen); scripts get ``fuel_l_per_100km`` or
    ``h2_g_per_km`` (and their SOC-corrected and DP-at-final-SOC fields)
    instead, without the unit column. Used for the sweep's rows too.
    """
    out = {k: v for k, v in row.items() if not k.startswith("_")}
    unit = out.pop("unit", None)
    for key, names in UNIT_NAMED_FIELDS.items():
        value = out.pop(key, None)
        if unit in names and value is not None:
            out[names[unit]] = value
    return out


def fuel_mass_kg(kpis) -> float:
    """Fuel or hydrogen mass of a run [kg] (0 for a battery-electric vehicle)."""
    if "fuel_kg" in kpis:
        return float(kpis["fuel_kg"])
    return float(kpis.get("h2_g", 0.0)) / 1000.0


def best_apu_efficiency(vehicle, plant=None) -> float:
    """Highest DC-bus energy per fuel energy of the vehicle's APU [-] (its plant table).

    A parallel or power-split hybrid has no APU on the bus: its engine's
    highest brake efficiency on its map (within the full-load curve) stands for
    it, at the fuel of an engine that delivers the torque
    (:func:`ems.components.engine.delivering_fuel_power_w`: never below its map;
    the idle rule's flat idle fuel up to P_idle / w_idle is for an idling
    engine, and on the power split's map it read 0.95 at idle speed).
    """
    if vehicle.kind in ("parallel", "power_split"):
        from ems.components.engine import engine_fuel_power_array
        e = vehicle.engine
        w, t = np.meshgrid(e.speed_grid_rad_s, e.torque_grid_nm, indexing="ij")
        fuel, ok = engine_fuel_power_array(e, w, t)
        # delivering_fuel_power_w on the grid's own points (its interpolation is the table).
        fuel = np.maximum(fuel, e.fuel_lhv_j_per_kg * np.maximum(e.fuel_rate_kg_s, 0.0)
                          + e.auxiliary_power_w)
        useful = ok & (fuel > 0) & (t > e.cutoff_torque_nm)
        return float(np.max(np.where(useful, w * t / np.where(fuel > 0, fuel, 1.0), 0.0)))
    from ems.powertrains.apu import apu_table
    if plant is None:
        from ems.cycles.drive_cycle import DriveCycle
        from ems.powertrains.plant import build_plant
        standstill = DriveCycle("standstill", np.array([0.0, 1.0]), np.zeros(2))
        plant = build_plant(vehicle, standstill)
    return apu_table(plant, "the SOC correction").best_efficiency


def soc_correction(vehicle, kpis, reference_soc=None, *, plant=None) -> float:
    """Consumption that brings the final SOC back to ``reference_soc`` (module docstring).

    Parameters
    ----------
    vehicle : Vehicle
    kpis : mapping
        A run's KPIs: ``initial_soc``, ``final_soc``, ``distance_km``.
    reference_soc : float, optional
        SOC to restore [-]; default the run's initial SOC.
    plant : Plant, optional
        The run's plant (its APU table); built on a standstill cycle if not given.

    Returns
    -------
    float
        In the unit of :func:`consumption`: positive when the run ended below
        the reference SOC. 0 for a vehicle without a battery.
    """
    return soc_corrections(vehicle, [kpis], reference_soc, plant=plant)[0]


def soc_corrections(vehicle, runs, reference_soc=None, *, plant=None) -> list[float]:
    """:func:`soc_correction` of many runs of one vehicle (its one implementation).

    The APU's best efficiency is found once and the OCV integrals of all runs
    are one array operation, each row computed as :func:`charge_energy_j`
    computes it alone (a sweep's batch of runs would otherwise spend more time
    here than in the runs); the values do not depend on the other rows.

    Parameters
    ----------
    vehicle : Vehicle
    runs : sequence of mapping
        Each run's KPIs (``initial_soc``, ``final_soc``, ``distance_km``).
    reference_soc : float, optional
        SOC to restore [-]; default each run's initial SOC.
    plant : Plant, optional
        The runs' plant (its APU table).
    """
    battery = vehicle.battery
    out = [0.0] * len(runs)
    if battery is None:
        return out
    refs = {i: k["initial_soc"] if reference_soc is None else float(reference_soc)
            for i, k in enumerate(runs) if "final_soc" in k}
    # A run that ends at its reference SOC needs no correction (0.0, as charge_energy_j
    # gives); it is left out because np.linspace takes another formula for every row
    # when one row has a zero step.
    have = [i for i in refs if runs[i]["final_soc"] != refs[i]]
    if not have:
        return out
    final = np.array([runs[i]["final_soc"] for i in have], dtype=float)
    reference = np.array([refs[i] for i in have], dtype=float)
    km = np.array([runs[i]["distance_km"] for i in have], dtype=float)
    # Rows contiguous, so that each row's trapezoid sum is NumPy's pairwise sum of that row
    # alone, as for one run.
    q = np.ascontiguousarray(np.linspace(final, reference, 50, axis=-1))
    chem_j = battery.capacity_c * np.trapezoid(battery.ocv(q), q, axis=-1)
    if vehicle.fuel == "electricity":
        values = chem_j / 3600.0 / km
    else:
        kg = chem_j / best_apu_efficiency(vehicle, plant)
        if vehicle.fuel == "gasoline":
            engine = vehicle.engine if vehicle.genset is None else vehicle.genset.engine
            values = kg / engine.fuel_lhv_j_per_kg / engine.fuel_density_kg_per_l / (km / 100)
        else:
            from ems.components.fuel_cell import H2_LHV_J_PER_KG
            values = kg / H2_LHV_J_PER_KG * 1000 / km
    for i, value in zip(have, values):
        out[i] = float(value)
    return out


def charge_energy_j(battery, soc_from, soc_to) -> float:
    """Chemical energy from ``soc_from`` to ``soc_to`` [J]: capacity x the integral of the OCV."""
    q = np.linspace(soc_from, soc_to, 50)
    return float(battery.capacity_c * np.trapezoid(battery.ocv(q), q))


def soc_correction_fuel_kg(vehicle, soc_from, soc_to, *, plant=None, efficiency=None) -> float:
    """Fuel [kg] (hydrogen for fuel-cell vehicles) worth the charge from ``soc_from`` to
    ``soc_to`` at the APU's best efficiency; negative when ``soc_to`` < ``soc_from``.

    ``efficiency``: :func:`best_apu_efficiency` of the vehicle, if the caller keeps it
    (it reads the whole engine map or APU table).
    """
    chem_j = charge_energy_j(vehicle.battery, soc_from, soc_to)
    if efficiency is None:
        efficiency = best_apu_efficiency(vehicle, plant)
    kg = chem_j / efficiency
    if vehicle.fuel == "gasoline":
        engine = vehicle.engine if vehicle.genset is None else vehicle.genset.engine
        return kg / engine.fuel_lhv_j_per_kg
    from ems.components.fuel_cell import H2_LHV_J_PER_KG
    return kg / H2_LHV_J_PER_KG


def soc_corrected_consumption(vehicle, kpis, reference_soc=None, *, plant=None) -> float:
    """:func:`consumption` plus :func:`soc_correction` (same unit)."""
    return consumption(vehicle, kpis)[0] + soc_correction(vehicle, kpis, reference_soc,
                                                          plant=plant)


def fuel_kpis(vehicle, fuel_kg: float, distance_km: float) -> dict:
    """The fuel figures of a fuel mass [kg] over a distance [km], units in the keys.

    Gasoline: ``fuel_kg``, ``fuel_l``, ``fuel_l_per_100km``; hydrogen: ``h2_g``,
    ``h2_g_per_km``; nothing for a battery-electric vehicle. NaN per km when
    the distance is 0.
    """
    out: dict = {}
    if vehicle.fuel == "gasoline":
        density = (vehicle.engine or vehicle.genset.engine).fuel_density_kg_per_l
        out["fuel_kg"] = fuel_kg
        out["fuel_l"] = fuel_kg / density
        out["fuel_l_per_100km"] = out["fuel_l"] / distance_km * 100 if distance_km > 0 \
            else float("nan")
    elif vehicle.fuel == "hydrogen":
        out["h2_g"] = fuel_kg * 1000.0
        out["h2_g_per_km"] = fuel_kg * 1000.0 / distance_km if distance_km > 0 \
            else float("nan")
    return out


def first_infeasible(demand, codes) -> tuple[int, str | None]:
    """Number of infeasible steps, and a message naming the first (None if all feasible).

    A step is infeasible when the vehicle cannot follow the cycle there
    (``demand.infeasible``: motor, transmission) or the plant step returned
    a non-zero code (battery, APU): the first of either is named.
    """
    bad = np.flatnonzero((np.asarray(codes) != 0) | demand.infeasible)
    if not bad.size:
        return 0, None
    k = int(bad[0])
    return int(bad.size), infeasible_message(demand, k, int(codes[k]), int(bad.size))


def infeasible_message(demand, first_step: int, first_code: int, n_bad: int) -> str:
    """The :func:`first_infeasible` message: step ``first_step`` (0-based) is the first of
    ``n_bad`` infeasible steps, ``first_code`` the plant step's code there."""
    from ems.powertrains.plant import CODE_TEXT  # numba: imported when a run is there
    k = first_step
    reason = demand.reason[k] if demand.infeasible[k] else CODE_TEXT.get(first_code, "?")
    return f"step {k + 1} (t = {demand.time_s[k]:g} s): {reason}; {n_bad} infeasible steps"


def summary_kpis(plant, fuel_kg: float, initial_soc: float, final_soc: float,
                 apu_on_time_s: float, apu_starts: int, n_bad: int, first_bad: int = -1,
                 first_code: int = 0, duration_s: float | None = None) -> dict:
    """:data:`SUMMARY_KEYS` of a run from its totals (``compute_kpis(..., summary=True)``).

    Parameters
    ----------
    fuel_kg : float
        Fuel (hydrogen) of the run [kg]: the sum of fuel rate x step length.
    initial_soc, final_soc : float
        SOC at the start and the end [-].
    apu_on_time_s : float
        Sum of the step lengths with the APU on [s].
    apu_starts : int
    n_bad, first_bad, first_code : int
        Infeasible steps (plant or demand), the first of them (0-based) and the
        plant step's code there (:func:`infeasible_message`).
    duration_s : float, optional
        The cycle's duration, ``np.sum`` of its steps [s] (computed when not given).
    """
    d = plant.demand
    v = plant.vehicle
    km = d.distance_m / 1000.0
    kpis: dict = {"distance_km": km}
    kpis.update(fuel_kpis(v, fuel_kg, km))
    if v.battery is not None:
        kpis["initial_soc"] = initial_soc
        kpis["final_soc"] = final_soc
    duration_s = float(np.sum(d.dt_s)) if duration_s is None else duration_s
    kpis["apu_on_fraction"] = apu_on_time_s / duration_s
    kpis["apu_starts"] = apu_starts
    kpis["feasible"] = n_bad == 0
    if n_bad:
        kpis["first_infeasible"] = infeasible_message(d, first_bad, first_code, n_bad)
    return {key: kpis[key] for key in SUMMARY_KEYS if key in kpis}


def _apu_starts(on) -> int:
    return int(np.sum(on[1:] & ~on[:-1]) + (1 if on.size and on[0] else 0))


def compute_kpis(plant, signals, states, codes, *, summary: bool = False) -> dict:
    """Consumption, SOC and energy-by-path figures of a run (units in the keys).

    Parameters
    ----------
    plant : Plant
    signals : mapping of str -> ndarray
        Step signals by name (plant and, for the full set, demand signals).
    states : ndarray (n + 1, 4)
        Plant state at every sample.
    codes : ndarray of int
        Plant-step code of every step.
    summary : bool
        Return only :data:`SUMMARY_KEYS` (consumption, SOC, APU on-fraction
        and starts, feasibility): the same values as the full set, without
        the energy by path (sweeps need nothing else).
    """
    d = plant.demand
    v = plant.vehicle
    dt = d.dt_s
    km = d.distance_m / 1000.0
    full = not summary
    fuel_kg = float(np.sum(signals["fuel_rate_kg_s"] * dt))
    if summary:
        on = signals["apu_on"] > 0.5
        bad = np.flatnonzero((np.asarray(codes) != 0) | d.infeasible)
        first = int(bad[0]) if bad.size else -1
        return summary_kpis(plant, fuel_kg, float(states[0, 0]), float(states[-1, 0]),
                            float(np.sum(dt[on])), _apu_starts(on), int(bad.size), first,
                            int(codes[first]) if bad.size else 0)
    energy = (lambda p: float(np.sum(p * dt)))
    kpis: dict = {"distance_km": km, "duration_s": float(np.sum(dt))}
    kpis.update(fuel_kpis(v, fuel_kg, km))
    if full:
        kpis["fuel_energy_j"] = energy(signals["fuel_power_w"])
        if v.tank is not None:
            kpis["tank_level_final"] = tank_level(v.tank, fuel_kg)
            kpis["fuel_range_km"] = fuel_range_km(v.tank, fuel_kg, km)
    if v.battery is not None:
        if full:
            e_batt = energy(signals["battery_power_w"])
            kpis["battery_energy_j"] = e_batt
            kpis["battery_wh_per_km"] = e_batt / 3600.0 / km if km > 0 else float("nan")
        kpis["initial_soc"] = float(states[0, 0])
        kpis["final_soc"] = float(states[-1, 0])
        kpis["delta_soc"] = float(states[-1, 0] - states[0, 0])
    on = signals["apu_on"] > 0.5
    kpis["apu_on_time_s"] = float(np.sum(dt[on]))
    kpis["apu_on_fraction"] = kpis["apu_on_time_s"] / kpis["duration_s"]
    kpis["apu_starts"] = _apu_starts(on)
    if full:
        wheel = signals["wheel_power_w"]
        kpis["wheel_traction_energy_j"] = energy(np.maximum(wheel, 0))
        kpis["wheel_braking_energy_j"] = energy(np.minimum(wheel, 0))
        kpis["regenerated_energy_j"] = energy(np.minimum(signals["motor_power_w"], 0))
        kpis["friction_brake_energy_j"] = energy(signals["friction_brake_w"])
        kpis["transmission_loss_j"] = energy(signals["transmission_loss_w"])
        kpis["motor_loss_j"] = energy(signals["motor_loss_w"])
        kpis["battery_loss_j"] = energy(signals["battery_loss_w"])
        kpis["apu_loss_j"] = energy(signals["apu_loss_w"])
        kpis["dcdc_loss_j"] = energy(signals["dcdc_loss_w"])
        kpis["auxiliary_energy_j"] = energy(signals["auxiliary_power_w"])
        from ems.ageing import run_ageing_kpis  # numba: imported when a run is there
        kpis.update(run_ageing_kpis(signals, states, dt, v))
    n_bad, message = first_infeasible(d, codes)
    kpis["feasible"] = n_bad == 0
    if message is not None:
        kpis["first_infeasible"] = message
    from ems.powertrains.plant import CODE_TEXT
    causes: dict = {}
    for k in np.flatnonzero((codes != 0) | d.infeasible):
        # "motor speed 505 rad/s above ..." -> "motor speed limit"
        cause = " ".join(d.reason[k].split()[:2]) + " limit" if d.infeasible[k] else \
            CODE_TEXT.get(int(codes[k]), "?")
        causes[cause] = causes.get(cause, 0) + 1
    kpis["infeasible_causes"] = causes
    return kpis
