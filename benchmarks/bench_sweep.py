"""Benchmark: sweep throughput (NEDC simulations per second) on all cores vs one by one.

A 40 x 40 grid of the SOC-band supervisor on NEDC (series_phev): in one
process, one simulation after the other (``simulate`` each time, the plain
user path), against ``ems.sweep.run_sweep`` with batched work on 2 local
processes. Worker start-up is included in the sweep's figure. Target: 2000
simulations per second on this machine.
"""

import os
import platform
import time

import numpy as np


def main():
    from ems.simulate import simulate
    from ems.sweep import run_sweep

    params = {"soc_on": list(np.linspace(0.35, 0.44, 40)),
              "soc_off": list(np.linspace(0.46, 0.6, 40))}
    simulate("series_phev", "NEDC", "soc_band")      # warm-up (JIT, caches)
    t0 = time.perf_counter()
    n_serial = 50
    for i in range(n_serial):
        simulate("series_phev", "NEDC", "soc_band", soc_on=params["soc_on"][i % 20],
                 soc_off=params["soc_off"][i // 20 % 20])
    serial = n_serial / (time.perf_counter() - t0)
    run_sweep("series_phev", "soc_band", {"soc_on": [0.4]}, ["NEDC"], jobs=2, progress=False)
    t0 = time.perf_counter()
    rows = run_sweep("series_phev", "soc_band", params, ["NEDC"], jobs=2, progress=False)
    swept = len(rows) / (time.perf_counter() - t0)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}")
    print(f"one by one (simulate per run) : {serial:8.0f} simulations/s")
    print(f"sweep, 2 processes, batched   : {swept:8.0f} simulations/s ({len(rows)} runs; "
          "target 2000)")
    print(f"ratio                         : {swept / serial:8.1f} x")


if __name__ == "__main__":
    main()
