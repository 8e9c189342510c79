"""Property: energy balance of every step, with the losses recomputed from the parameters.

The plant reports its battery loss as (E - U) I and its APU loss as fuel
minus output: remainders of the other terms, so a balance built from them
closes whatever the resistance or the maps say. Here every loss comes from
the component parameters themselves, in NumPy:

* battery: R0(SOC, sign of the current) I^2 (+ the RC branch's U1 I, and the
  thermal level's exp(beta (T_ref - T)) on R0), with E and R0 interpolated
  from the pack's own tables, and the terminal power must equal E I - loss;
* genset under the seed 003 latch (commanded speed and torque): the
  generator's output from its efficiency map and the fuel power from the
  engine's fuel map at the coupled shaft point;
* fuel cell: hydrogen by Faraday's law (N I M_H2 / 2F, constants typed here),
  net power N V I less the balance of plant, the converter's (1 - eta) P;
* traction motor: electrical power from its map at the shaft point.

Cycles are generated (hypothesis), not picked; the SOC trajectory is
re-integrated from the current independently of the kernel's update.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ems.components.electric_machine import electrical_power_w
from ems.cycles import DriveCycle
from ems.cycles.construct import Operation, trace_from_operations
from ems.presets import load_vehicle
from ems.simulate import simulate

FARADAY = 96485.33212      # C/mol (CODATA 2018)
M_H2 = 2.01588e-3          # kg/mol
H2_LHV = 119.96e6          # J/kg (the plant's LHV is checked against it below)

SETTINGS = settings(max_examples=12, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def cycles_(draw, top_kmh=60.0):
    """A random trip: accelerations, cruises and a final stop (15-200 s per leg)."""
    ops, speed = [], 0.0
    for _ in range(draw(st.integers(2, 5))):
        target = draw(st.floats(2.0, top_kmh / 3.6))
        accel = draw(st.floats(0.3, 1.2))
        ops.append(Operation("accelerate", abs(target - speed) / accel + 1.0, target))
        ops.append(Operation("steady", draw(st.floats(3.0, 60.0)), target))
        speed = target
    ops.append(Operation("decelerate", speed / draw(st.floats(0.4, 1.5)) + 1.0, 0.0))
    t, v, _ = trace_from_operations(ops)
    return DriveCycle("generated", t, v)


def bilinear(x, y, xg, yg, table):
    """Bilinear interpolation of table[ix, iy], extrapolating linearly beyond the grid."""
    i = np.clip(np.searchsorted(xg, x, side="right") - 1, 0, xg.size - 2)
    j = np.clip(np.searchsorted(yg, y, side="right") - 1, 0, yg.size - 2)
    wx = (x - xg[i]) / (xg[i + 1] - xg[i])
    wy = (y - yg[j]) / (yg[j + 1] - yg[j])
    a = table[i, j] + wy * (table[i, j + 1] - table[i, j])
    b = table[i + 1, j] + wy * (table[i + 1, j + 1] - table[i + 1, j])
    return a + wx * (b - a)


def battery_terms(vehicle, r):
    """Open-circuit voltage and loss per step [V, W] from the pack's parameters."""
    b = vehicle.battery
    soc, v_rc, temp = r.state[:-1, 0], r.state[:-1, 1], r.state[:-1, 2]
    i = r.signals["battery_current_a"]
    p = r.signals["battery_power_w"]
    ocv = np.interp(soc, b.soc_grid, b.ocv_v)
    r0 = np.where(p >= 0, np.interp(soc, b.soc_grid, b.r_discharge_ohm),
                  np.interp(soc, b.soc_grid, b.r_charge_ohm))
    if b.level == "thermal":
        r0 = r0 * np.exp(b.resistance_temp_coefficient_per_k * (b.reference_temp_k - temp))
    u1 = v_rc if b.level != "rint" else 0.0
    return ocv, r0 * i * i + u1 * i


