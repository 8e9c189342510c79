"""Ageing as a KPI of every run: the compiled single pass equals the NumPy KPIs."""

from __future__ import annotations

import pytest

from ems.ageing import ageing_kpis
from ems.presets import load_vehicle
from ems.simulate import simulate

KEYS = ("battery_throughput_ah", "battery_life_used_fraction", "battery_capacity_loss_percent",
        "fc_voltage_loss_percent", "fc_life_used_fraction")


@pytest.mark.parametrize("vehicle_name, cycle, strategy", [
    ("series_phev", "NEDC", "thermostatic"),     # internal-resistance battery, genset
    ("microcab_h2ev", "ARTEMIS_URBAN", None),    # fuel cell, Thevenin battery
    ("han_agv", "AGV", "fixed_power"),           # fuel cell, one start
])
def test_every_run_carries_the_ageing_kpis_of_ageing_kpis(vehicle_name, cycle, strategy):
    """Same figures as ems.ageing.ageing_kpis (NumPy severity and event counts) to 1e-12
    relative: the pass sums the same point kernels in the same order, the NumPy side in
    array reductions (pairwise sums), hence round-off only."""
    v = load_vehicle(vehicle_name)
    r = simulate(v, cycle, strategy) if strategy else simulate(v, cycle)
    reference = ageing_kpis(r, v)
    present = [key for key in KEYS if key in reference]
    assert present, "the vehicle has a battery or a fuel cell"
    for key in present:
        assert r.kpis[key] == pytest.approx(reference[key], rel=1e-12, abs=1e-300), key
    assert r.kpis["battery_capacity_loss_percent"] > 0.0
    if v.fuel_cell is not None:
        assert r.kpis["fc_voltage_loss_percent"] > 0.0
