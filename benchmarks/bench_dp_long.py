"""Benchmark: the DP on long cycles, and the two-state DP on the AGV (issue 18, item 3).

* ``series_phev``, default ``ems.dp.solve`` (1001 x 101, automatic SOC band)
  on NEDC and on NEDC repeated to 3 h (10 800 s, as ``bench_convex.py``):
  whole solve, its backward passes, and the time per step of the 3 h cycle
  against NEDC's (target <= 1.3 x; 3 h whole solve <= 1.0 s on a quiet machine).
* The re-minimising forward pass compiled (the default now) against the
  Python loop (``run(..., loop="python")`` with ``DPReminimiser``, the path
  before) on the 3 h band problem: same arrays (checked), time of each.
* ``han_agv`` on AGV, two-state DP at the bench grid (``solve_general``
  defaults, 201 x 3 x 21): whole solve (target <= 0.5 s).

Medians after JIT warm-up. Run: ``python benchmarks/bench_dp_long.py [--quick]``.
"""

from __future__ import annotations

import os
import platform
import sys

import numpy as np

from timing import median_time  # benchmarks/timing.py, beside this script


def main() -> int:
    import numba

    import ems.dp.solver as solver
    from ems import cycles
    from ems.dp import build_problem, solve, solve_general
    from ems.dp.solver import DPReminimiser, final_window, backward, forward_reminimise
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run

    quick = "--quick" in sys.argv
    repeats = 1 if quick else 3
    vehicle = load_vehicle("series_phev")
    nedc = cycles.load("NEDC")
    long = nedc.repeat_until(10800.0, name="NEDC to 3 h")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, numba {numba.__version__}; load average "
          f"{open('/proc/loadavg').read().split()[0]}")
    per_step = {}
    for cycle in (nedc, long):
        plant = build_plant(vehicle, cycle)
        solve(vehicle, None, plant=plant)                       # JIT warm-up
        t, sol = median_time(lambda: solve(vehicle, None, plant=plant), repeats)
        n = plant.demand.n_steps
        per_step[cycle.name] = t / n
        print(f"{cycle.name:12s} {n:6d} steps  default solve {t:7.3f} s  "
              f"({t / n * 1e6:6.1f} us/step; band {sol.soc_band[0]:.3f}-{sol.soc_band[1]:.3f}, "
              f"final backward {sol.runtime_s:.3f} s)")
    ratio = per_step[long.name] / per_step[nedc.name]
    print(f"time per step, 3 h / NEDC: {ratio:.2f} x  (target <= 1.3 x)")

    plant = build_plant(vehicle, long)
    window = final_window("initial", 0.45, vehicle.battery)
    band = solve(vehicle, None, plant=plant).soc_band
    problem = build_problem(plant, nx=1001, nu=101, soc_min=band[0], soc_max=band[1],
                            align_to=0.45)
    v0, policy, lines, v_all = backward(problem, window, keep_cost_to_go=True)
    t_c, r_c = median_time(lambda: forward_reminimise(problem, v_all, lines, 0.45), repeats)
    t_py, r_py = median_time(lambda: run(plant, DPReminimiser(problem, v_all, lines), 0.45,
                                         loop="python"), 1)
    assert np.array_equal(r_c.state, r_py.state), "compiled and Python forward passes differ"
    print(f"3 h forward pass: compiled {t_c:.3f} s, Python loop {t_py:.3f} s "
          f"({t_py / t_c:.0f} x; identical states)")

    agv = cycles.load("AGV")
    solve_general("han_agv", agv)                              # JIT warm-up
    t_agv, sol = median_time(lambda: solve_general("han_agv", agv), repeats)
    print(f"han_agv AGV two-state DP {sol.grid}: {t_agv:.3f} s whole solve "
          f"(backward {sol.runtime_s:.3f} s; target <= 0.5 s), bound {sol.bound_kg * 1e3:.4f} g")
    del solver
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
