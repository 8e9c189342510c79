"""ems.kpis: one definition per figure, the summary a subset of the full set."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ems import kpis
from ems.cycles import load as load_cycle
from ems.powertrains.plant import build_plant
from ems.presets import load_vehicle
from ems.simulate import run, simulate
from ems.strategies import REGISTRY, get_strategy
from ems.strategies.dispatch import DISPATCHED


@pytest.mark.parametrize("vehicle, cycle, strategy", [
    ("series_phev", "NEDC", "thermostatic"),
    ("microcab_h2ev", "NEDC", "fixed_power"),  # infeasible: 273 steps
    ("han_agv", "AGV", "fixed_power"),
])
def test_summary_is_a_subset_of_the_full_kpis(vehicle, cycle, strategy):
    plant = build_plant(load_vehicle(vehicle), load_cycle(cycle))
    soc0 = plant.vehicle.initial_soc
    full = run(plant, get_strategy(strategy), soc0).kpis
    summary = run(plant, get_strategy(strategy), soc0, summary=True)
    assert set(summary) <= set(full)
    assert summary == {key: full[key] for key in summary}
    assert {"final_soc", "apu_starts", "feasible"} <= set(summary)
    if not full["feasible"]:
        assert summary["first_infeasible"] == full["first_infeasible"]


def test_first_infeasible_names_the_earlier_of_demand_and_plant():
    # Step 2 (index 1) has a plant code, step 4 (index 3) a demand limit: step 2 is first.
    demand = SimpleNamespace(infeasible=np.array([False, False, False, True, False]),
                             reason=["", "", "", "motor speed 600 rad/s above", ""],
                             time_s=np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    n, message = kpis.first_infeasible(demand, np.array([0, 2, 0, 0, 0]))
    assert n == 2 and message.startswith("step 2 (t = 2 s): battery: current limit")
    n, message = kpis.first_infeasible(demand, np.zeros(5, dtype=int))
    assert n == 1 and message.startswith("step 4 (t = 4 s): motor speed")
    assert kpis.first_infeasible(SimpleNamespace(infeasible=np.zeros(2, bool)),
                                 np.zeros(2, int)) == (0, None)


def test_consumption_carries_its_unit():
    for name, unit, key in (("series_phev", "L/100km", "fuel_l_per_100km"),
                            ("microcab_h2ev", "g H2/km", "h2_g_per_km"),
                            ("bev", "Wh/km", "battery_wh_per_km")):
        vehicle = load_vehicle(name)
        assert kpis.consumption(vehicle, {key: 1.5}) == (1.5, unit)
        assert kpis.unit_suffix(unit) in ("l_per_100km", "h2_g_per_km", "wh_per_km")
    assert kpis.fuel_mass_kg({"h2_g": 12.0}) == pytest.approx(0.012)


def test_soc_correction_against_an_independent_integral():
    """The correction is C * integral(OCV) / best efficiency, here recomputed from the tables.

    Reference: OCV integrated on 20 001 points with np.interp (the battery's own table,
    piecewise linear) and the best efficiency taken straight from the operating line; the
    50-point trapezoid of the module may differ at a kink of the OCV table by a few 1e-6
    of the value, hence rtol 1e-5.
    """
    vehicle = load_vehicle("series_phev")
    plant = build_plant(vehicle, load_cycle("NEDC"))
    b = vehicle.battery
    k = {"initial_soc": 0.45, "final_soc": 0.40, "distance_km": 10.0}
    q = np.linspace(0.40, 0.45, 20001)
    chem_j = b.capacity_c * np.trapezoid(np.interp(q, b.soc_grid, b.ocv_v), q)
    line = plant.operating_line
    efficiency = np.max(line.power_w / line.fuel_power_w)
    engine = vehicle.genset.engine
    litres = chem_j / efficiency / engine.fuel_lhv_j_per_kg / engine.fuel_density_kg_per_l
    expected = litres / k["distance_km"] * 100
    assert kpis.soc_correction(vehicle, k, plant=plant) == pytest.approx(expected, rel=1e-5)
    # Without the plant it is built on a standstill cycle: the same APU table.
    assert kpis.soc_correction(vehicle, k) == pytest.approx(expected, rel=1e-12)
    # Ending above the reference gives fuel back; at the reference nothing.
    assert kpis.soc_correction(vehicle, k, 0.35, plant=plant) < 0
    assert kpis.soc_correction(vehicle, k, 0.40, plant=plant) == 0.0


def test_bench_and_sweep_use_the_one_correction():
    import ems.bench
    import ems.sweep
    assert ems.bench.soc_correction is kpis.soc_correction
    assert ems.sweep.soc_corrections is kpis.soc_corrections  # soc_correction's one body
    result = simulate("microcab_h2ev", "ECE15")
    k = result.kpis
    corrected = kpis.soc_corrected_consumption(load_vehicle("microcab_h2ev"), k)
    # It ends above its initial SOC: the correction gives hydrogen back.
    assert k["final_soc"] > k["initial_soc"] and corrected < k["h2_g_per_km"]


def test_every_compiled_strategy_is_dispatched():
    codes = {cls.compiled_code for cls in REGISTRY.values()
             if getattr(cls, "compiled_code", None) is not None}
    assert codes <= set(DISPATCHED), sorted(codes - set(DISPATCHED))
    # One code, one decision: strategies sharing a code are one family (A-ECMS is ECMS
    # with its adaptive flag set), never unrelated classes.
    owners = {}
    for cls in REGISTRY.values():
        code = getattr(cls, "compiled_code", None)
        if code is not None:
            owners.setdefault(code, []).append(cls)
    for code, classes in owners.items():
        assert any(all(issubclass(c, base) for c in classes) for base in classes), \
            (code, classes)


def test_one_dispatch_every_loop_calls_decide():
    """The three compiled loops call decide and no decision directly, and DECISIONS runs, for
    each registered code, the decision registered under that code (ems.strategies.dispatch)."""
    import ast
    import inspect

    from ems import batch
    from ems.forward import loop
    from ems.strategies import dispatch

    def calls(function):
        return {n.func.id for n in ast.walk(ast.parse(inspect.getsource(function.py_func)))
                if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}

    for kernel in (dispatch.run_steps, batch.summary_runs, loop.forward_steps):
        called = calls(kernel)
        assert "decide" in called, kernel
        assert not {name for name in called if name.endswith("_decide")}, kernel
    for code, name in DISPATCHED.items():
        decisions = {c for c in calls(dispatch.DECISIONS[code]) if c.endswith("_decide")}
        assert decisions == ({name} if name != "apu_off" else set()), (code, name, decisions)
