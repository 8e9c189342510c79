"""Benchmark: DP bound of series_phev on NEDC, numba kernel against the NumPy reference.

Problem: 1180 steps, 1001 SOC points x 101 APU levels, charge-sustaining
final window (boundary lines). Figures: backward pass only, median of
repeats, after JIT warm-up (compilation excluded; ``cache=True``). The NumPy
reference runs the same recursion vectorised over states x controls in the
same process, and both must return the same policy. The same grid on
``series_phev@fit`` (the parametric fits) gives what the QSS tables cost
as a ratio of the same run. Also: runtime against
N, Nx and Nu (plot in docs/dp_scaling.png) and the two-state cases.

Run: ``python benchmarks/bench_dp.py [--quick]``.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from timing import median_time  # benchmarks/timing.py, beside this script


def backward_time(problem, window, implementation, repeats, **kw):
    from ems.dp import backward
    backward(problem, window, implementation=implementation, **kw)   # warm-up
    return median_time(lambda: backward(problem, window, implementation=implementation, **kw),
                       repeats)


def main() -> int:
    from ems import cycles
    from ems.dp import build_problem, solve, solve_general
    from ems.dp.solver import final_window
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle

    quick = "--quick" in sys.argv
    vehicle = load_vehicle("series_phev")
    nedc = cycles.load("NEDC")
    plant = build_plant(vehicle, nedc)
    window = final_window("initial", 0.45, vehicle.battery)
    problem = build_problem(plant, nx=1001, nu=101, align_to=0.45)
    n, nx, nu = problem.shape
    t_nb, (v_nb, pol_nb, _, _) = backward_time(problem, window, "numba", 3 if quick else 7)
    t_np, (v_np, pol_np, _, _) = backward_time(problem, window, "numpy", 1)
    assert np.array_equal(pol_nb, pol_np), "numba and NumPy policies differ"
    evals = n * nx * nu
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}")
    print(f"series_phev NEDC {n} x {nx} x {nu} = {evals / 1e6:.0f} M state-control-steps")
    print(f"numba kernel     : {t_nb:7.3f} s  ({t_nb / evals * 1e9:.2f} ns per evaluation; "
          "target 0.15 s)")
    print(f"NumPy reference  : {t_np:7.3f} s")
    print(f"speed-up         : {t_np / t_nb:7.1f} x  (target >= 20 x)")

    fit_problem = build_problem(build_plant(load_vehicle("series_phev@fit"), nedc), nx=1001,
                                nu=101, align_to=0.45)
    t_fit, _ = backward_time(fit_problem, window, "numba", 3 if quick else 7)
    print(f"series_phev@fit (parametric fits), same grid: {t_fit:.3f} s; maps/fits "
          f"{t_nb / t_fit:.2f} x")
    t_on, _ = backward_time(problem, window, "numba", 3, start_cost_kg=0.002)
    print(f"SOC x APU on/off (start cost 2 g): {t_on:.3f} s")
    # The default solve: grid over the automatic SOC band (every point inside
    # the boundary lines, landing points spread over many cells).
    solve(vehicle, nedc)
    sol = solve(vehicle, nedc)
    print(f"default solve (band {sol.soc_band[0]:.3f}-{sol.soc_band[1]:.3f}, 1001 x 101): "
          f"backward {sol.runtime_s:.3f} s")
    short = nedc.slice(0, 195)
    solve_general(vehicle, short.slice(0, 20), nx=11, ny=3, nu=5, final_soc="free")  # JIT
    t0 = time.perf_counter()
    solve_general(vehicle, short, nx=101, ny=5, nu=21, final_soc="free")
    print(f"SOC x RC voltage (ECE-15, 101 x 5 x 21, full plant step): "
          f"{time.perf_counter() - t0:.2f} s incl. forward pass")
    cab = load_vehicle("microcab_h2ev")
    thermal = replace(cab, battery=replace(cab.battery, level="thermal"))
    udc = cycles.load("UDC")
    solve_general(thermal, udc.slice(0, 20), second="temp", nx=11, ny=3, nu=5)  # JIT
    t0 = time.perf_counter()
    solve_general(thermal, udc, second="temp", nx=101, ny=5, nu=21)
    print(f"SOC x battery temperature (microcab_h2ev electro-thermal, UDC, 101 x 5 x 21): "
          f"{time.perf_counter() - t0:.2f} s incl. pilot and forward pass")

    if quick:
        return 0
    rows = []
    for label, kw in (("Nx", [dict(nx=x, nu=101) for x in (251, 501, 1001, 2001, 4001)]),
                      ("Nu", [dict(nx=1001, nu=u) for u in (21, 51, 101, 201)])):
        for k in kw:
            p = build_problem(plant, align_to=0.45, **k)
            t, _ = backward_time(p, window, "numba", 3)
            rows.append((label, k["nx"], k["nu"], n, t))
    for reps in (1, 2, 4):
        cyc = nedc.repeat(reps)
        p = build_problem(build_plant(vehicle, cyc), nx=1001, nu=101, align_to=0.45)
        t, _ = backward_time(p, window, "numba", 2)
        rows.append(("N", 1001, 101, p.shape[0], t))
    print("\nscaling (backward pass, numba):")
    for label, x, u, steps, t in rows:
        print(f"  vary {label:2s}  Nx {x:5d}  Nu {u:4d}  N {steps:5d}  {t:7.3f} s  "
              f"{t / (x * u * steps) * 1e9:6.2f} ns/eval")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, label, key in zip(axes, ("Nx", "Nu", "N"), (1, 2, 3)):
        pts = [(r[key], r[4]) for r in rows if r[0] == label]
        ax.loglog(*zip(*pts), "o-")
        ax.set_xlabel(label)
        ax.set_ylabel("backward pass [s]")
        ax.grid(True, which="both", lw=0.3)
    fig.suptitle("DP runtime, series_phev NEDC (numba, 2 cores)")
    fig.tight_layout()
    out = os.path.join(os.path.dirname(__file__), "..", "docs", "dp_scaling.png")
    fig.savefig(out, dpi=100)
    print(f"plot: {os.path.normpath(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
