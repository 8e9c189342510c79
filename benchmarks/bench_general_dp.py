"""Benchmark: the two-state DP (SOC x RC voltage), fast kernel against the reference kernel.

Problems: ``han_agv`` on its AGV cycle (2269 steps; fuel cell behind a
step-up converter that is bypassed on part of the pairs, where the stack
is tied to the battery and its operating point is found by bisection) and
``microcab_h2ev`` on 8 x UDC (1560 steps; ideal converter), both at the
default 201 x 3 x 21 grid, charge sustaining. The fast kernel finds the
tied point once per state and step and reuses a stage's plant steps while
the demand holds (the AGV cycle holds it on 90 % of its steps, 8 x UDC on
58 %). Figures: whole
``solve_general`` calls (pilot SOC-only solve, backward pass, forward
re-simulation) and the backward pass alone, after JIT warm-up (compilation
excluded; ``cache=True``); the fast kernel is the median of repeats, the
reference (one independent plant step per pair, Python forward pass) runs
once in the same process. Both must return the same policy, bound and
re-simulated fuel. Then both kernels on one thread on the first 300 s: a
ratio of the work saved that a loaded machine distorts less (the parallel
stages are launched once per step and wait at their barrier for a
descheduled thread).

Run: ``python benchmarks/bench_general_dp.py [--quick]`` (``--quick``: the
first 600 s of each cycle).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

import numpy as np


def timed(vehicle, cycle, kernel, repeats):
    """Median wall time of whole solves and of their backward passes [s], and the last solve."""
    from ems.dp import solve_general
    walls, backs, sol = [], [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solve_general(vehicle, cycle, kernel=kernel)
        walls.append(time.perf_counter() - t0)
        backs.append(sol.runtime_s)
    return statistics.median(walls), statistics.median(backs), sol


def main() -> int:
    from numba import get_num_threads, set_num_threads

    from ems import cycles
    from ems.dp import solve_general
    from ems.dp.gap import fuel_kg

    quick = "--quick" in sys.argv
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}")
    for vehicle, name in (("han_agv", "AGV"), ("microcab_h2ev", "8xUDC")):
        cycle = cycles.load(name)
        if quick:
            cycle = cycle.slice(0, 600.0)
        warm = cycle.slice(0, 30.0)
        for kernel in ("fast", "reference"):
            solve_general(vehicle, warm, kernel=kernel)   # JIT warm-up, out of the figures
        t_fast, b_fast, fast = timed(vehicle, cycle, "fast", 3)
        t_ref, b_ref, ref = timed(vehicle, cycle, "reference", 1)
        assert np.array_equal(fast.policy, ref.policy), "fast and reference policies differ"
        d_bound = abs(fast.bound_kg / ref.bound_kg - 1)
        d_fuel = abs(fuel_kg(fast.result) / fuel_kg(ref.result) - 1)
        assert d_bound <= 1e-9 and d_fuel <= 1e-9, (d_bound, d_fuel)
        n = fast.policy.shape[0]
        nx, ny, nu = fast.grid
        pairs = n * nx * ny * nu
        label = f"{vehicle} on {name}" + (" (first 600 s)" if quick else "")
        print(f"\n{label}: {n} steps x {nx} x {ny} x {nu} = {pairs / 1e6:.1f} M "
              "(state, control) pairs")
        print(f"  fast kernel     : solve {t_fast:7.2f} s, backward {b_fast:7.2f} s "
              f"({b_fast / pairs * 1e9:5.0f} ns per pair)")
        print(f"  reference kernel: solve {t_ref:7.2f} s, backward {b_ref:7.2f} s "
              f"({b_ref / pairs * 1e9:5.0f} ns per pair)")
        print(f"  speed-up        : solve {t_ref / t_fast:5.1f} x, backward "
              f"{b_ref / b_fast:5.1f} x  (target >= 4 x on the AGV)")
        print(f"  agreement       : bound {fast.bound_kg * 1e3:.6f} g (rel. diff {d_bound:.0e}), "
              f"re-simulated {fuel_kg(fast.result) * 1e3:.6f} g (rel. diff {d_fuel:.0e}), "
              "same policy")
        # On one thread the ratio is the work saved, whatever the other cores do
        # (a loaded machine stalls the parallel stages at their barriers).
        piece = cycle.slice(0, 300.0)
        threads = get_num_threads()
        set_num_threads(1)
        try:
            _, b1_fast, _ = timed(vehicle, piece, "fast", 1)
            _, b1_ref, _ = timed(vehicle, piece, "reference", 1)
        finally:
            set_num_threads(threads)
        print(f"  one thread, first 300 s: backward fast {b1_fast:6.2f} s, reference "
              f"{b1_ref:6.2f} s, speed-up {b1_ref / b1_fast:5.1f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
