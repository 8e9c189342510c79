"""A plain NumPy DP for the SOC-only problem, sharing no code with ems.dp.

Stage costs are recomputed from the physical tables: the bus demand of the
drivetrain, the genset's optimal operating line (fuel power against
electrical power) and the battery's OCV and resistance tables and limits.
The recursion is the textbook one: the cost-to-go interpolated linearly on
the SOC grid (extrapolated from the edge cells, as far as the battery's
window), a cell that touches an infeasible node infeasible as a whole (no
boundary lines), every (state, control) pair evaluated.
"""

from __future__ import annotations

import numpy as np


def stage_tables(plant, control_w):
    """Per step and control: battery terminal power [W] and fuel [kg/s]; APU feasibility."""
    v = plant.vehicle
    line = plant.operating_line
    assert v.kind == "series" and line is not None, "reference written for series hybrids"
    lhv = v.genset.engine.fuel_lhv_j_per_kg
    p = np.asarray(control_w, float)
    fuel_rate = np.where(p > 0, np.interp(p, line.power_w, line.fuel_power_w) / lhv, 0.0)
    ok = p <= line.power_w[-1] * (1 + 1e-9)
    p_batt = plant.demand.bus_power_w[:, None] - p[None, :]
    return p_batt, fuel_rate, ok


def next_soc(battery, x, p_batt, dt):
    """Next SOC of states x (column) at battery powers p_batt; NaN where infeasible."""
    return next_soc_and_current(battery, x, p_batt, dt)[0]


def next_soc_and_current(battery, x, p_batt, dt):
    """:func:`next_soc` and the battery current [A] of each pair (NaN where infeasible)."""
    e = np.interp(x, battery.soc_grid, battery.ocv_v)[:, None]
    r = np.where(p_batt >= 0, np.interp(x, battery.soc_grid, battery.r_discharge_ohm)[:, None],
                 np.interp(x, battery.soc_grid, battery.r_charge_ohm)[:, None])
    disc = e * e - 4 * r * p_batt
    with np.errstate(invalid="ignore"):
        current = (e - np.sqrt(disc)) / (2 * r)
    voltage = e - r * current
    xn = x[:, None] - current * dt / (battery.capacity_ah * 3600.0)
    ok = ((disc >= 0) & (current <= battery.max_discharge_current_a)
          & (-current <= battery.max_charge_current_a)
          & (voltage >= battery.min_voltage_v) & (voltage <= battery.max_voltage_v)
          & (xn >= battery.soc_min - 1e-12) & (xn <= battery.soc_max + 1e-12))
    return np.where(ok, xn, np.nan), np.where(ok, current, np.nan)


def interpolate(v, x0, dx, xq):
    """Linear interpolation of grid values v at xq (edge cells extrapolated); inf if a node is."""
    n = v.size
    f = (np.nan_to_num(xq, nan=x0) - x0) / dx
    c = np.clip(np.floor(f).astype(np.int64), 0, n - 2)
    vl, vr = v[c], v[c + 1]
    w = f - c
    with np.errstate(invalid="ignore"):
        out = vl + w * (vr - vl)
    return np.where(np.isnan(xq) | np.isinf(vl) | np.isinf(vr), np.inf, out)


def solve_reference(plant, soc_grid, control_w, *, window, terminal_cost=None, band=None,
                    ageing_kg=None):
    """Cost-to-go V_k on ``soc_grid`` for every k (N+1 rows) [kg].

    ``band``: SOC limits of the states (default the battery's window); between
    the grid's end nodes and the band the edge cells are extrapolated.
    ``ageing_kg(current_a, soc_mean, dt_s)``: an ageing cost [kg] added to each
    pair's stage cost (NaN currents are infeasible pairs).
    """
    b = plant.vehicle.battery
    x = np.asarray(soc_grid, float)
    dx = x[1] - x[0]
    assert np.allclose(np.diff(x), dx), "uniform grid"
    p_batt, fuel_rate, apu_ok = stage_tables(plant, control_w)
    dt = plant.demand.dt_s
    n = dt.size
    v = np.full((n + 1, x.size), np.inf)
    inside = (x >= window[0] - 1e-12) & (x <= window[1] + 1e-12)
    v[n] = np.where(inside, 0.0 if terminal_cost is None else terminal_cost(x), np.inf)
    for k in range(n - 1, -1, -1):
        xn, current = next_soc_and_current(b, x, p_batt[k][None, :], dt[k])
        if band is not None:
            xn = np.where((xn >= band[0] - 1e-12) & (xn <= band[1] + 1e-12), xn, np.nan)
        stage = fuel_rate[None, :] * dt[k]
        if ageing_kg is not None:
            soc_mean = np.where(np.isnan(xn), x[:, None], 0.5 * (x[:, None] + xn))
            stage = stage + ageing_kg(np.nan_to_num(current), soc_mean, dt[k])
        cost = stage + interpolate(v[k + 1], x[0], dx, xn)
        cost = np.where(apu_ok[None, :], cost, np.inf)
        v[k] = cost.min(axis=1)
    return v
