"""The convex bound: fits against the plant's tables, the program, the DP cross-check, sizing."""

import numpy as np
import pytest

from ems import cycles
from ems.components.battery import terminal_current
from ems.convex import (ConvexProgram, DirectProgram, convexify, fit_battery, fit_fuel,
                        solve_convex)
from ems.convex.fits import lower_convex_hull
from ems.convex.resimulate import convexified_dp, dp_with_fuel_fit, resimulate
from ems.convex.sizing import BatterySizing
from ems.dp import solve
from ems.dp.gap import fuel_kg
from ems.errors import EmsInputError
from ems.powertrains import build_plant
from ems.presets import load_vehicle

PHEV = load_vehicle("series_phev")
MICROCAB = load_vehicle("microcab_h2ev")


@pytest.fixture(scope="module")
def nedc():
    plant = build_plant(PHEV, cycles.load("NEDC"))
    model = convexify(plant)
    return plant, model, ConvexProgram(model).solve()


# ---------------------------------------------------------------- fits
@pytest.mark.parametrize("vehicle, cycle", [(PHEV, "ECE15"), (MICROCAB, "ECE15")])
def test_fuel_hull_is_convex_and_below_the_plant_table_touching_it(vehicle, cycle):
    """The hull through the origin never exceeds the plant's fuel (0 when off, the table
    interpolated when on) on a dense grid, is convex and close: the genset's hull touches
    the table at its vertices; the fuel cell's (16 of its about 170 pieces) stays within
    0.5 % of the table's largest fuel power."""
    plant = build_plant(vehicle, cycles.load(cycle))
    fit = fit_fuel(plant)
    p = np.linspace(0.0, fit.max_power_w, 5001)
    table = fit.plant_fuel_power_w(p)
    assert np.all(fit(p) <= table + 1e-9)
    if vehicle.kind == "series":
        on = fit.power_w > 0
        assert np.allclose(fit.fuel_power_w[on], fit.plant_fuel_power_w(fit.power_w[on]))
    else:
        assert fit.slopes.size == 16
        full = fit_fuel(plant, max_pieces=10_000)
        assert np.max(full(p) - fit(p)) < 5e-3 * table.max()
    assert fit(0.0) == 0.0
    assert np.all(np.diff(fit.slopes) > 0)
    # The quadratic of the QP MPC stays below the hull (hence below the plant).
    assert np.all(fit.quadratic_fuel_w(p) <= fit(p) + 1e-6 * fit.fuel_power_w.max())
    assert fit.quadratic[2] >= 0


def test_always_on_hull_starts_at_the_smallest_on_power_with_its_idle_fuel():
    plant = build_plant(PHEV, cycles.load("ECE15"))
    fit = fit_fuel(plant, "always_on")
    line = plant.operating_line
    assert fit.min_power_w == pytest.approx(line.power_w[0])
    assert fit.fuel_power_w[0] == pytest.approx(line.fuel_power_w[0])
    p = np.linspace(fit.min_power_w, fit.max_power_w, 2001)
    assert np.all(fit(p) <= fit.plant_fuel_power_w(p) + 1e-9)


def test_lower_convex_hull_of_a_parabola_keeps_every_point_and_drops_a_bump():
    x = np.linspace(-1, 1, 11)
    assert lower_convex_hull(x, x ** 2).tolist() == list(range(11))
    y = x ** 2
    y[5] += 0.5
    assert 5 not in lower_convex_hull(x, y)


@pytest.mark.parametrize("vehicle", [PHEV, MICROCAB])
def test_battery_loss_bound_never_exceeds_the_plant_loss(vehicle):
    """mode='bound': the fitted loss at the same chemical power is <= R(SOC) I^2 of the
    plant's own resistance tables, over the SOC window and the current range."""
    b = vehicle.battery
    fit = fit_battery(b, "bound")
    _, grid, ocv, r_dis, r_chg = b.packed()
    for soc in np.linspace(b.soc_min, b.soc_max, 25):
        e = np.interp(soc, grid, ocv)
        for current in np.linspace(-b.max_charge_current_a, b.max_discharge_current_a, 41):
            r = np.interp(soc, grid, r_dis if current >= 0 else r_chg)
            assert fit.loss_w(e * current) <= r * current ** 2 * (1 + 1e-12) + 1e-12
    # The stored energy is Q times the integral of the OCV.
    fine = np.linspace(0, 0.7, 7001)
    expected = b.capacity_c * np.trapezoid(np.interp(fine, grid, ocv), fine)
    assert fit.energy_j(0.7) == pytest.approx(expected, rel=1e-6)


