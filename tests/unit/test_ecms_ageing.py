"""Ageing-aware ECMS and A-ECMS: weight 0 is today's run bit for bit; a weight trades fuel
for battery (and fuel-cell) life in the direction the objective says."""

from __future__ import annotations

import numpy as np
import pytest

from ems.ageing import ageing_cost_kg, ageing_kpis
from ems.errors import EmsInputError
from ems.presets import load_vehicle
from ems.simulate import simulate


@pytest.mark.parametrize("vehicle_name, cycle, strategy", [
    ("series_phev", "ECE15", "ecms"), ("series_phev", "ECE15", "aecms"),
    ("han_agv", "AGV", "ecms")])
def test_weight_zero_is_bit_for_bit(vehicle_name, cycle, strategy):
    plain = simulate(vehicle_name, cycle, strategy)
    zero = simulate(vehicle_name, cycle, strategy, ageing_weight=0.0)
    assert np.array_equal(plain.state, zero.state)
    assert np.array_equal(plain.signals["apu_power_w"], zero.signals["apu_power_w"])


@pytest.mark.parametrize("strategy", ["ecms", "aecms"])
def test_a_weight_trades_fuel_for_battery_life(strategy):
    """series_phev on NEDC: at w = 300 the battery's capacity loss falls and the fuel rises
    against w = 0, and the objective the strategy minimises step by step, fuel + w x
    ageing, is lower for it than for the fuel-only run (a greedy rule need not be optimal,
    but at this weight it does better on its own objective by several percent)."""
    v = load_vehicle("series_phev")
    w = 300.0
    fuel_only = simulate(v, "NEDC", strategy)
    aged = simulate(v, "NEDC", strategy, ageing_weight=w)
    k0, k1 = ageing_kpis(fuel_only, v), ageing_kpis(aged, v)
    assert k1["battery_capacity_loss_percent"] < 0.9 * k0["battery_capacity_loss_percent"]
    assert aged.kpis["fuel_kg"] > fuel_only.kpis["fuel_kg"]

    def objective(result, k):
        return result.kpis["fuel_kg"] + w * ageing_cost_kg(k, v)
    assert objective(aged, k1) < objective(fuel_only, k0)


def test_fuel_cell_ageing_terms_act():
    """han_agv (fuel cell) on AGV: a weight prices the stack's events too: the voltage loss
    falls against w = 0."""
    v = load_vehicle("han_agv")
    k0 = ageing_kpis(simulate(v, "AGV", "ecms"), v)
    k1 = ageing_kpis(simulate(v, "AGV", "ecms", ageing_weight=100.0), v)
    assert k1["fc_voltage_loss_uv_per_cell"] < k0["fc_voltage_loss_uv_per_cell"]


def test_bad_weight():
    with pytest.raises(EmsInputError) as err:
        simulate("series_phev", "ECE15", "ecms", ageing_weight=-1.0)
    assert "ageing_weight" in (err.value.parameter or "")
