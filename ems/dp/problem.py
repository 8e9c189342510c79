"""The DP problem: grids and the split of the plant into (step, control) and (state) parts.

Everything that depends only on the step and the control — the battery
power the bus leaves to the battery, the fuel of the APU at that power — is
evaluated N x Nu times, by calling the plant's own step function once per
(step, control) at a reference state (these quantities do not depend on
the state). What depends on the state — open-circuit voltage and
resistances at each SOC grid point — is evaluated Nx times with the
battery's own interpolation. The kernels then combine them with the
battery's ``terminal_current`` (the equation ``battery_step`` uses), so
the physics is written once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.ageing import AgeingCostParams, AgeingParams
from ems.components.interpolation import interp1_clamped
from ems.dp.ageing import DPAgeing, fuel_cell_stage_cost_kg
from ems.errors import EmsInputError
from ems.layout import ApuMode, apu_control, dp_bounds
from ems.powertrains.plant import (N_SIGNALS, N_STATE, S_FUEL, S_PAPU_BUS, Plant, plant_step)


@dataclass(frozen=True, eq=False)
class DPProblem:
    """Grids and precomputed arrays of one DP problem.

    Attributes
    ----------
    plant : Plant
    soc_grid : ndarray (Nx,)
        Uniform SOC grid [-].
    control_w : ndarray (Nu,)
        APU electrical power levels [W], increasing; 0 is "off". Uniform,
        except that the APU's best-efficiency power replaces its nearest
        level.
    battery_power_w : ndarray (N, Nu)
        Battery terminal power at each step and control [W].
    fuel_kg : ndarray (N, Nu)
        Fuel (or hydrogen) used in the step [kg].
    ocv_v, r_discharge_ohm, r_charge_ohm : ndarray (Nx,)
        Battery OCV and resistances at the grid points.
    bounds : ndarray (8,)
        capacity [C], soc_min, soc_max, max discharge / charge current [A],
        min / max terminal voltage [V], 0 (slots ``BOUND_*`` of :mod:`ems.layout`).
    dt_s : ndarray (N,)
        Step lengths [s].
    apu_infeasible : ndarray of bool (N, Nu)
        Controls the APU cannot deliver.
    ageing : DPAgeing, optional
        Ageing terms of the objective (:mod:`ems.dp.ageing`); None: fuel only.
    stage_cost_kg : ndarray (N, Nu), optional
        ``fuel_kg`` plus the (step, control) part of the ageing cost; None: ``fuel_kg``.
    off_controls : int
        Controls 0 .. off_controls - 1 leave the APU (engine) off: with an on/off
        state they lead to the off layer, the others to the on layer (the hybrid
        DPs' engine off with and without regeneration: 2).
    """

    plant: Plant
    soc_grid: np.ndarray
    control_w: np.ndarray
    battery_power_w: np.ndarray
    fuel_kg: np.ndarray
    ocv_v: np.ndarray
    r_discharge_ohm: np.ndarray
    r_charge_ohm: np.ndarray
    bounds: np.ndarray
    dt_s: np.ndarray
    apu_infeasible: np.ndarray
    ageing: DPAgeing | None = None
    stage_cost_kg: np.ndarray | None = None
    off_controls: int = 1

    @property
    def cost_kg(self) -> np.ndarray:
        """Stage cost of each (step, control) [kg]: the fuel, plus with an ageing objective
        what of the ageing depends on the step and control alone (fuel-cell idle and
        high-power time); the battery's state-dependent ageing is the kernels'."""
        return self.fuel_kg if self.stage_cost_kg is None else self.stage_cost_kg

    @property
    def ageing_active(self) -> bool:
        """Whether the objective prices ageing (weight > 0)."""
        return self.ageing is not None and self.ageing.active

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, Nx, Nu)."""
        return self.dt_s.size, self.soc_grid.size, self.control_w.size


def build_problem(plant: Plant, *, nx: int = 1001, nu: int = 101, soc_min=None,
                  soc_max=None, align_to=None, ageing: DPAgeing | None = None,
                  ageing_params: AgeingParams = AgeingParams(),
                  ageing_prices: AgeingCostParams = AgeingCostParams()) -> DPProblem:
    """Grids and the (step, control) / (state) split for ``plant``.

    Parameters
    ----------
    plant : Plant
        A series or fuel-cell hybrid with an internal-resistance battery.
    nx, nu : int
        SOC grid points and APU power levels (0 .. the APU's maximum).
    soc_min, soc_max : float, optional
        SOC band of the grid; default the battery's window. A narrower band
        is a state constraint of the problem (the kernels' SOC limits become
        the grid's ends), so the grid never extrapolates; ``solve`` chooses
        the band around the optimal trajectory and checks that it is not
        active.
    align_to : float, optional
        A SOC (the initial one) that must be a grid point: the uniform grid
        is shifted down by less than one spacing so that it is, and its top
        point then lies up to one spacing below ``soc_max``.
    ageing : DPAgeing, optional
        Ageing terms of the objective (:func:`ems.dp.ageing.dp_ageing`); the
        fuel-cell part that depends on (step, control) alone is tabulated here
        with ``ageing_params`` and ``ageing_prices``.
    """
    v = plant.vehicle
    if not v.has_apu:
        raise EmsInputError(f"the DP bound needs an APU to decide on; {v.name} is {v.kind}",
                            parameter="vehicle")
    if v.battery.level != "rint":
        raise EmsInputError(
            f"the SOC-only DP needs an internal-resistance battery (level 'rint'); "
            f"{v.name} has '{v.battery.level}', whose RC voltage is a second state: use "
            "ems.dp.solve_general (states SOC x RC voltage)", parameter="battery.level")
    if v.kind == "fuel_cell" and v.dcdc.may_tie_stack:
        raise EmsInputError("the SOC-only DP assumes the APU power does not depend on the "
                            "battery state; a step-up bypass or a stack tied to the battery "
                            "makes it so: use "
                            "ems.dp.solve_general", parameter="dcdc.step_up_bypass")
    if nx < 3 or nu < 2:
        raise EmsInputError(f"need nx >= 3 and nu >= 2, got {nx}, {nu}", parameter="nx")
    if plant.demand.infeasible.any():
        raise EmsInputError("the drivetrain cannot follow the cycle, no DP is possible: "
                            + plant.demand.first_infeasible(), parameter="cycle")
    b = v.battery
    lo = b.soc_min if soc_min is None else max(float(soc_min), b.soc_min)
    hi = b.soc_max if soc_max is None else min(float(soc_max), b.soc_max)
    if not hi > lo:
        raise EmsInputError(f"empty SOC band [{lo}, {hi}] for the DP grid", parameter="soc_band")
    soc_grid = np.linspace(lo, hi, nx)
    if align_to is not None and lo <= align_to <= hi:
        dx = soc_grid[1] - soc_grid[0]
        start = align_to - np.floor((align_to - lo) / dx + 1e-9) * dx
        soc_grid = start + dx * np.arange(nx)
        soc_grid = soc_grid[soc_grid <= hi + 1e-12]
        if soc_grid.size < 3:
            raise EmsInputError("the SOC window holds fewer than 3 grid points", parameter="nx")
    x_ref = plant.initial_state(0.5 * (lo + hi))
    control = np.linspace(0.0, plant.apu_max_power_w, nu)
    # The APU's best-efficiency power replaces the nearest level: a
    # charge-sustaining optimum runs there much of the time, and a level half
    # a spacing away costs more fuel than the whole SOC-grid error.
    fine = np.linspace(0.0, plant.apu_max_power_w, 20 * nu + 1)[1:]
    fine_bus, fine_fuel, fine_bad = _apu_levels(plant, x_ref, fine)
    with np.errstate(divide="ignore", invalid="ignore"):
        efficiency = np.where(fine_bad | (fine_fuel <= 0.0), 0.0, fine_bus / fine_fuel)
    if efficiency.max() > 0.0 and nu > 2:
        best = fine[int(np.argmax(efficiency))]
        j = int(np.clip(np.rint(best / control[1]), 1, nu - 1))
        control[j] = best
    bus_in, fuel_rate, infeasible_u = _apu_levels(plant, x_ref, control)
    if np.any(np.diff(bus_in) < 0.0):
        # The kernels rely on it: every battery limit is then monotone in the
        # control, and the feasible controls of a state are one range.
        j = int(np.argmax(np.diff(bus_in) < 0.0))
        raise EmsInputError(
            f"the APU's bus power must not fall as its command rises: {bus_in[j]:.1f} W at "
            f"{control[j]:.1f} W, {bus_in[j + 1]:.1f} W at {control[j + 1]:.1f} W (check the "
            "APU's tables)", parameter="apu")
    d = plant.demand
    n = d.n_steps
    battery_power = d.bus_power_w[:, None] - bus_in[None, :]
    fuel = d.dt_s[:, None] * fuel_rate[None, :]
    s, grid, ocv, r_dis, r_chg = b.packed()
    band_lo = b.soc_min if soc_min is None else float(soc_grid[0])
    band_hi = b.soc_max if soc_max is None else float(soc_grid[-1])
    bounds = dp_bounds(b.capacity_c, band_lo, band_hi, b.max_discharge_current_a,
                       b.max_charge_current_a, b.min_voltage_v, b.max_voltage_v)
    at_grid = (lambda table: np.array([interp1_clamped(x, grid, table) for x in soc_grid]))
    fuel = np.ascontiguousarray(fuel)
    stage_cost = None
    if ageing is not None and ageing.active:
        fc = fuel_cell_stage_cost_kg(v, control, d.dt_s, ageing, ageing_params, ageing_prices)
        stage_cost = None if fc is None else np.ascontiguousarray(fuel + fc)
    return DPProblem(plant, soc_grid, control, np.ascontiguousarray(battery_power),
                     fuel, at_grid(ocv), at_grid(r_dis), at_grid(r_chg),
                     bounds, d.dt_s.copy(), np.broadcast_to(infeasible_u, (n, nu)).copy(),
                     ageing, stage_cost)


def _apu_levels(plant: Plant, x_ref, control):
    """Bus power [W], fuel rate [kg/s] and infeasibility of each APU level, from the plant step."""
    bus_in = np.empty(control.size)
    fuel_rate = np.empty(control.size)
    infeasible = np.zeros(control.size, dtype=bool)
    sig = np.zeros(N_SIGNALS)
    xn = np.zeros(N_STATE)
    for j, p in enumerate(control):
        u = apu_control(ApuMode.AT_POWER if p > 0 else ApuMode.OFF, p)
        code = plant_step(x_ref, u, 0.0, 1.0, *plant.arrays, sig, xn)
        bus_in[j] = sig[S_PAPU_BUS]
        fuel_rate[j] = sig[S_FUEL]
        infeasible[j] = code >= 10
    return bus_in, fuel_rate, infeasible


__all__ = ["DPProblem", "build_problem"]
