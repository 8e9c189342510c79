"""Benchmark: the forward-dynamic model at 10 ms on NEDC and at 1 ms over 3 h.

Figures (after JIT warm-up, which is excluded):

* NEDC, series_phev, thermostatic latch, PI driver, all dynamics, 10 ms
  (118,000 steps): median wall time of the compiled loop and of the whole
  ``simulate_forward`` call (plant build, fine grid, result assembly), with
  and without the fine signals kept. Target: < 0.5 s.
* 3 h at 1 ms (the seed 001 Mobypost run: 10.8 million steps): the urban
  ECE-15 repeated to 10,800 s (the La Poste delivery cycle is urban and not
  bundled) driven by the fuel-cell microcab_h2ev under the power follower,
  fine signals not kept. Target: < 60 s.
* Baseline in the same run: the quasi-static compiled loop on the same
  cycle (``ems.simulate.run``, 1 s steps); the ratio is the cost of one
  forward fine step against one quasi-static step.

Run: ``python benchmarks/bench_forward.py`` (``--quick`` skips the 3 h run).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

from timing import median_time  # benchmarks/timing.py, beside this script


def main() -> int:
    from ems import cycles
    from ems.forward import simulate_forward
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run
    from ems.strategies import get_strategy

    vehicle = load_vehicle("series_phev")
    nedc = cycles.load("NEDC")
    plant = build_plant(vehicle, nedc)
    latch = get_strategy("thermostatic")
    run(plant, latch, 0.45)                                    # warm-up
    simulate_forward(vehicle, nedc, "thermostatic", dt_s=0.01)  # warm-up
    qss_s, _ = median_time(lambda: run(plant, latch, 0.45), 200)
    full_s, res = median_time(lambda: simulate_forward(vehicle, nedc, "thermostatic",
                                                        dt_s=0.01), 7)
    lean_s, _ = median_time(lambda: simulate_forward(vehicle, nedc, "thermostatic",
                                                         dt_s=0.01, store_fine=False), 7)
    steps = res.kpis["fine_steps"]
    loop_s = statistics.median(
        simulate_forward(vehicle, nedc, "thermostatic", dt_s=0.01, store_fine=False).wall_time_s
        for _ in range(7))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print(f"NEDC at 10 ms ({steps} steps), series_phev, thermostatic, PI driver, all dynamics")
    print(f"  compiled loop                 : {loop_s:8.3f} s  "
          f"({loop_s / steps * 1e6:.2f} us/step)")
    print(f"  simulate_forward, fine kept   : {full_s:8.3f} s  (target < 0.5 s)")
    print(f"  simulate_forward, cycle base  : {lean_s:8.3f} s")
    print(f"  baseline: QSS loop, 1180 steps: {qss_s * 1e3:8.3f} ms "
          f"({qss_s / nedc.time_s.size * 1e6:.2f} us/step)")
    ratio = loop_s / steps / (qss_s / (nedc.time_s.size - 1))
    print(f"  forward / QSS cost per step   : {ratio:8.1f} x")
    if "--quick" in sys.argv:
        return 0
    fc = load_vehicle("microcab_h2ev")
    long = cycles.load("ECE15").repeat_until(3 * 3600.0)
    simulate_forward(fc, cycles.load("ECE15"), "power_follower", dt_s=0.01)  # warm-up
    t0 = time.perf_counter()
    res = simulate_forward(fc, long, "power_follower", dt_s=0.001, store_fine=False)
    total = time.perf_counter() - t0
    steps = res.kpis["fine_steps"]
    print(f"3 h at 1 ms ({long.name}, {long.duration_s:.0f} s, {steps} steps), microcab_h2ev, "
          f"power follower")
    print(f"  compiled loop                 : {res.wall_time_s:8.2f} s  "
          f"({res.wall_time_s / steps * 1e6:.2f} us/step)")
    print(f"  simulate_forward              : {total:8.2f} s  (target < 60 s)")
    print(f"  H2 {res.kpis['h2_g_per_km']:.3f} g/km, final SOC {res.kpis['final_soc']:.4f}, "
          f"speed error rms {res.kpis['speed_error_rms_kmh']:.3f} km/h, "
          f"feasible {res.kpis['feasible']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