def apu_terms(vehicle, r):
    """APU output to the bus, fuel power and converter loss per step [W], from the models."""
    s = r.signals
    on = s["apu_on"] > 0.5
    n = on.size
    if vehicle.kind == "series":
        g = vehicle.genset
        w, t = s["apu_speed_rad_s"], s["apu_torque_nm"]
        p_gen, _ = electrical_power_w(g.generator, w, t)
        tr = g.transmission
        ratio = tr.gear_ratios[0] * tr.final_drive_ratio
        with np.errstate(divide="ignore", invalid="ignore"):
            t_engine = (t + np.where(w > tr.min_output_speed_rad_s, tr.idle_loss_w / w, 0.0)) / (
                tr.efficiency * ratio)
        e = g.engine
        # The engine's fuel map at the coupled point, saturated at idle speed
        # and cut-off torque (a genset's engine burns at least that), or the
        # idle fuel where the point is at idle.
        w_sat = np.maximum(np.where(on, ratio * w, 0.0), e.idle_speed_rad_s)
        t_sat = np.maximum(np.where(on, t_engine, 0.0), e.cutoff_torque_nm)
        fuel = e.fuel_lhv_j_per_kg * np.maximum(bilinear(w_sat, t_sat, e.speed_grid_rad_s,
                                                         e.torque_grid_nm, e.fuel_rate_kg_s),
                                                0.0) + e.auxiliary_power_w
        at_idle = (w_sat <= e.idle_speed_rad_s) & (t_sat <= e.idle_power_w / e.idle_speed_rad_s)
        fuel = np.where(at_idle, np.maximum(fuel, e.idle_power_w + e.auxiliary_power_w), fuel)
        return np.where(on, p_gen, 0.0), np.where(on, fuel, 0.0), np.zeros(n)
    if vehicle.kind == "fuel_cell":
        f = vehicle.fuel_cell
        i_stack, v_stack = s["stack_current_a"], s["stack_voltage_v"]
        net = v_stack * i_stack - (f.bop_constant_w + f.bop_per_ampere_w * i_stack)
        h2 = f.n_cells * i_stack * M_H2 / (2 * FARADAY)
        bypass = s["dcdc_bypass"] > 0.5
        eta = vehicle.dcdc.efficiency
        dcdc = np.where(bypass, 0.0, (1 - eta) * net)
        return np.where(on, net, 0.0), np.where(on, h2 * H2_LHV, 0.0), np.where(on, dcdc, 0.0)
    return np.zeros(n), np.zeros(n), np.zeros(n)


def check_balance(vehicle, r, *, apu_rtol):
    s = r.signals
    ok = r.codes == 0
    assert ok.mean() > 0.95, "a generated cycle the vehicle cannot drive"
    # Battery: the terminal power is what the chemistry delivers less R I^2.
    ocv, loss = battery_terms(vehicle, r)
    i = s["battery_current_a"]
    np.testing.assert_allclose((ocv * i - loss)[ok], s["battery_power_w"][ok], rtol=1e-9,
                               atol=1e-6)
    # Motor: its electrical power from the map at the shaft point.
    p_motor, _ = electrical_power_w(vehicle.motor, s["shaft_speed_rad_s"], s["shaft_torque_nm"])
    np.testing.assert_allclose(s["motor_power_w"], p_motor, rtol=1e-9, atol=1e-6)
    motor_loss = p_motor - s["shaft_speed_rad_s"] * s["shaft_torque_nm"]
    p_apu, fuel, dcdc = apu_terms(vehicle, r)
    sources = fuel + ocv * i
    sinks = (s["wheel_power_w"] - s["untransmitted_wheel_w"] + s["transmission_loss_w"]
             + s["rotor_kinetic_w"] + s["friction_brake_w"] + motor_loss + loss
             + (fuel - p_apu) + dcdc + s["auxiliary_power_w"])
    residual = np.abs(sources - sinks)
    # The APU's output and fuel come from interpolated tables in the plant
    # (operating table of the fuel cell); apu_rtol is that interpolation error,
    # relative to the APU's own powers (not to the step's net source, which can
    # be near zero while the stack runs); the rest must close to round-off.
    allowed = apu_rtol * (np.abs(fuel) + np.abs(p_apu)) + 1e-9 * np.abs(sources) + 1e-6
    assert np.all(residual[ok] <= allowed[ok]), float(np.max(residual[ok] - allowed[ok]))
    np.testing.assert_allclose(s["fuel_power_w"][ok], fuel[ok], rtol=apu_rtol, atol=1e-6)
    # The fuel mass: fuel power over the fuel's heating value (the engine's, or hydrogen's).
    lhv = vehicle.genset.engine.fuel_lhv_j_per_kg if vehicle.kind == "series" else H2_LHV
    np.testing.assert_allclose(s["fuel_rate_kg_s"][ok], fuel[ok] / lhv, rtol=max(apu_rtol, 1e-3)
                               if vehicle.kind != "series" else apu_rtol, atol=1e-12)


