"""Ageing in the SOC-only DP objective (ems.dp.ageing): weight 0 is the fuel DP bit for bit,
the ageing DP equals an independent NumPy reference, and its run prices what it optimised.

The reference (``dp_reference.py``) shares no code with ems.dp, and its ageing
cost is the NumPy form of the severity model (``severity_factor`` x |I| dt /
Gamma, :mod:`ems.components.ageing`), not the compiled point kernel the DP
calls: the identity of the two forms is the time-hardening identity of
docs/ageing.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from dp_reference import solve_reference
from ems import cycles
from ems.ageing import (AgeingParams, ageing_cost_kg, ageing_fuel_kg_per_life, ageing_kpis)
from ems.components.ageing import (SeverityParams, nominal_throughput_to_end_of_life_ah,
                                   severity_factor)
from ems.dp import backward, build_problem, solve
from ems.dp.ageing import dp_ageing
from ems.errors import EmsInputError
from ems.powertrains import build_plant
from ems.presets import load_vehicle

PHEV = load_vehicle("series_phev")
#: A weight at which ageing moves the optimum on ECE-15 (at w = 1 the battery's life costs
#: about 4 % of the fuel, docs/ageing.md): large, so the comparison tests the ageing term.
HEAVY = 300.0


def _reference_ageing(vehicle, weight, params=SeverityParams()):
    b = vehicle.battery
    gamma = nominal_throughput_to_end_of_life_ah(b.capacity_ah, params)
    kg_per_life = weight * ageing_fuel_kg_per_life(vehicle)["battery"]

    def ageing_kg(current_a, soc, dt_s):
        sigma = severity_factor(np.abs(current_a) / b.capacity_ah, soc, b.ambient_temp_k, params)
        return kg_per_life * sigma * np.abs(current_a) * dt_s / 3600.0 / gamma
    return ageing_kg


@pytest.mark.parametrize("soc_params", [SeverityParams(),
                                        SeverityParams(soc_points=(0.2, 0.8),
                                                       soc_factors=(0.7, 1.6))])
def test_ageing_cost_to_go_equals_the_reference(soc_params):
    """Free final SOC on ECE-15, 181 x 21 grid: as the fuel DP's reference test
    (test_properties_dp.py), equal to 1e-10 relative at every stage away from the window's
    edges, and never above the reference; with a neutral and a non-neutral SOC factor."""
    plant = build_plant(PHEV, cycles.load("ECE15"))
    params = AgeingParams(battery=soc_params)
    problem = build_problem(plant, nx=181, nu=21, align_to=0.45,
                            ageing=dp_ageing(PHEV, HEAVY, params), ageing_params=params)
    fuel_only = build_problem(plant, nx=181, nu=21, align_to=0.45)
    grid = problem.soc_grid

    def cost(x):
        return 6.0 * (0.45 - x)

    window = (PHEV.battery.soc_min, PHEV.battery.soc_max)
    _, policy, _, v_kernel = backward(problem, window, terminal_cost=cost, keep_cost_to_go=True)
    _, policy_fuel, _, v_fuel = backward(fuel_only, window, terminal_cost=cost,
                                         keep_cost_to_go=True)
    v_ref = solve_reference(plant, grid, problem.control_w, window=window, terminal_cost=cost,
                            ageing_kg=_reference_ageing(PHEV, HEAVY, soc_params))
    middle = (grid >= 0.15) & (grid <= 0.55)
    assert np.all(np.isfinite(v_ref[:, middle]))
    np.testing.assert_allclose(v_kernel[:, middle], v_ref[:, middle], rtol=1e-10, atol=1e-12)
    finite = np.isfinite(v_ref)
    assert np.all(v_kernel[finite] <= v_ref[finite] + 1e-10 * np.abs(v_ref[finite]) + 1e-12)
    # The ageing term is there: it raises the cost-to-go and changes decisions.
    assert np.all(v_kernel[0, middle] > v_fuel[0, middle] * (1 + 1e-3))
    assert np.any(policy != policy_fuel)


def test_weight_zero_is_the_fuel_dp_bit_for_bit():
    """ageing_weight=0 gives the identical bound, policy and run (default grid, charge
    sustaining, and with the APU state as a state)."""
    cycle = cycles.load("ECE15")
    for extra in ({}, {"start_cost_kg": 2e-3}):
        fuel = solve(PHEV, cycle, **extra)
        zero = solve(PHEV, cycle, ageing_weight=0.0, **extra)
        assert zero.bound_kg == fuel.bound_kg
        assert np.array_equal(zero.policy, fuel.policy)
        assert np.array_equal(zero.result.soc, fuel.result.soc)
        assert zero.ageing_weight == 0.0


def test_ageing_dp_run_prices_what_it_optimised():
    """Charge sustaining on ECE-15: the re-simulated run's fuel + w x ageing_cost_kg equals
    the bound within the DP's grid error (0.3 %, as the fuel DP's bound against its run),
    and the ageing DP ages the battery less and burns more fuel than the fuel DP."""
    cycle = cycles.load("ECE15")
    fuel = solve(PHEV, cycle)
    aged = solve(PHEV, cycle, ageing_weight=HEAVY)
    k = ageing_kpis(aged.result, PHEV)
    objective = aged.result.kpis["fuel_kg"] + HEAVY * ageing_cost_kg(k, PHEV)
    assert aged.bound_kg == pytest.approx(objective, rel=3e-3)
    assert aged.result.feasible
    loss_fuel = ageing_kpis(fuel.result, PHEV)["battery_capacity_loss_percent"]
    assert k["battery_capacity_loss_percent"] < loss_fuel
    assert aged.result.kpis["fuel_kg"] > fuel.result.kpis["fuel_kg"]


def test_ageing_objective_refuses_bad_weights_and_the_numpy_path():
    cycle = cycles.load("ECE15")
    for w in (-1.0, float("nan"), "x"):
        with pytest.raises(EmsInputError) as err:
            solve(PHEV, cycle, ageing_weight=w, nx=101)
        assert err.value.parameter == "ageing_weight"
    with pytest.raises(EmsInputError) as err:
        solve(PHEV, cycle, ageing_weight=1.0, nx=101, implementation="numpy")
    assert err.value.parameter == "implementation"


def test_fuel_cell_idle_and_high_power_time_in_the_stage_table():
    """A fuel-cell vehicle (microcab_h2ev with an internal-resistance battery): at w > 0 the
    (step, control) table adds w x the stack's idle and high-power decay, priced with the
    NumPy event counts of ems.components.ageing (a stack running at the control's power
    through the step, no start, no load change); starts become a start cost."""
    from dataclasses import replace

    from ems.ageing import AgeingParams, fuel_cell_rating
    from ems.components.ageing import fuel_cell_step_degradation_percent
    v = load_vehicle("microcab_h2ev")
    v = replace(v, battery=replace(v.battery, level="rint"))
    plant = build_plant(v, cycles.load("ECE15"))
    w = 20.0
    terms = dp_ageing(v, w)
    problem = build_problem(plant, nx=51, nu=11, ageing=terms)
    assert build_problem(plant, nx=51, nu=11, ageing=dp_ageing(v, 0.0)).stage_cost_kg is None
    rated, _ = fuel_cell_rating(v.fuel_cell)
    p = problem.control_w[None, :] * np.ones((problem.dt_s.size, 1))
    dt = problem.dt_s[:, None] * np.ones_like(p)
    decay = fuel_cell_step_degradation_percent(p, p, p > 0, p > 0, dt, rated)
    fc = AgeingParams().fuel_cell
    kg_per_percent = w * ageing_fuel_kg_per_life(v)["fuel_cell"] / fc.end_of_life_percent
    expected = kg_per_percent * (decay["idle"] + decay["high_power"])
    np.testing.assert_allclose(problem.stage_cost_kg - problem.fuel_kg, expected, rtol=1e-12,
                               atol=1e-18)
    assert expected.max() > 0  # idle or high power happens on some (step, control)
    assert terms.fc_start_kg == pytest.approx(kg_per_percent * fc.start_stop_percent_per_cycle)
