"""Benchmark: the power-split (THS) hybrid, the 2016 Prius-like ``power_split`` preset.

* the compiled loop of a UDDS and a NEDC run under ECMS over the engine-power
  levels (engine off + 20 on the e-CVT line) and under the rules, plant and
  candidate table prebuilt (median of repeats);
* the candidate table (once per cycle);
* the DP backward pass at 1001 SOC points x 21 levels, the kernel against its
  NumPy reference in the same run (``bench_parallel.dp_rows``; Pareto-pruned and all candidates), one layer and
  with the engine on/off state (start cost);
* the gap at equal final SOC of every strategy to the DP on UDDS, NEDC, HWFET and
  WLTC 3b (ECMS with its constant s tuned to charge sustaining per cycle).

Timings of the DP are the least of several runs (the machine is shared); the
series hybrid's DP of ``bench_dp.py`` is timed in the same run as a measure of
the load. Run: ``python benchmarks/bench_power_split.py [--quick] [--timing-only]``.
"""

from __future__ import annotations

import os
import platform
import sys

import numpy as np

from timing import median_time  # benchmarks/timing.py, beside this script


def loop_time(plant, supervisor, repeats):
    from ems.powertrains.power_split import N_CONTROL, N_SIGNALS, N_STATE
    from ems.simulate_power_split import ECMS, run_power_split_steps
    d = plant.demand
    n = d.n_steps
    soc0 = plant.vehicle.initial_soc
    supervisor.reset(plant, soc0)
    if supervisor.ps_code == ECMS:
        t = plant.candidates(supervisor.levels)
        tables = (t.fuel_power_w, t.battery_power_w, t.engine_speed_rad_s, t.engine_torque_nm,
                  t.mode, t.code)
    else:
        z, zi = np.zeros((1, 1)), np.zeros((1, 1), dtype=np.int64)
        tables = (z, z, z, z, zi, zi)
    sig = np.zeros((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    x0 = plant.initial_state(soc0)

    def run():
        supervisor.reset(plant, soc0)
        run_power_split_steps(supervisor.ps_code, supervisor.params, supervisor.memory,
                              np.zeros((1, N_CONTROL)), *tables, *plant.line_arrays, d.time_s,
                              x0, *plant.arrays, sig, states, codes)
        return states[-1, 0]
    run()
    return median_time(run, repeats)


def fastest(fn, repeats):
    """Least wall time [s] of ``repeats`` calls: on a shared machine the least loaded run."""
    import time
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    from ems import cycles
    from ems.dp import build_problem
    from ems.dp.solver import final_window
    from ems.dp.power_split import FINAL_TOLERANCE, build_power_split_problem, solve_power_split
    from ems.dp.solver import backward
    from ems.powertrains import build_plant
    from ems.powertrains.power_split import build_power_split_plant
    from ems.presets import load_vehicle
    from ems.simulate_power_split import simulate_power_split
    from ems.strategies.power_split_ecms import PowerSplitECMS
    from ems.strategies.power_split_rules import PowerSplitRules
    from ems.tuning import tune_power_split_ecms

    quick = "--quick" in sys.argv
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    vehicle = load_vehicle("power_split")
    soc0 = vehicle.initial_soc
    plants = {name: build_power_split_plant(vehicle, cycles.load(name))
              for name in ("UDDS", "NEDC")}
    udds = cycles.load("UDDS")
    build_power_split_plant(vehicle, udds).candidates(21)
    t_table, _ = median_time(lambda: build_power_split_plant(vehicle, udds).candidates(21),
                             3 if quick else 7)
    print(f"plant + engine line + candidate table, UDDS x 21 levels: {t_table * 1e3:8.2f} ms "
          "(once per cycle)")
    for cname, plant in plants.items():
        for name, sup in (("ECMS (21 levels)", PowerSplitECMS(equivalence_factor=2.61)),
                          ("rules", PowerSplitRules())):
            t, _ = loop_time(plant, sup, 20 if quick else 100)
            print(f"compiled loop, {cname} ({plant.demand.n_steps} steps), {name:16s}: "
                  f"{t * 1e3:8.3f} ms")

    # The series DP of bench_dp.py in the same run: how loaded the machine is now.
    nedc = cycles.load("NEDC")
    phev = load_vehicle("series_phev")
    sprob = build_problem(build_plant(phev, nedc), nx=1001, nu=101, align_to=0.45)
    swin = final_window("initial", 0.45, phev.battery)
    backward(sprob, swin)
    t_s = fastest(lambda: backward(sprob, swin), 3 if quick else 7)
    n, nx, nu = sprob.shape
    print(f"reference: series_phev DP NEDC {n} x {nx} x {nu}: numba {t_s:7.3f} s "
          f"({t_s / (n * nx * nu) * 1e9:5.2f} ns/eval; 0.143 s on a quiet machine)")
    from bench_parallel import dp_rows  # benchmarks/bench_parallel.py, beside this script
    for cname, plant in plants.items():
        for prune in (True, False):
            prob = build_power_split_problem(plant, nx=1001, levels=21, prune=prune).problem
            spacing = float(prob.soc_grid[1] - prob.soc_grid[0])
            window = final_window("initial", soc0, vehicle.battery,
                                  max(FINAL_TOLERANCE, spacing))
            n, nx, nu = prob.shape
            print(f"DP {cname}, {'Pareto-pruned' if prune else 'all candidates'}: "
                  f"{n} x {nx} x {nu} controls (of 21)")
            dp_rows(prob, window, quick)

    if "--timing-only" in sys.argv:
        return 0
    print(f"\ngap at equal final SOC to the DP (1001 SOC points, window +- {FINAL_TOLERANCE:g} "
          "SOC = 1 Wh):")
    print(f"{'cycle':8s} {'strategy':10s} {'s':>6s} {'final SOC':>9s} {'L/100km':>8s} "
          f"{'fuel g':>8s} {'DP g':>8s} {'DP SOC':>7s} {'gap %':>7s}")
    for name in (("UDDS",) if quick else ("UDDS", "NEDC", "HWFET", "WLTC3b")):
        p = build_power_split_plant(vehicle, cycles.load(name))
        tuned = tune_power_split_ecms(p)
        s_t = tuned["equivalence_factor"]
        runs = [("ps_ecms", s_t, tuned["result"]),
                ("ps_aecms", s_t, simulate_power_split(None, None, "ps_aecms", plant=p,
                                                       equivalence_factor=s_t)),
                ("ps_rules", float("nan"), simulate_power_split(None, None, "ps_rules",
                                                                plant=p))]
        for strategy, s, r in runs:
            k = r.kpis
            if not k["feasible"]:
                print(f"{name:8s} {strategy:10s} infeasible: {k['first_infeasible']}")
                continue
            sol = solve_power_split(None, plant=p, nx=1001, final_soc=k["final_soc"])
            dp = sol.kpis["fuel_kg"]
            print(f"{name:8s} {strategy:10s} {s:6.3f} {k['final_soc']:9.4f} "
                  f"{k['fuel_l_per_100km']:8.3f} {k['fuel_kg'] * 1e3:8.2f} {dp * 1e3:8.2f} "
                  f"{sol.kpis['final_soc']:7.4f} {(k['fuel_kg'] / dp - 1) * 100:7.2f}")
        cs = solve_power_split(None, plant=p, nx=1001)
        print(f"{name:8s} {'DP (CS)':10s} {'':6s} {cs.kpis['final_soc']:9.4f} "
              f"{cs.kpis['fuel_l_per_100km']:8.3f} {cs.kpis['fuel_kg'] * 1e3:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