def coulomb_soc(vehicle, r):
    """SOC re-integrated from the current: charge drawn over the rated charge in coulombs."""
    dt = np.diff(r.time_s)
    charge_c = np.concatenate([[0.0], np.cumsum(r.signals["battery_current_a"] * dt)])
    return r.soc[0] - charge_c / (vehicle.battery.capacity_ah * 3600.0)


@pytest.fixture(scope="module", autouse=True)
def warm():
    # Compile the loops once outside hypothesis' timing.
    for name, strategy in (("series_phev", "thermostatic"), ("han_agv", "fixed_power"),
                           ("bev", "battery_only")):
        simulate(name, "ECE15" if name != "han_agv" else "AGV", strategy)


PHEV, AGV, BEV, CAB = (load_vehicle(n) for n in ("series_phev", "han_agv", "bev",
                                                  "microcab_h2ev"))


def test_plant_lhv_is_hydrogen_lhv():
    from ems.components.fuel_cell import H2_LHV_J_PER_KG
    assert H2_LHV_J_PER_KG == pytest.approx(H2_LHV, rel=1e-3)


@SETTINGS
@given(cycle=cycles_(), soc0=st.floats(0.36, 0.60))
def test_series_latch_balance(cycle, soc0):
    # A threshold at the start SOC: the latch fires on the first discharge.
    r = simulate(PHEV, cycle, "thermostatic", initial_soc=soc0, threshold_fraction=1.0)
    check_balance(PHEV, r, apu_rtol=1e-9)
    np.testing.assert_allclose(r.soc, coulomb_soc(PHEV, r), rtol=0, atol=1e-12)


@SETTINGS
@given(cycle=cycles_(top_kmh=25.0), power=st.floats(500.0, 6000.0), soc0=st.floats(0.5, 0.95))
def test_fuel_cell_with_bypass_balance(cycle, power, soc0):
    """The AGV: Thevenin battery, step-up converter bypassed below the stack voltage."""
    r = simulate(AGV, cycle, "fixed_power", initial_soc=soc0, power_w=power)
    check_balance(AGV, r, apu_rtol=2e-3)
    np.testing.assert_allclose(r.soc, coulomb_soc(AGV, r), rtol=0, atol=1e-12)


@SETTINGS
@given(cycle=cycles_(top_kmh=50.0), power=st.floats(300.0, 2500.0))
def test_fuel_cell_behind_a_converter_balance(cycle, power):
    r = simulate(CAB, cycle, "fixed_power", power_w=power)
    check_balance(CAB, r, apu_rtol=2e-3)


@SETTINGS
@given(cycle=cycles_(top_kmh=100.0), soc0=st.floats(0.3, 0.95))
def test_bev_balance(cycle, soc0):
    r = simulate(BEV, cycle, "battery_only", initial_soc=soc0)
    check_balance(BEV, r, apu_rtol=1e-9)
    np.testing.assert_allclose(r.soc, coulomb_soc(BEV, r), rtol=0, atol=1e-12)


def test_a_wrong_charge_resistance_breaks_the_balance():
    """The check above is not a remainder: a plant with another charge resistance fails it."""
    from dataclasses import replace
    cycle = DriveCycle("brake", np.arange(40.0), np.concatenate([np.linspace(0, 15, 20),
                                                                 np.linspace(15, 0, 20)]))
    r = simulate(BEV, cycle, "battery_only")
    wrong = replace(BEV, battery=replace(BEV.battery,
                                         r_charge_ohm=1.5 * BEV.battery.r_charge_ohm))
    with pytest.raises(AssertionError):
        check_balance(wrong, r, apu_rtol=1e-9)