def test_fitted_battery_terminal_power_matches_the_plant_equation_at_constant_ocv():
    """With the fitted OCV and resistance, P_b = P_ch - R P_ch^2 / U^2 is exactly the
    battery's own terminal-current equation (the DP cross-check relies on it)."""
    fit = fit_battery(PHEV.battery, "bound")
    for p_b in (-30e3, -5e3, 0.0, 8e3, 40e3):
        r = fit.r_discharge_ohm if p_b >= 0 else fit.r_charge_ohm
        i = terminal_current(fit.ocv_v, r, p_b)
        assert fit.chemical_power_w(p_b) == pytest.approx(fit.ocv_v * i, rel=1e-9, abs=1e-6)
        assert fit.terminal_power_w(fit.ocv_v * i) == pytest.approx(p_b, rel=1e-9, abs=1e-6)


# ---------------------------------------------------------------- program
def test_convex_program_is_optimal_with_a_certificate_and_charge_sustaining(nedc):
    plant, model, sol = nedc
    assert sol.optimal
    cert = sol.certificate
    assert cert["duality_gap"] < 1e-6
    assert cert["primal_residual"] < 1e-6 and cert["dual_residual"] < 1e-6
    assert sol.energy_j[-1] == pytest.approx(sol.energy_j[0], rel=1e-9)
    # Energy balance of the solution and the bus balance.
    assert np.allclose(np.diff(sol.energy_j), -sol.battery_chemical_power_w * plant.demand.dt_s,
                       atol=1e-3 * 3600)
    assert np.allclose(sol.battery_power_w + model.fuel.bus_efficiency * sol.apu_power_w,
                       plant.demand.bus_power_w, atol=1e-6)
    # The loss cone is tight at the optimum (energy is never worth dissipating here).
    loss = model.battery.loss_w(sol.battery_chemical_power_w)
    slack = sol.battery_chemical_power_w - sol.battery_power_w - loss
    assert np.max(np.abs(slack)) < 1.0
    # No SOC limit is active on NEDC: the co-state is one constant, between the
    # best fuel-to-electricity ratio and the steepest hull piece.
    assert np.ptp(sol.costate) < 1e-6 * sol.costate.mean()
    assert model.fuel.slopes[0] * 0.9 < sol.costate[0] < model.fuel.slopes[-1]


def test_resolve_with_new_parameters_does_not_recompile_and_equals_a_fresh_program(nedc):
    plant, model, _ = nedc
    program = ConvexProgram(model)
    program.solve()
    again = program.solve(initial_soc=0.5, final_soc=0.48)
    assert again.build_time_s == 0.0
    fresh = ConvexProgram(model).solve(initial_soc=0.5, final_soc=0.48)
    assert again.fuel_kg == pytest.approx(fresh.fuel_kg, rel=1e-7)
    assert again.soc[-1] == pytest.approx(0.48, abs=1e-9)


def test_direct_clarabel_assembly_equals_the_cvxpy_program(nedc):
    """The same program written straight into Clarabel's form: the same optimum,
    trajectory and co-state, fixed and free final energy."""
    plant, model, sol = nedc
    direct = DirectProgram(model).solve()
    assert direct.fuel_kg == pytest.approx(sol.fuel_kg, rel=1e-7)
    assert np.allclose(direct.apu_power_w, sol.apu_power_w, atol=1.0)
    assert np.allclose(direct.costate, sol.costate, rtol=1e-6)
    assert direct.certificate["duality_gap"] < 1e-6
    free = DirectProgram(model, final="free").solve(initial_soc=0.6)
    assert free.fuel_kg == pytest.approx(
        ConvexProgram(model, final="free").solve(initial_soc=0.6).fuel_kg, rel=1e-6, abs=1e-9)


def test_free_final_energy_costs_less_and_ends_lower(nedc):
    _, model, fixed = nedc
    free = ConvexProgram(model, final="free").solve()
    assert free.fuel_kg <= fixed.fuel_kg + 1e-9
    assert free.soc[-1] < fixed.soc[-1]


def test_qp_form_with_osqp_is_a_looser_bound_and_agrees_with_clarabel():
    """Quadratic fuel and tangent cuts are below the hull and the cone: a lower optimum.
    OSQP and Clarabel on the same QP agree to OSQP's tolerance (1e-4, so 1e-3 on the
    cost). ECE-15: OSQP needs about 10 000 iterations here, and far more on NEDC."""
    model = convexify(build_plant(PHEV, cycles.load("ECE15")))
    cone = ConvexProgram(model).solve()
    program = ConvexProgram(model, fuel_model="quadratic", battery_model="cuts")
    by_osqp = program.solve(solver="OSQP")
    by_clarabel = program.solve(solver="CLARABEL")
    assert by_clarabel.fuel_kg <= cone.fuel_kg
    assert by_osqp.fuel_kg == pytest.approx(by_clarabel.fuel_kg, rel=2e-3)


