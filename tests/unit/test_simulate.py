"""The simulation loop: energy balance, compiled vs Python loop, interface checks."""

import numpy as np
import pytest

from ems import cycles
from ems.errors import EmsInputError
from ems.powertrains import build_plant
from ems.presets import load_vehicle
from ems.simulate import simulate
from ems.strategies import Supervisor

RUNS = [("series_phev", "NEDC", "thermostatic"), ("series_phev", "UDDS", "thermostatic"),
        ("han_agv", "AGV", "fixed_power"), ("han_agv", "AGV", "battery_only"),
        ("microcab_h2ev", "4xUDC", "fixed_power"), ("bev", "WLTC", "battery_only"),
        ("ice_baseline", "NEDC", None)]
PARAMS = {"microcab_h2ev": {"power_w": 1500.0}}


def balance_residual(r):
    """Source power minus where it goes, per step [W].

    Sources: fuel (LHV) power and the battery's chemical power (OCV x
    current). Sinks: wheels (less what the cycle gets in neutral), losses of
    transmission, rotor inertia, friction brakes, motor, battery, APU,
    DC/DC, and the auxiliaries.
    """
    s = r.signals
    sources = s["fuel_power_w"] + s["battery_ocv_v"] * s["battery_current_a"]
    sinks = (s["wheel_power_w"] - s["untransmitted_wheel_w"] + s["transmission_loss_w"]
             + s["rotor_kinetic_w"] + s["friction_brake_w"] + s["motor_loss_w"]
             + s["battery_loss_w"] + s["apu_loss_w"] + s["dcdc_loss_w"] + s["auxiliary_power_w"])
    return sources - sinks, np.maximum(np.abs(sources), 1.0)


@pytest.mark.parametrize("vehicle, cycle, strategy", RUNS)
def test_energy_balance_closes_every_step(vehicle, cycle, strategy):
    r = simulate(vehicle, cycle, strategy, **PARAMS.get(vehicle, {}))
    residual, scale = balance_residual(r)
    # Infeasible steps (flagged, e.g. a battery asked beyond its peak power)
    # carry no physical operating point; every feasible one must close.
    feasible = r.codes == 0
    assert feasible.mean() > 0.99
    assert np.all(np.abs(residual[feasible]) <= 1e-9 * scale[feasible] + 1e-6)


@pytest.mark.parametrize("vehicle, cycle, strategy", RUNS[:-1])
def test_compiled_and_python_loops_agree_exactly(vehicle, cycle, strategy):
    params = PARAMS.get(vehicle, {})
    fast = simulate(vehicle, cycle, strategy, loop="compiled", **params)
    slow = simulate(vehicle, cycle, strategy, loop="python", **params)
    for name in fast.signals:
        np.testing.assert_array_equal(fast.signals[name], slow.signals[name], err_msg=name)
    np.testing.assert_array_equal(fast.state, slow.state)


def test_soc_follows_coulomb_counting():
    """SOC change equals the integrated current over the capacity.

    (A consistency check of the result; the independent one, with the current
    recomputed from the pack's parameters, is in test_properties_energy.py.)
    """
    r = simulate("series_phev", "NEDC", "thermostatic")
    v = load_vehicle("series_phev")
    dt = np.diff(r.time_s)
    expected = r.soc[0] - np.cumsum(r.signals["battery_current_a"] * dt) / (
        v.battery.capacity_ah * 3600)
    np.testing.assert_allclose(r.soc[1:], expected, rtol=0, atol=1e-12)


def test_user_supervisor_through_the_protocol():
    class HalfPower:
        name = "half"

        def reset(self, plant, initial_soc):
            self.p = 0.5 * plant.apu_max_power_w

        def step(self, obs):
            return np.array([1.0, self.p if obs.soc < 0.5 else 0.0, 0.0])

    sup = HalfPower()
    assert isinstance(sup, Supervisor)
    r = simulate("series_phev", "NEDC", sup)
    on = r.signals["apu_on"] > 0
    assert on.any() and np.allclose(r.signals["apu_power_w"][on], sup.p)
    with pytest.raises(EmsInputError, match="not a supervisor"):
        simulate("series_phev", "NEDC", object())


def test_results_are_frozen():
    r = simulate("series_phev", "NEDC", "thermostatic")
    with pytest.raises(ValueError):
        r.signals["battery_power_w"][0] = 1.0
    with pytest.raises(TypeError):
        r.kpis["final_soc"] = 1.0


def test_infeasible_demand_is_reported_not_clipped():
    """A cycle beyond the Microcab's motor (top speed under 90 km/h) is infeasible."""
    r = simulate("microcab_h2ev", "US06", "battery_only")
    assert not r.feasible and "t = " in r.kpis["first_infeasible"]
    assert r.kpis["infeasible_causes"]["motor speed limit"] > 0
    plant = build_plant(load_vehicle("microcab_h2ev"), cycles.load("US06"))
    assert "above its maximum 500 rad/s" in plant.demand.first_infeasible()


def test_battery_limit_is_reported_with_step_and_component():
    r = simulate("series_phev", "NEDC", "battery_only", initial_soc=0.11)
    assert not r.feasible
    assert "battery" in r.kpis["first_infeasible"]


def test_strategy_that_does_not_fit_the_powertrain():
    with pytest.raises(EmsInputError, match="drives a series powertrain"):
        simulate("han_agv", "AGV", "thermostatic")
    with pytest.raises(EmsInputError, match="Did you mean 'thermostatic'"):
        simulate("series_phev", "NEDC", "thermostatc")


def test_latch_follows_the_seed_003_code():
    """Generator speed ramps by 5 rad/s per second once the SOC is below 90 % of its start."""
    r = simulate("series_phev", "NEDC", "thermostatic")
    speed = r.signals["apu_speed_rad_s"]
    on = np.flatnonzero(speed > 0)
    first = on[0]
    # The latch fires at the first step that starts below 90 % of the initial 45 %, not
    # before and not later.
    assert r.soc[first] < 0.9 * 0.45 and np.all(r.soc[:first] >= 0.9 * 0.45)
    ramp = speed[first:first + 96]
    np.testing.assert_allclose(ramp, 5.0 * np.arange(1, 97))
    np.testing.assert_allclose(r.signals["apu_torque_nm"][first:first + 96], 25 * ramp / 480)


def test_fuel_cell_without_converter_is_tied_to_the_battery():
    """No DC/DC: the stack voltage equals the battery voltage whenever it runs."""
    from dataclasses import replace
    from ems.components.converter import DcDcConverter
    agv = load_vehicle("han_agv")
    tied = replace(agv, dcdc=DcDcConverter(present=False))
    r = simulate(tied, "AGV", "fixed_power")
    on = r.signals["apu_on"] > 0
    assert on.all() and np.all(r.signals["dcdc_bypass"][on] == 1.0)
    np.testing.assert_allclose(r.signals["stack_voltage_v"][on],
                               r.signals["battery_voltage_v"][on], rtol=1e-6)
    residual, scale = balance_residual(r)
    assert np.all(np.abs(residual[r.codes == 0]) <= 1e-9 * scale[r.codes == 0] + 1e-6)
