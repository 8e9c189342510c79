"""Benchmark: the parallel (P2) hybrid, parallel_p2 on the QSS Seminar maps.

* the compiled loop of a NEDC run under ECMS over (gear x level) and under
  the rules, plant and candidate table prebuilt (median of repeats);
* the candidate table (once per cycle: every gear x level through the drive point);
* the DP backward pass on NEDC at 1001 SOC points x (gears x 21 levels): the
  kernel (:func:`ems.dp.solver.backward`, what ``solve_parallel`` runs)
  against its NumPy reference (the same recursion vectorised over states x
  controls, :func:`ems.dp.kernels.backward_stage_numpy` and
  :func:`ems.dp.kernels.backward_two_layer_numpy`) in the same run, wall and
  CPU time; the preset's 5 gears, and a 6-gear variant (a 0.58 sixth gear, an estimate for
  the benchmark only) for the issue's 6 x 21 grid; one layer and with the
  engine on/off state (start cost);
* the gap at equal final SOC of every P2 strategy to the DP on NEDC, WLTC 3b
  and UDDS (ECMS with its constant s tuned to charge sustaining per cycle).

Timings of the DP are the least of several runs (the machine is shared); the
series hybrid's DP of ``bench_dp.py`` is timed in the same run as a measure of
the load. Run: ``python benchmarks/bench_parallel.py [--quick] [--timing-only]``.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import replace

import numpy as np

from timing import median_time  # benchmarks/timing.py, beside this script


def loop_time(plant, supervisor, repeats):
    from ems.simulate_parallel import ECMS, run_parallel_steps
    d = plant.demand
    n = d.n_steps
    supervisor.reset(plant, 0.5)
    if supervisor.p2_code == ECMS:
        t = plant.candidates(supervisor.levels)
        tables = (t.fuel_power_w, t.battery_power_w, t.engine_torque_nm, t.mode, t.code)
    else:
        z, zi = np.zeros((1, 1, 1)), np.zeros((1, 1, 1), dtype=np.int64)
        tables = (z, z, z, zi, zi)
    from ems.powertrains.parallel import N_SIGNALS, N_STATE
    sig = np.zeros((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    x0 = plant.initial_state(0.5)

    def run():
        supervisor.reset(plant, 0.5)
        run_parallel_steps(supervisor.p2_code, supervisor.params, supervisor.memory,
                           np.zeros((1, 3)), *tables, d.time_s, x0, *plant.arrays, sig, states,
                           codes)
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
    from ems.dp.parallel import build_parallel_problem, solve_parallel
    from ems.dp.solver import backward
    from ems.powertrains.parallel import build_parallel_plant
    from ems.presets import load_vehicle, with_changes
    from ems.simulate_parallel import simulate_parallel
    from ems.tuning import tune_parallel_ecms
    from ems.strategies.parallel_ecms import ParallelECMS
    from ems.strategies.parallel_rules import ParallelRules

    quick = "--quick" in sys.argv
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    vehicle = load_vehicle("parallel_p2")
    nedc = cycles.load("NEDC")
    plant = build_parallel_plant(vehicle, nedc)
    fresh = build_parallel_plant(vehicle, nedc)
    fresh.candidates(21)
    t_table, _ = median_time(lambda: build_parallel_plant(vehicle, nedc).candidates(21),
                             3 if quick else 7)
    print(f"candidate table, NEDC x 5 gears x 21 levels : {t_table * 1e3:8.2f} ms (once per cycle)")
    for name, sup in (("ECMS (gear x level)", ParallelECMS(equivalence_factor=2.77)),
                      ("rules", ParallelRules())):
        t, _ = loop_time(plant, sup, 20 if quick else 100)
        print(f"compiled loop, NEDC, {name:20s}: {t * 1e3:8.3f} ms (target ECMS <= 5 ms)")

    # The series DP of bench_dp.py in the same run: how loaded the machine is now.
    from ems.dp import build_problem
    from ems.dp.solver import final_window
    from ems.powertrains import build_plant
    phev = load_vehicle("series_phev")
    sprob = build_problem(build_plant(phev, nedc), nx=1001, nu=101, align_to=0.45)
    swin = final_window("initial", 0.45, phev.battery)
    backward(sprob, swin)
    t_s = fastest(lambda: backward(sprob, swin), 3 if quick else 7)
    n, nx, nu = sprob.shape
    print(f"reference: series_phev DP NEDC {n} x {nx} x {nu}: numba {t_s:7.3f} s "
          f"({t_s / (n * nx * nu) * 1e9:5.2f} ns/eval; 0.143 s on a quiet machine)")
    window = (0.5 - 8e-4, 0.5 + 8e-4)
    six = with_changes(vehicle, transmission=replace(vehicle.transmission, gear_ratios=(
        3.27, 1.92, 1.26, 0.88, 0.7, 0.58)))
    for label, v in (("5 gears (preset)", vehicle), ("6 gears (variant)", six)):
        p = build_parallel_plant(v, nedc)
        for prune in (False, True):
            prob = build_parallel_problem(p, nx=1001, levels=21, prune=prune).problem
            g = v.transmission.gear_ratios
            print(f"DP NEDC, {label}, {'Pareto-pruned' if prune else 'all candidates'}: "
                  f"{prob.shape[0]} x {prob.shape[1]} x {prob.shape[2]} controls (of 1 + "
                  f"{len(g)} x 20)")
            dp_rows(prob, window, quick)
    return gap_rows(quick, vehicle, solve_parallel, tune_parallel_ecms, simulate_parallel)


def dp_rows(prob, window, quick, *, start_cost_kg=1e-3, threads=None):
    """The DP rows of one problem: the backward kernel (ems.dp.solver.backward, what
    ``solve_parallel`` runs) against its NumPy reference (the same recursion vectorised
    over states x controls: ems.dp.kernels.backward_stage_numpy, with the engine state
    ems.dp.kernels.backward_two_layer_numpy), one layer and with the engine on/off
    state, wall time (least of repeats) and CPU time of the same calls.

    ``threads``: numba threads (None: the free cores, then one or all per block of
    stages, :class:`ems.workers.ThreadChooser`); the NumPy reference runs on one.
    """
    from ems.workers import numba_threads
    with numba_threads(threads):
        _dp_rows(prob, window, quick, start_cost_kg)


def _dp_rows(prob, window, quick, start_cost_kg):
    from ems.dp import solver
    n, nx, nu = prob.shape
    evals = n * nx * nu
    for label, kw in (("one layer", {}), ("engine on/off state (start cost 1 g)",
                                          {"start_cost_kg": start_cost_kg})):
        solver.backward(prob, window, **kw)                          # warm-up (compilation)
        t_s, c_s = fastest_cpu(lambda: solver.backward(prob, window, **kw), 2 if quick else 7)
        # Least of two for the reference too: its first call pays the page faults of its
        # (states x controls) arrays, up to 2.5 x its time (one call took 5.6 s, the next 1.9 s).
        t_np, c_np = fastest_cpu(lambda: solver.backward(prob, window, implementation="numpy",
                                                         **kw), 1 if quick else 2)
        a = solver.backward(prob, window, **kw)
        b = solver.backward(prob, window, implementation="numpy", **kw)
        same = np.array_equal(a[0], b[0]) and all(
            np.array_equal(np.asarray(p, np.int64), np.asarray(q, np.int64))
            for p, q in zip(a[1] if isinstance(a[1], tuple) else (a[1],),
                            b[1] if isinstance(b[1], tuple) else (b[1],)))
        print(f"   {label}: kernel {t_s:7.3f} s ({t_s / evals * 1e9:5.2f} ns/eval; CPU "
              f"{c_s:6.3f} s), NumPy reference {t_np:7.3f} s (CPU {c_np:6.3f} s)")
        print(f"      speed-up over the NumPy reference {t_np / t_s:5.1f} x wall, "
              f"{c_np / c_s:5.1f} x CPU (target >= 20 x); same values and policy: {same}")


def fastest_cpu(fn, repeats):
    """(least wall time, least CPU time of this process) [s] over ``repeats`` calls."""
    import time
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def gap_rows(quick, vehicle, solve_parallel, tune_parallel_ecms, simulate_parallel):
    from ems import cycles
    from ems.powertrains.parallel import build_parallel_plant
    if "--timing-only" in sys.argv:
        return 0
    print("\ngap at equal final SOC to the DP (1001 SOC points, window +- one spacing "
          "= 0.0008):")
    print(f"{'cycle':8s} {'strategy':10s} {'s':>6s} {'final SOC':>9s} {'fuel g':>8s} "
          f"{'DP g':>8s} {'DP SOC':>7s} {'gap %':>7s}")
    for name in (("NEDC",) if quick else ("NEDC", "WLTC3b", "UDDS")):
        c = cycles.load(name)
        p = build_parallel_plant(vehicle, c)
        tuned = tune_parallel_ecms(p)
        runs = [("p2_ecms", tuned["equivalence_factor"], tuned["result"])]
        runs.append(("p2_aecms", tuned["equivalence_factor"],
                     simulate_parallel(None, None, "p2_aecms", plant=p,
                                       equivalence_factor=tuned["equivalence_factor"])))
        runs.append(("p2_rules", float("nan"), simulate_parallel(None, None, "p2_rules",
                                                                  plant=p)))
        for strategy, s, r in runs:
            k = r.kpis
            if not k["feasible"]:
                print(f"{name:8s} {strategy:10s} infeasible: {k['first_infeasible']}")
                continue
            sol = solve_parallel(None, plant=p, nx=1001, final_soc=k["final_soc"])
            dp = sol.kpis["fuel_kg"]
            print(f"{name:8s} {strategy:10s} {s:6.3f} {k['final_soc']:9.4f} "
                  f"{k['fuel_kg'] * 1e3:8.2f} {dp * 1e3:8.2f} {sol.kpis['final_soc']:7.4f} "
                  f"{(k['fuel_kg'] / dp - 1) * 100:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
