"""Coast-down road load, the engine on a vehicle (idle, cut-off, accessories) and warm-up."""

from dataclasses import replace

import numpy as np
import pytest

from ems.components.engine import IDLE_MARGINAL_EFFICIENCY, EngineOnVehicle, \
    vehicle_engine_fuel_power_w
from ems.components.road_load import VehicleBody, coastdown_si, tractive_force_n
from ems.components.warmup import WarmUp, engine_warmth, warmup_fuel_factor
from ems.errors import EmsInputError
from ems.presets import load_vehicle, vehicle_from_dict


def test_coastdown_force_equals_the_epa_formula_in_lbf():
    # EPA target coefficients of the Camry (README of the D3 files); F in lbf with v in mph,
    # evaluated here in the EPA's own units and converted once (1 lbf = 4.4482216 N).
    a, b, c = 25.587, 0.19688, 0.016371
    body = VehicleBody(1644.0, 0.3, 2.0, 0.01, 0.33)
    si = coastdown_si(a, b, c)
    body = replace(body, road_load_a_n=si[0], road_load_b_n_per_mps=si[1],
                   road_load_c_n_per_mps2=si[2])
    v_mps = np.array([5.0, 20.0, 30.0])
    v_mph = v_mps / 0.44704
    expected = (a + b * v_mph + c * v_mph ** 2) * 4.4482216152605
    assert np.allclose(tractive_force_n(body, v_mps, np.zeros(3)), expected, rtol=1e-9)
    # Standing still: no force at all (rolling only while moving, QSS convention).
    assert tractive_force_n(body, np.array([0.0]), np.array([0.0]))[0] == 0.0


def test_coastdown_replaces_the_physical_terms_and_keeps_the_inertia():
    body = VehicleBody(1500.0, 0.3, 2.0, 0.01, 0.3, road_load_a_n=100.0,
                       road_load_b_n_per_mps=0.0, road_load_c_n_per_mps2=0.4)
    f = tractive_force_n(body, np.array([10.0]), np.array([1.0]))[0]
    assert f == pytest.approx(1500.0 * 1.0 + 100.0 + 0.4 * 100.0)
    phys = replace(body, road_load_a_n=None)
    assert tractive_force_n(phys, np.array([10.0]), np.array([0.0]))[0] == pytest.approx(
        0.5 * 1.18 * 0.3 * 2.0 * 100 + 1500 * 9.81 * 0.01)


def test_coastdown_given_twice_is_refused():
    data = {"name": "x", "kind": "bev", "body": {
        "mass_kg": 1000.0, "drag_coefficient": 0.3, "frontal_area_m2": 2.0,
        "rolling_resistance_coefficient": 0.01, "wheel_radius_m": 0.3,
        "coastdown_a_lbf": 20.0, "road_load_a_n": 90.0}, "transmission": {"gear_ratios": [5.0]}}
    with pytest.raises(EmsInputError, match="coast-down coefficients once"):
        vehicle_from_dict(data)


def test_forward_model_refuses_the_camrys_torque_converter():
    # The coast-down body itself runs forward (tests/unit/test_forward_coastdown.py); the
    # Camry's torque converter and engine on-vehicle keys do not yet.
    from ems.cycles import load
    from ems.forward import simulate_forward
    with pytest.raises(EmsInputError, match="torque converter"):
        simulate_forward(load_vehicle("camry_2018"), load("UDDS"), dt_s=0.1)


def _engine(**on):
    e = load_vehicle("camry_2018").engine
    return replace(e, on_vehicle=EngineOnVehicle(**on))


def test_standstill_idles_and_deceleration_cuts_off_above_the_speed():
    e = _engine(idle_at_standstill=True, accessory_load_w=350.0, cutoff_min_speed_rad_s=120.0)
    fuel, ok = vehicle_engine_fuel_power_w(e, np.array([0.0, 200.0, 100.0]),
                                           np.array([0.0, -40.0, -40.0]))
    idle = e.idle_power_w + 350.0 / IDLE_MARGINAL_EFFICIENCY
    assert fuel[0] == pytest.approx(idle)      # standstill, neutral: idling
    assert fuel[1] == 0.0                      # braking above 120 rad/s: cut off
    assert fuel[2] == pytest.approx(idle)      # braking below it: idling
    assert ok.all()


