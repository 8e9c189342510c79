"""Ageing as a KPI of a run, and its cost as equivalent fuel.

``ageing_kpis(result, vehicle)`` reads a :class:`~ems.simulate.Result`'s
signals (battery current, SOC, battery temperature, APU power and on/off) and
evaluates the component equations of :mod:`ems.components.ageing` on them:
battery Ah throughput, equivalent full cycles, severity-weighted throughput,
life fraction and capacity loss, and for fuel-cell vehicles the voltage decay
[uV/cell] split by cause. ``ageing_cost_kg`` turns the life used into
equivalent fuel with a documented price parameterisation.

Every run's KPIs (:func:`ems.kpis.compute_kpis`, full set) carry the headline
figures from :func:`run_ageing_kpis`, one compiled pass over the run's battery
current, SOC, temperature and APU power on the same point kernels
(``battery_capacity_loss_percent``, ``battery_life_used_fraction``,
``battery_throughput_ah``; ``fc_voltage_loss_percent``,
``fc_life_used_fraction``), equal to :func:`ageing_kpis`'s (test), which gives
the full breakdown.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from numba import njit

from ems.components.ageing import (FUEL_CELL_CAUSES, FuelCellDegradationParams, SeverityParams,
                                   battery_life_fraction_packed, battery_step_life_fraction,
                                   fuel_cell_events_point, fuel_cell_rates_percent,
                                   fuel_cell_step_events, nominal_throughput_to_end_of_life_ah,
                                   percent_to_microvolt_per_cell, severity_factor,
                                   severity_packed, wang_capacity_loss_percent)
from ems.errors import EmsInputError

# Columns of Result.state (ems.powertrains.plant: SOC, V_RC, TEMP, APU_ON).
_STATE_SOC, _STATE_TEMP, _STATE_APU_ON = 0, 2, 3


@dataclass(frozen=True)
class AgeingParams:
    """Parameters of the ageing KPIs.

    Attributes
    ----------
    battery : SeverityParams
        Battery severity-factor model (with the Wang et al. law inside).
    fuel_cell : FuelCellDegradationParams
        Fuel-cell decay rates.
    fuel_cell_reference_cell_voltage_v : float, optional
        Cell voltage [V] the fuel-cell rates (in %) refer to; default the
        vehicle's cell voltage at rated net power.
    """

    battery: SeverityParams = field(default_factory=SeverityParams)
    fuel_cell: FuelCellDegradationParams = field(default_factory=FuelCellDegradationParams)
    fuel_cell_reference_cell_voltage_v: float | None = None


def fuel_cell_rating(fuel_cell):
    """Rated net power [W] and the cell voltage at it [V] of a FuelCellSystem."""
    table = fuel_cell.operating_table()
    rated = float(table["net_power_w"][-1])
    return rated, float(table["stack_voltage_v"][-1]) / fuel_cell.n_cells


def ageing_kpis(result, vehicle, params: AgeingParams = AgeingParams()) -> dict:
    """Ageing KPIs of a run (units in the keys).

    Parameters
    ----------
    result : Result or mapping
        A :class:`~ems.simulate.Result`, or a mapping with ``signals``
        (``battery_current_a``, ``apu_power_w``, ``apu_on``), ``state`` (n x 4:
        SOC, RC voltage, temperature [K], APU on) and ``time_s``.
    vehicle : Vehicle
        The vehicle of the run (battery capacity, fuel cell rating).
    params : AgeingParams

    Returns
    -------
    dict
        Battery (when the vehicle has one): ``battery_throughput_ah``,
        ``battery_equivalent_full_cycles`` (throughput / (2 capacity)),
        ``battery_severity_weighted_throughput_ah`` (sum sigma |I| dt),
        ``battery_mean_severity`` (weighted / plain throughput),
        ``battery_nominal_throughput_to_eol_ah`` (Gamma),
        ``battery_life_used_fraction``, ``battery_capacity_loss_percent``
        (end-of-life loss x life fraction: the run's share at a linear life),
        ``battery_capacity_loss_fresh_cell_percent`` (Wang's law for a fresh
        cell at the run's throughput, mean C-rate and mean temperature: the
        concave start of life, not additive over runs).
        Fuel cell: ``fc_voltage_loss_uv_per_cell`` and
        ``fc_voltage_loss_<cause>_uv_per_cell`` for load_change, start_stop,
        idle, high_power; ``fc_life_used_fraction``, ``fc_starts``,
        ``fc_idle_time_s``, ``fc_high_power_time_s``,
        ``fc_load_change_cycles``.
    """
    if hasattr(result, "signals"):
        signals, state, time_s = result.signals, result.state, result.time_s
    else:
        try:
            signals, state, time_s = result["signals"], result["state"], result["time_s"]
        except (KeyError, TypeError):
            raise EmsInputError("need a Result or a mapping with signals, state and time_s",
                                parameter="result") from None
    return ageing_kpis_from_arrays(signals, np.asarray(state, float), np.asarray(time_s, float),
                                   vehicle, params)


def _signal(signals, name, n):
    if name not in signals:
        raise EmsInputError(f"the run has no signal '{name}'", parameter="result.signals")
    values = np.asarray(signals[name], float)
    if values.shape != (n,):
        raise EmsInputError(f"signal '{name}' has shape {values.shape}, expected ({n},)",
                            parameter="result.signals")
    return values


def ageing_kpis_from_arrays(signals, state, time_s, vehicle,
                            params: AgeingParams = AgeingParams()) -> dict:
    """:func:`ageing_kpis` on the arrays of a run (step signals, n + 1 states)."""
    dt = np.diff(time_s)
    n = dt.size
    if state.shape[0] != n + 1:
        raise EmsInputError(f"state has {state.shape[0]} rows, expected {n + 1}",
                            parameter="result.state")
    out: dict = {}
    battery = getattr(vehicle, "battery", None)
    if battery is not None:
        current = _signal(signals, "battery_current_a", n)
        soc = 0.5 * (state[:-1, _STATE_SOC] + state[1:, _STATE_SOC])
        temp = 0.5 * (state[:-1, _STATE_TEMP] + state[1:, _STATE_TEMP])
        bp = params.battery
        capacity = battery.capacity_ah
        ah = np.abs(current) * dt / 3600.0
        throughput = float(ah.sum())
        sigma = severity_factor(np.abs(current) / capacity, soc, temp, bp)
        weighted = float(np.sum(sigma * ah))  # not np.dot: BLAS threads stall on a busy machine
        gamma = nominal_throughput_to_end_of_life_ah(capacity, bp)
        life = float(battery_step_life_fraction(current, soc, temp, dt, capacity, bp).sum())
        out["battery_throughput_ah"] = throughput
        out["battery_equivalent_full_cycles"] = throughput / (2.0 * capacity)
        out["battery_severity_weighted_throughput_ah"] = weighted
        out["battery_mean_severity"] = weighted / throughput if throughput > 0 else 1.0
        out["battery_nominal_throughput_to_eol_ah"] = gamma
        out["battery_life_used_fraction"] = life
        out["battery_capacity_loss_percent"] = bp.law.end_of_life_loss_percent * life
        duration = float(dt.sum())
        mean_c = throughput / duration * 3600.0 / capacity if duration > 0 else 0.0
        mean_t = float(np.sum(ah * temp) / throughput) if throughput > 0 else float(temp.mean())
        cell_ah = throughput * bp.law.reference_cell_capacity_ah / capacity
        out["battery_capacity_loss_fresh_cell_percent"] = float(
            wang_capacity_loss_percent(cell_ah, mean_c, mean_t, bp.law))
    fuel_cell = getattr(vehicle, "fuel_cell", None)
    if fuel_cell is not None:
        out.update(_fuel_cell_kpis(signals, state, dt, fuel_cell, params))
    return out


@njit(cache=True, error_model="numpy")
def _ageing_pass(current, state, apu_w, apu_on, dt, capacity_ah, severity, fc_rated_w,
                 idle_fraction, high_fraction, fc_rates, out):
    """One pass over a run: out = (throughput [A h], battery life fraction, stack decay [%])."""
    throughput = 0.0
    life = 0.0
    decay = 0.0
    events = np.empty(fc_rates.size)
    previous_w = 0.0
    previous_on = state[0, _STATE_APU_ON] > 0.5
    for k in range(dt.size):
        if capacity_ah > 0.0:
            i = current[k]
            throughput += abs(i) * dt[k] / 3600.0
            life += battery_life_fraction_packed(
                i, 0.5 * (state[k, _STATE_SOC] + state[k + 1, _STATE_SOC]),
                0.5 * (state[k, _STATE_TEMP] + state[k + 1, _STATE_TEMP]), dt[k], capacity_ah,
                severity)
        if fc_rated_w > 0.0:
            on = apu_on[k] > 0.5
            fuel_cell_events_point(apu_w[k], previous_w, on, previous_on, dt[k], fc_rated_w,
                                   idle_fraction, high_fraction, events)
            for e in range(events.size):
                decay += fc_rates[e] * events[e]
            previous_w = apu_w[k]
            previous_on = on
    out[0] = throughput
    out[1] = life
    out[2] = decay


def run_ageing_kpis(signals, state, dt_s, vehicle, params: AgeingParams = AgeingParams()) -> dict:
    """The headline ageing KPIs of a run in one compiled pass (as :func:`ageing_kpis`).

    Parameters
    ----------
    signals : mapping
        Step signals ``battery_current_a`` [A], ``apu_power_w`` [W], ``apu_on``.
    state : ndarray (n + 1, 4)
        Plant states (SOC, RC voltage, temperature [K], APU on).
    dt_s : ndarray (n,)
        Step lengths [s].
    vehicle : Vehicle

    Returns
    -------
    dict
        With a battery: ``battery_throughput_ah``, ``battery_life_used_fraction``,
        ``battery_capacity_loss_percent``; with a fuel cell:
        ``fc_voltage_loss_percent``, ``fc_life_used_fraction``. Empty for a
        vehicle with neither.
    """
    battery = getattr(vehicle, "battery", None)
    fuel_cell = getattr(vehicle, "fuel_cell", None)
    if battery is None and fuel_cell is None:
        return {}
    dt = np.asarray(dt_s, float)
    n = dt.size
    state = np.ascontiguousarray(state, dtype=float)
    zeros = np.zeros(n)
    current = _signal(signals, "battery_current_a", n) if battery is not None else zeros
    rated, idle, high = 0.0, 0.0, 1.0
    fp = params.fuel_cell
    rates = fuel_cell_rates_percent(fp)
    if fuel_cell is not None:
        apu_w, apu_on = _signal(signals, "apu_power_w", n), _signal(signals, "apu_on", n)
        rated = fuel_cell_rating(fuel_cell)[0]
        idle, high = float(fp.idle_power_fraction), float(fp.high_power_fraction)
    else:
        apu_w = apu_on = zeros
    out = np.zeros(3)
    _ageing_pass(current, state, apu_w, apu_on, dt,
                 0.0 if battery is None else float(battery.capacity_ah),
                 severity_packed(params.battery), rated, idle, high,
                 np.array([rates[c] for c in FUEL_CELL_CAUSES]), out)
    kpis: dict = {}
    if battery is not None:
        kpis["battery_throughput_ah"] = float(out[0])
        kpis["battery_life_used_fraction"] = float(out[1])
        kpis["battery_capacity_loss_percent"] = (params.battery.law.end_of_life_loss_percent
                                                 * float(out[1]))
    if fuel_cell is not None:
        kpis["fc_voltage_loss_percent"] = float(out[2])
        kpis["fc_life_used_fraction"] = float(out[2]) / fp.end_of_life_percent
    return kpis


def battery_life_rate_hull(battery, params: AgeingParams = AgeingParams(), *, n_points=48,
                           temp_k=None):
    """Affine pieces under the battery's life rate as a function of |I| (convex programs).

    r(I) = life fraction per second at current |I| (the severity law, at the
    SOC of the least SOC factor and at ``temp_k``, default the ambient); the
    pieces are its lower convex envelope over 0 .. the larger current limit,
    from ``n_points`` samples and the corners of the law (the C-rates of its
    B table), lowered by the largest amount the envelope's chords exceed r
    on a 16 times finer grid, so that max_i(a_i |I| + b_i,
    0) <= r(|I|) everywhere: an epigraph variable above them keeps a convex
    bound a lower bound. The envelope is nondecreasing (r(0) = 0 is r's
    least value).

    Returns
    -------
    slopes_per_a_s, intercepts_per_s : ndarray
        a_i [life fraction per A s], b_i [life fraction per s].
    """
    bp = params.battery
    temp = float(battery.ambient_temp_k if temp_k is None else temp_k)
    soc = float(bp.soc_points[int(np.argmin(bp.soc_factors))])
    i_max = max(float(battery.max_discharge_current_a), float(battery.max_charge_current_a))
    if not np.isfinite(i_max) or i_max <= 0:
        raise EmsInputError("the battery needs finite current limits for the ageing hull",
                            parameter="battery.max_discharge_current_a")

    def rate(i):
        return battery_step_life_fraction(i, soc, temp, 1.0, battery.capacity_ah, bp)
    # The law has corners at the C-rates of its B table (log-linear between them): sample
    # them exactly, or a chord can pass above a corner.
    corners = np.asarray(bp.law.c_rate_points, float) * battery.capacity_ah
    corners = corners[(corners > 0) & (corners < i_max)]
    x = np.union1d(np.linspace(0.0, i_max, int(n_points)), corners)
    y = rate(x)
    hull = [0]
    for j in range(1, x.size):  # lower hull, monotone chain
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (y[b] - y[a]) * (x[j] - x[a]) >= (y[j] - y[a]) * (x[b] - x[a]):
                hull.pop()
            else:
                break
        hull.append(j)
    h = np.array(hull)
    slopes = np.diff(y[h]) / np.diff(x[h])
    intercepts = y[h[:-1]] - slopes * x[h[:-1]]
    fine = np.union1d(np.linspace(0.0, i_max, 16 * int(n_points)), corners)
    envelope = np.max(slopes[:, None] * fine[None, :] + intercepts[:, None], axis=0)
    excess = float(np.max(envelope - rate(fine)))
    # and by 1e-6 of the largest rate: what a finer grid could still find between points
    return slopes, intercepts - max(excess, 0.0) - 1e-6 * float(y.max())


def _fuel_cell_kpis(signals, state, dt, fuel_cell, params: AgeingParams) -> dict:
    n = dt.size
    power = _signal(signals, "apu_power_w", n)
    on = _signal(signals, "apu_on", n) > 0.5
    previous_on = np.concatenate(([state[0, _STATE_APU_ON] > 0.5], on[:-1]))
    previous_power = np.concatenate(([0.0], power[:-1]))
    rated, cell_v = fuel_cell_rating(fuel_cell)
    if params.fuel_cell_reference_cell_voltage_v is not None:
        cell_v = params.fuel_cell_reference_cell_voltage_v
    fp = params.fuel_cell
    events = fuel_cell_step_events(power, previous_power, on, previous_on, dt, rated, fp)
    rates = fuel_cell_rates_percent(fp)
    out: dict = {}
    total = 0.0
    for cause in FUEL_CELL_CAUSES:
        percent = rates[cause] * float(events[cause].sum())
        total += percent
        out[f"fc_voltage_loss_{cause}_uv_per_cell"] = float(
            percent_to_microvolt_per_cell(percent, cell_v))
    out["fc_voltage_loss_uv_per_cell"] = float(percent_to_microvolt_per_cell(total, cell_v))
    out["fc_voltage_loss_percent"] = total
    out["fc_life_used_fraction"] = total / fp.end_of_life_percent
    out["fc_reference_cell_voltage_v"] = float(cell_v)
    out["fc_rated_power_w"] = rated
    out["fc_load_change_cycles"] = float(events["load_change"].sum())
    out["fc_starts"] = int(round(float(events["start_stop"].sum())))
    out["fc_idle_time_s"] = 3600.0 * float(events["idle"].sum())
    out["fc_high_power_time_s"] = 3600.0 * float(events["high_power"].sum())
    return out


# --------------------------------------------------------------------------- cost
@dataclass(frozen=True)
class AgeingCostParams:
    """Prices that turn life used into money and equivalent fuel.

    One currency throughout (say EUR); every default is an assumption of
    order of magnitude for 2025-2026, to be replaced by the user's figures.

    Attributes
    ----------
    battery_cost_per_kwh : float
        Replacement pack cost per nominal kWh [currency/kWh] (150).
    fuel_cell_cost_per_kw : float
        Replacement stack cost per rated net kW [currency/kW] (200).
    gasoline_price_per_kg : float
        [currency/kg] (2.4: about 1.8 per litre at 0.745 kg/L).
    hydrogen_price_per_kg : float
        [currency/kg] (10).
    """

    battery_cost_per_kwh: float = 150.0
    fuel_cell_cost_per_kw: float = 200.0
    gasoline_price_per_kg: float = 2.4
    hydrogen_price_per_kg: float = 10.0

    def __post_init__(self):
        for name in ("battery_cost_per_kwh", "fuel_cell_cost_per_kw"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value < 0:
                raise EmsInputError(f"must be finite and >= 0, got {value!r}",
                                    parameter=f"ageing_cost.{name}")
        for name in ("gasoline_price_per_kg", "hydrogen_price_per_kg"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise EmsInputError(f"must be finite and > 0, got {value!r}",
                                    parameter=f"ageing_cost.{name}")


def battery_cost_per_life(battery, prices: AgeingCostParams = AgeingCostParams()) -> float:
    """Replacement cost of one whole battery life [currency]: cost/kWh x nominal kWh."""
    return prices.battery_cost_per_kwh * battery.nominal_energy_j / 3.6e6


def fuel_cell_cost_per_life(rated_power_w, prices: AgeingCostParams = AgeingCostParams()) -> float:
    """Replacement cost of one whole stack life [currency]: cost/kW x rated kW."""
    return prices.fuel_cell_cost_per_kw * float(rated_power_w) / 1000.0


def ageing_fuel_kg_per_life(vehicle, prices: AgeingCostParams = AgeingCostParams()) -> dict:
    """Equivalent fuel of one whole life [kg]: ``battery`` and ``fuel_cell`` (0 without one).

    The factors every objective multiplies the life fractions by (the DP's
    stage cost, ECMS's instantaneous cost, the environments' reward), so that
    ``J = fuel_kg + w * sum(life fraction x kg per life)`` is the same
    objective as ``fuel_kg + w * ageing_cost_kg(kpis, vehicle)``.
    """
    price = fuel_price_per_kg(vehicle, prices)
    out = {"battery": 0.0, "fuel_cell": 0.0}
    if getattr(vehicle, "battery", None) is not None:
        out["battery"] = battery_cost_per_life(vehicle.battery, prices) / price
    if getattr(vehicle, "fuel_cell", None) is not None:
        rated, _ = fuel_cell_rating(vehicle.fuel_cell)
        out["fuel_cell"] = fuel_cell_cost_per_life(rated, prices) / price
    return out


def check_ageing_weight(weight) -> float:
    """``weight`` as a float, refused unless finite and >= 0 (0: fuel only)."""
    try:
        w = float(weight)
    except (TypeError, ValueError):
        w = float("nan")
    if not np.isfinite(w) or w < 0:
        raise EmsInputError(f"ageing_weight must be a finite number >= 0, got {weight!r}",
                            parameter="ageing_weight")
    return w


def ageing_cost(kpis, vehicle, prices: AgeingCostParams = AgeingCostParams()) -> dict:
    """Replacement cost of the life a run used [currency].

    cost = life_battery x cost/kWh x E_nominal + life_fc x cost/kW x P_rated.

    Returns
    -------
    dict
        ``battery_ageing_cost``, ``fc_ageing_cost``, ``ageing_cost`` [currency].
    """
    out = {"battery_ageing_cost": 0.0, "fc_ageing_cost": 0.0}
    if vehicle.battery is not None and "battery_life_used_fraction" in kpis:
        out["battery_ageing_cost"] = (kpis["battery_life_used_fraction"]
                                      * battery_cost_per_life(vehicle.battery, prices))
    if vehicle.fuel_cell is not None and "fc_life_used_fraction" in kpis:
        out["fc_ageing_cost"] = (kpis["fc_life_used_fraction"]
                                 * fuel_cell_cost_per_life(kpis["fc_rated_power_w"], prices))
    out["ageing_cost"] = out["battery_ageing_cost"] + out["fc_ageing_cost"]
    return out


def fuel_price_per_kg(vehicle, prices: AgeingCostParams = AgeingCostParams()) -> float:
    """Price of the vehicle's fuel [currency/kg] (gasoline or hydrogen)."""
    if vehicle.fuel == "hydrogen":
        return prices.hydrogen_price_per_kg
    if vehicle.fuel == "gasoline":
        return prices.gasoline_price_per_kg
    raise EmsInputError(f"vehicle '{vehicle.name}' burns no fuel; express ageing as a cost "
                        "(ageing_cost) instead", parameter="vehicle")


def ageing_cost_kg(kpis, vehicle, prices: AgeingCostParams = AgeingCostParams()) -> float:
    """Ageing cost as equivalent fuel mass [kg]: cost / fuel price.

    The weight that adds ageing to a fuel objective: J = fuel_kg +
    ageing_cost_kg, i.e. a fuel kilogram and its price's worth of battery or
    stack life count the same.
    """
    return ageing_cost(kpis, vehicle, prices)["ageing_cost"] / fuel_price_per_kg(vehicle, prices)
