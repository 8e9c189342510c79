"""Benchmark: one NEDC closed-loop simulation of series_phev with the thermostatic latch.

Figures (median of repeated runs, after JIT warm-up, which is excluded):

* compiled loop on a prebuilt plant (``ems.simulate.run``): the step loop;
* full ``ems.simulate.simulate`` call including the cycle-only demand;
* baseline in the same run: the same model as plain Python, i.e. the same
  code with numba's JIT disabled (``NUMBA_DISABLE_JIT=1`` in a subprocess);
* the same run on ``series_phev@fit`` (parametric fits instead of the
  shipped QSS maps), so what the tables cost is a ratio of the same run.

Target: compiled loop <= 1 ms (FASTSim 3 takes about 10-70 ms per standard
cycle on this kind of machine). Run: ``python benchmarks/bench_simulate.py``.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time


def measure(repeats: int, name: str = "series_phev") -> dict:
    from ems import cycles
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run, simulate
    from ems.strategies import get_strategy

    vehicle = load_vehicle(name)
    cycle = cycles.load("NEDC")
    plant = build_plant(vehicle, cycle)
    latch = get_strategy("thermostatic")
    run(plant, latch, 0.45)              # warm-up (JIT, caches)
    simulate(vehicle, cycle, "thermostatic")
    loop, full = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run(plant, latch, 0.45)
        loop.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        simulate(vehicle, cycle, "thermostatic")
        full.append(time.perf_counter() - t0)
    return {"loop_s": statistics.median(loop), "simulate_s": statistics.median(full),
            "fuel_l_per_100km": result.kpis["fuel_l_per_100km"]}


def main() -> int:
    if "--child" in sys.argv:
        print(json.dumps(measure(int(sys.argv[-1]))))
        return 0
    fast = measure(200)
    fits = measure(200, "series_phev@fit")  # the parametric fits instead of the QSS maps
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, __file__, "--child", "3"], env=env, check=True,
                         capture_output=True, text=True).stdout
    slow = json.loads(out.strip().splitlines()[-1])
    assert abs(slow["fuel_l_per_100km"] - fast["fuel_l_per_100km"]) < 1e-9, "paths disagree"
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print(f"compiled loop, prebuilt plant : {fast['loop_s'] * 1e3:8.3f} ms   (target <= 1 ms)")
    print(f"simulate() incl. demand       : {fast['simulate_s'] * 1e3:8.3f} ms")
    print(f"plain Python (JIT disabled)   : {slow['loop_s'] * 1e3:8.1f} ms loop, "
          f"{slow['simulate_s'] * 1e3:.1f} ms simulate()")
    print(f"speed-up of the loop          : {slow['loop_s'] / fast['loop_s']:8.0f} x")
    print(f"series_phev@fit (fits)        : {fits['loop_s'] * 1e3:8.3f} ms loop, "
          f"{fits['simulate_s'] * 1e3:.3f} ms simulate(); maps/fits "
          f"{fast['loop_s'] / fits['loop_s']:.2f} x loop, "
          f"{fast['simulate_s'] / fits['simulate_s']:.2f} x simulate()")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