def test_convex_optimum_agrees_with_the_dp_on_the_convexified_plant_within_grid_error(nedc):
    """The DP on the same convexified plant: the difference to the convex optimum is no
    larger than the DP's own change from a coarse to a fine grid (its grid error)."""
    _, model, sol = nedc
    coarse = convexified_dp(model, nx=1001, nu=101)["bound_kg"]
    fine = convexified_dp(model, nx=2001, nu=201)["bound_kg"]
    grid_error = abs(coarse - fine)
    assert grid_error < 0.01 * sol.fuel_kg
    assert abs(fine - sol.fuel_kg) <= grid_error
    assert coarse >= sol.fuel_kg * (1 - 1e-3)


def test_convex_optimum_is_a_lower_bound_of_the_real_dp(nedc):
    """Each relaxation lowers the optimum: real DP >= DP with the hull fuel >= convex
    (the last within the DP's grid error, 0.5 %)."""
    plant, model, sol = nedc
    real = solve(PHEV, plant.cycle, plant=plant)
    hull_only = dp_with_fuel_fit(model)["bound_kg"]
    assert real.bound_kg > hull_only
    assert hull_only >= sol.fuel_kg * (1 - 5e-3)
    assert sol.fuel_kg < real.bound_kg


def test_resimulation_on_the_real_plant_is_feasible_and_not_below_the_dp(nedc):
    """The co-state re-simulation is a real trajectory: feasible, near charge sustaining,
    and its fuel is not below the DP bound re-solved at its own final SOC (1 %: the DP's
    grid error on NEDC at 1001 x 101, docs/validation.md "DP bound")."""
    plant, _, sol = nedc
    result = resimulate(sol)
    assert result.feasible
    assert abs(result.kpis["final_soc"] - sol.soc[0]) < 0.01
    dp = solve(PHEV, plant.cycle, plant=plant, final_soc=result.kpis["final_soc"],
               final_tolerance=1e-4)
    assert fuel_kg(result) >= fuel_kg(dp.result) * (1 - 1e-2)
    direct = resimulate(sol, "direct")
    assert direct.feasible
    # Open loop at the planned low powers pays the genset's poor part-load efficiency.
    assert fuel_kg(direct) > fuel_kg(result)


def test_fuel_cell_program_solves_and_its_resimulation_is_feasible():
    plant = build_plant(MICROCAB, cycles.load("2xUDC"))
    sol = solve_convex(MICROCAB, None, plant=plant, initial_soc=0.6)
    assert sol.optimal and sol.fuel_kg > 0
    result = resimulate(sol)
    assert result.feasible


# ---------------------------------------------------------------- sizing
def test_sizing_fuel_is_non_increasing_in_capacity_and_cost_shrinks_the_battery():
    plant = build_plant(PHEV, cycles.load("UDDS"))
    sizing = BatterySizing(convexify(plant), initial_soc=0.9, final="free",
                           scale_range=(0.1, 2.0))
    fuel = [sizing.fuel_at(s).fuel_kg for s in (0.1, 0.2, 0.4, 0.8)]
    assert all(a >= b - 1e-7 for a, b in zip(fuel, fuel[1:]))
    assert fuel[0] > fuel[-1] + 1e-3
    cheap, dear = sizing.optimise(0.0), sizing.optimise(1.0)
    assert dear.scale < cheap.scale
    assert dear.scale == pytest.approx(0.1, abs=1e-4)


# ---------------------------------------------------------------- errors
def test_bad_inputs_are_user_errors(nedc):
    plant, model, _ = nedc
    with pytest.raises(EmsInputError, match="relaxation"):
        fit_fuel(plant, "nope")
    with pytest.raises(EmsInputError, match="battery mode"):
        fit_battery(PHEV.battery, "nope")
    with pytest.raises(EmsInputError, match="APU"):
        solve_convex("bev", "ECE15")
    with pytest.raises(EmsInputError, match="final_soc"):
        ConvexProgram(model).solve(final_soc=1.5)
    with pytest.raises(EmsInputError, match="OSQP"):
        ConvexProgram(model).solve(solver="OSQP")
    with pytest.raises(EmsInputError, match="bus_power_w"):
        ConvexProgram(model).solve(bus_power_w=np.zeros(3))