def test_efficiency_scale_divides_the_fuelled_points_only():
    w, t = np.array([250.0, 0.0]), np.array([80.0, 0.0])
    base, _ = vehicle_engine_fuel_power_w(_engine(), w, t)
    better, _ = vehicle_engine_fuel_power_w(_engine(efficiency_scale=1.25), w, t)
    assert better[0] == pytest.approx(base[0] / 1.25)
    assert better[1] == pytest.approx(base[1])  # idle unchanged


def test_running_time_warmth_is_first_order_and_the_factor_form_a_step():
    warm = WarmUp(cold_fuel_factor=0.3, warmup_s=100.0)
    w = engine_warmth(warm, np.ones(100, bool), 1.0)
    assert w[-1] == pytest.approx(1 - np.exp(-1.0), rel=1e-9)  # after one time constant
    off = engine_warmth(replace(warm, initial_warmth=1.0, cooling_s=50.0), np.zeros(50, bool), 1.0)
    assert off[-1] == pytest.approx(np.exp(-1.0), rel=1e-9)
    step = warmup_fuel_factor(WarmUp(0.2, model="factor", warmup_s=10.0), np.ones(20, bool), 1.0)
    assert np.allclose(step[:9], 1.2) and np.allclose(step[10:], 1.0)
    cool = warmup_fuel_factor(WarmUp(0.4, model="coolant"), np.ones(3, bool), 1.0,
                              np.array([20.0, 55.0, 95.0]))
    assert np.allclose(cool, [1.4, 1.2, 1.0])


def test_warmup_from_the_vehicle_toml_reaches_ems_simulate():
    import copy

    from ems.cycles import load
    from ems.presets import vehicle_data
    from ems.simulate import simulate
    data = copy.deepcopy(vehicle_data("camry_2018"))
    hot = simulate(vehicle_from_dict(data), load("UDDS")).kpis["fuel_kg"]
    data["engine"].update(warmup_model="factor", cold_fuel_factor=0.2, warmup_s=200.0)
    cold = simulate(vehicle_from_dict(data), load("UDDS")).kpis["fuel_kg"]
    assert 1.01 < cold / hot < 1.2


def test_series_genset_refuses_on_vehicle_engine_keys():
    import copy

    from ems.presets import vehicle_data
    data = copy.deepcopy(vehicle_data("series_phev"))
    data["engine"]["cold_fuel_factor"] = 0.3
    with pytest.raises(EmsInputError, match="series genset"):
        vehicle_from_dict(data)


def test_open_lockup_idles_a_decelerating_engine_below_its_speed():
    # Braking from 12 to 0 m/s: below lockup_min_speed_mps (6 m/s) the engine idles
    # instead of cutting its fuel off (ems.components.transmission.Transmission).
    from ems.cycles import DriveCycle
    from ems.powertrains.demand import cycle_demand
    v = load_vehicle("camry_2018")
    locked = replace(v, transmission=replace(v.transmission, lockup_min_speed_mps=6.0))
    cyc = DriveCycle("brake", np.arange(13.0), np.linspace(12.0, 0.0, 13))
    base, open_ = cycle_demand(v, cyc), cycle_demand(locked, cyc)
    slow = open_.speed_mps < 6.0
    # As given: cut off while the engine turns above idle speed (first gear below ~1.5 m/s
    # does not, and idles).
    assert np.all(base.engine_fuel_power_w[base.shaft_speed_rad_s >= v.engine.idle_speed_rad_s]
                  == 0.0)
    assert np.any(base.engine_fuel_power_w[slow] == 0.0)
    idle = v.engine.idle_power_w + v.engine.on_vehicle.accessory_load_w / IDLE_MARGINAL_EFFICIENCY
    np.testing.assert_allclose(open_.engine_fuel_power_w[slow], idle)
    assert np.all(open_.engine_fuel_power_w[~slow] == 0.0)
