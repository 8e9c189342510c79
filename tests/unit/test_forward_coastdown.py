"""The forward model with a coast-down road load (F = A + B v + C v^2, issue 13 item 3).

The forward loop calls the one road-load equation
(``ems.components.road_load.road_load_point_n``) through the drivetrain point,
and its Newton step for the acceleration at a force uses that equation's own
slope (``road_load_slope_point``). Checked here: the coast-down form with
A = m g c_r, B = 0, C = 1/2 rho c_d A_f is the physical form (same force at
every point, so the same run to rounding), the slope is the equation's
derivative, and an added A' costs A' times the distance at the wheels.
"""

from dataclasses import replace

import numpy as np
import pytest

from ems.components.road_load import (GRAVITY_MPS2, pack_body, road_load_force_n,
                                      road_load_slope_point)
from ems.cycles import load as load_cycle
from ems.forward import simulate_forward
from ems.presets import load_vehicle


def _coastdown_twin(vehicle):
    """The vehicle with its physical road load written as coast-down coefficients."""
    b = vehicle.body
    a = b.mass_kg * GRAVITY_MPS2 * b.rolling_resistance_coefficient
    c = 0.5 * b.air_density_kg_m3 * b.drag_coefficient * b.frontal_area_m2
    return replace(vehicle, body=replace(b, road_load_a_n=a, road_load_b_n_per_mps=0.0,
                                         road_load_c_n_per_mps2=c))


@pytest.mark.parametrize("form", ["physical", "coastdown", "coastdown_b", "extra"])
def test_road_load_slope_is_the_derivative_of_the_road_load(form):
    b = load_vehicle("bev").body
    if form == "coastdown":
        b = replace(b, road_load_a_n=150.0, road_load_b_n_per_mps=0.0,
                    road_load_c_n_per_mps2=0.42)
    elif form == "coastdown_b":
        b = replace(b, road_load_a_n=150.0, road_load_b_n_per_mps=3.1,
                    road_load_c_n_per_mps2=0.42)
    elif form == "extra":
        b = replace(b, extra_force_n=80.0, extra_force_per_mps2=0.07)
    s = pack_body(b)
    for v in (0.5, 7.0, 25.0):
        h = 1e-4
        numeric = (road_load_force_n(b, v + h) - road_load_force_n(b, v - h)) / (2 * h)
        assert road_load_slope_point(v, True, s) == pytest.approx(float(numeric), rel=1e-6)


def test_forward_coastdown_form_of_the_physical_road_load_gives_the_same_run():
    # Same force at every point (A cos(grade) = m g c_r cos(grade), C v^2 = the drag),
    # so the PI driver, the plant and the battery see the same numbers; only the order
    # of the floating-point operations differs.
    bev = load_vehicle("bev")
    cycle = load_cycle("UDDS").slice(0, 400)
    ref = simulate_forward(bev, cycle, "battery_only", dt_s=0.1, store_fine=False).result
    twin = simulate_forward(_coastdown_twin(bev), cycle, "battery_only", dt_s=0.1,
                            store_fine=False).result
    assert twin.kpis["battery_energy_j"] == pytest.approx(ref.kpis["battery_energy_j"],
                                                          rel=1e-9)
    np.testing.assert_allclose(twin.state, ref.state, rtol=1e-9, atol=1e-12)


def test_forward_added_road_force_costs_its_work_at_the_wheels():
    # A' = 100 N over the distance d costs A' d at the wheels; at the battery that is
    # more by the drivetrain losses and less by what regeneration no longer recovers
    # while braking (the force brakes the car). Bounds: the wheel work itself and
    # twice it (the BEV's drivetrain is far better than 50 % efficient).
    bev = load_vehicle("bev")
    cycle = load_cycle("UDDS").slice(0, 400)
    ref = simulate_forward(bev, cycle, "battery_only", dt_s=0.1, store_fine=False)
    more = simulate_forward(replace(bev, body=replace(bev.body, extra_force_n=100.0)), cycle,
                            "battery_only", dt_s=0.1, store_fine=False)
    distance_m = 1000.0 * ref.tracking["driven_distance_km"]
    extra_j = more.result.kpis["battery_energy_j"] - ref.result.kpis["battery_energy_j"]
    assert 0.8 * 100.0 * distance_m < extra_j < 2.0 * 100.0 * distance_m
