"""Benchmark: what ageing costs to compute, as ratios against the fuel-only work in the same run.

1. The SOC-only DP's backward pass on series_phev x NEDC (1180 steps, 1001 SOC points x
   101 APU levels, charge sustaining), fuel only against the fuel + ageing objective
   (ageing_weight = 1): the ageing objective evaluates the battery life fraction for every
   feasible (step, state, control) pair (compiled point kernel), the fuel DP nothing but
   the battery current. One numba thread, so the ratio does not depend on what else runs.
2. The two-state DP (SOC x RC voltage) on han_agv x AGV (2268 steps, default grid 201 x 3
   x 21): fuel only, ageing_weight = 50 with the battery's ageing alone
   (``fuel_cell_events=False``) and with the fuel cell's events (the previous APU level as
   a third state: 21 x the values, each state's minimum taken for every previous level);
   backward pass (``runtime_s``), one numba thread, and the J of each run.
3. The ageing KPIs of every run: a ``simulate`` call (which now includes them) against the
   compiled ageing pass over its battery current, SOC and temperature
   (``ems.ageing.run_ageing_kpis``) and the NumPy breakdown (``ems.ageing.ageing_kpis``).

Figures: median of repeats after JIT warm-up (``cache=True``). Run:
``python benchmarks/bench_ageing.py [--quick] [--dp-only | --two-state-only]``.
"""

from __future__ import annotations

import os
import platform
import sys

from timing import median_time  # benchmarks/timing.py, beside this script


def dp_part(quick):
    import numpy as np

    from ems import cycles
    from ems.dp import backward, build_problem
    from ems.dp.ageing import dp_ageing
    from ems.dp.solver import final_window
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.workers import numba_threads

    vehicle = load_vehicle("series_phev")
    plant = build_plant(vehicle, cycles.load("NEDC"))
    window = final_window("initial", 0.45, vehicle.battery)
    fuel = build_problem(plant, nx=1001, nu=101, align_to=0.45)
    aged = build_problem(plant, nx=1001, nu=101, align_to=0.45,
                         ageing=dp_ageing(vehicle, 1.0))
    zero = build_problem(plant, nx=1001, nu=101, align_to=0.45,
                         ageing=dp_ageing(vehicle, 0.0))
    repeats = 1 if quick else 3
    with numba_threads(1):
        backward(aged, window)
        t_fuel, (v_f, p_f, _, _) = median_time(lambda: backward(fuel, window), repeats)
        t_zero, (v_z, p_z, _, _) = median_time(lambda: backward(zero, window), repeats)
        t_aged, (v_a, p_a, _, _) = median_time(lambda: backward(aged, window), repeats)
    assert np.array_equal(v_f, v_z) and np.array_equal(p_f, p_z), "weight 0 must be the fuel DP"
    print(f"DP backward, NEDC 1180 x 1001 x 101, 1 thread, median of {repeats}:")
    print(f"  fuel only             {t_fuel:8.3f} s")
    print(f"  ageing_weight = 0     {t_zero:8.3f} s  (x{t_zero / t_fuel:.2f}; identical policy)")
    print(f"  ageing_weight = 1     {t_aged:8.3f} s  (x{t_aged / t_fuel:.2f})")
    print(f"  policies that differ at w = 1: {100 * np.mean(p_a != p_f):.1f} % of (step, state)")


def two_state_part(quick):
    from ems.dp import solve_general
    from ems.objective import objective_kg
    from ems.presets import load_vehicle

    vehicle = load_vehicle("han_agv")
    repeats = 1 if quick else 3
    cases = (("fuel only", 0.0, True), ("w = 50, battery only", 50.0, False),
             ("w = 50, with stack events", 50.0, True))
    print(f"Two-state DP backward, han_agv x AGV, 201 x 3 x 21, 1 thread, median of {repeats}:")
    base = None
    for label, w, events in cases:
        solve_general(vehicle, "AGV", ageing_weight=w, fuel_cell_events=events, threads=1)
        times, sol = [], None
        for _ in range(repeats):
            sol = solve_general(vehicle, "AGV", ageing_weight=w, fuel_cell_events=events,
                                threads=1)
            times.append(sol.runtime_s)
        t = sorted(times)[len(times) // 2]
        base = base or t
        k = sol.kpis
        print(f"  {label:27s} {t:7.2f} s (x{t / base:.2f})  bound {sol.bound_kg:.4f} kg, "
              f"run J {objective_kg(k, vehicle, w):.4f} kg, {k['apu_starts']} stack starts")


def kpi_part(quick):
    import numpy as np

    from ems.ageing import ageing_kpis, run_ageing_kpis
    from ems.presets import load_vehicle
    from ems.simulate import simulate

    vehicle = load_vehicle("series_phev")
    repeats = 5 if quick else 21
    simulate(vehicle, "NEDC", "thermostatic")
    t_sim, result = median_time(lambda: simulate(vehicle, "NEDC", "thermostatic"), repeats)
    dt = np.diff(result.time_s)
    run_ageing_kpis(result.signals, result.state, dt, vehicle)
    t_age, _ = median_time(lambda: run_ageing_kpis(result.signals, result.state, dt, vehicle),
                           repeats * 10)
    t_numpy, _ = median_time(lambda: ageing_kpis(result, vehicle), repeats)
    print(f"Ageing KPIs of a series_phev thermostatic NEDC run, median of {repeats}:")
    print(f"  simulate (with its KPIs)  {1e3 * t_sim:8.3f} ms")
    print(f"  compiled ageing pass      {1e3 * t_age:8.3f} ms  (x{t_age / t_sim:.3f} of simulate)")
    print(f"  NumPy ageing_kpis         {1e3 * t_numpy:8.3f} ms  (x{t_numpy / t_sim:.3f}; the "
          "full breakdown)")


def main() -> int:
    quick = "--quick" in sys.argv
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    if "--two-state-only" not in sys.argv:
        dp_part(quick)
    if "--dp-only" not in sys.argv:
        two_state_part(quick)
    if "--dp-only" not in sys.argv and "--two-state-only" not in sys.argv:
        kpi_part(quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
