"""Battery ageing in the P2 and power-split DP objective (issue 21): solve_*(..., ageing_weight=w).

The objective is the series DP's, J = fuel + w x (battery life used) x (fuel
equivalent of one battery life) [kg] (ems.dp.ageing, ems.ageing). A trajectory
is priced from its re-simulation: the life fraction of each step from the run's
battery current and SOCs, with the component equation the DP uses
(ems.dp.ageing.pair_ageing_kg -> battery_life_fraction_packed); the runs of these
kinds carry no ageing KPIs yet.
"""

import numpy as np
import pytest

from ems import cycles
from ems.ageing import AgeingParams, ageing_fuel_kg_per_life
from ems.components.ageing import SeverityParams, severity_packed
from ems.dp.ageing import pair_ageing_kg
from ems.dp.parallel import solve_parallel
from ems.dp.power_split import solve_power_split
from ems.powertrains.parallel import build_parallel_plant
from ems.powertrains.power_split import build_power_split_plant
from ems.presets import load_vehicle

KINDS = {"parallel_p2": (build_parallel_plant, solve_parallel),
         "power_split": (build_power_split_plant, solve_power_split)}
NX = 301
#: Weights of the front: 0 (fuel only) up to where ageing dominates the objective.
WEIGHTS = (0.0, 3.0, 30.0, 300.0)


@pytest.fixture(scope="module", params=sorted(KINDS))
def front(request):
    build, solve = KINDS[request.param]
    vehicle = load_vehicle(request.param)
    plant = build(vehicle, cycles.load("NEDC").slice(0, 400))
    sols = [solve(None, plant=plant, nx=NX, levels=11, ageing_weight=w) for w in WEIGHTS]
    return vehicle, plant, solve, sols


def ageing_cost_kg(sol, vehicle):
    """Battery ageing of a solution's re-simulated run as equivalent fuel [kg] (w = 1)."""
    r = sol.result
    b = vehicle.battery
    soc = r.soc
    current = r.signals["battery_current_a"]
    dt = np.diff(r.time_s)
    assert soc.size == current.size + 1 == dt.size + 1
    kg = ageing_fuel_kg_per_life(vehicle)["battery"]
    sev = severity_packed(SeverityParams())
    return float(sum(pair_ageing_kg(current[k], soc[k], soc[k + 1], dt[k], kg,
                                    float(b.ambient_temp_k), float(b.capacity_ah), sev)
                     for k in range(current.size)))


def _objective(sol, vehicle, w):
    """fuel + w x ageing [kg] of a solution's re-simulated trajectory."""
    return sol.kpis["fuel_kg"] + w * ageing_cost_kg(sol, vehicle)


def test_zero_weight_is_the_fuel_dp_bit_for_bit(front):
    vehicle, plant, solve, sols = front
    fuel_only = solve(None, plant=plant, nx=NX, levels=11)
    assert sols[0].bound_kg == fuel_only.bound_kg
    assert np.array_equal(sols[0].controls, fuel_only.controls)
    # At w = 0 the ageing model is not used at all: another model changes nothing.
    other = AgeingParams(battery=SeverityParams(soc_points=(0.0, 1.0), soc_factors=(3.0, 1.0)))
    assert solve(None, plant=plant, nx=NX, levels=11, ageing_weight=0.0,
                 ageing_params=other).bound_kg == fuel_only.bound_kg


def test_weighted_dp_is_not_above_the_fuel_optimal_trajectory_priced_the_same(front):
    """min_u fuel + w ageing <= (fuel + w ageing) of the w = 0 optimum, each w.

    The bound is the grid's value; the slack is the grid's error, taken from
    the w = 0 solve itself (its bound against its own re-simulated fuel).
    """
    vehicle, plant, solve, sols = front
    grid_error = abs(sols[0].bound_kg - sols[0].kpis["fuel_kg"]) + 1e-6
    for w, sol in zip(WEIGHTS[1:], sols[1:]):
        assert sol.ageing_weight == w
        priced = _objective(sols[0], vehicle, w)
        assert sol.bound_kg <= priced + grid_error, (w, sol.bound_kg, priced)
        # And the weighted run itself, priced by its KPIs, is not above either.
        assert _objective(sol, vehicle, w) <= priced + 2 * grid_error


def test_front_is_monotone_and_ageing_really_falls(front):
    """Fuel rises and ageing falls with the weight (within the grid's error), and the
    largest weight buys a real reduction of the battery's life used."""
    vehicle, plant, solve, sols = front
    fuel = np.array([s.kpis["fuel_kg"] for s in sols])
    age = np.array([ageing_cost_kg(s, vehicle) for s in sols])
    grid_error = abs(sols[0].bound_kg - sols[0].kpis["fuel_kg"]) + 1e-6
    assert np.all(np.diff(fuel) >= -grid_error), fuel
    assert np.all(np.diff(age) <= grid_error / WEIGHTS[1]), age
    assert age[-1] < 0.9 * age[0], age
    assert fuel[-1] > fuel[0]


def test_ageing_with_the_engine_state(front):
    """The on/off state and the ageing objective together: not above the w = 0 plan."""
    vehicle, plant, solve, sols = front
    w = WEIGHTS[2]
    zero = solve(None, plant=plant, nx=NX, levels=11, start_cost_kg=1e-3)
    aged = solve(None, plant=plant, nx=NX, levels=11, start_cost_kg=1e-3, ageing_weight=w)
    grid_error = abs(sols[0].bound_kg - sols[0].kpis["fuel_kg"]) + 1e-6
    assert ageing_cost_kg(aged, vehicle) < ageing_cost_kg(zero, vehicle)
    assert aged.bound_kg <= zero.bound_kg + w * ageing_cost_kg(zero, vehicle) + grid_error
    # Every engine-off control (each gear's regeneration, the friction brakes alone) leads
    # to the off layer: the bound is the replayed plan's fuel + ageing + its starts' cost.
    k = aged.kpis
    replayed = k["fuel_kg"] + w * ageing_cost_kg(aged, vehicle) + 1e-3 * k["engine_starts"]
    assert aged.bound_kg == pytest.approx(replayed, rel=0.02)


def test_negative_weight_is_refused():
    from ems.errors import EmsInputError
    with pytest.raises(EmsInputError) as err:
        solve_parallel("parallel_p2", cycles.load("NEDC").slice(0, 50), nx=51, ageing_weight=-1)
    assert err.value.parameter == "ageing_weight"
