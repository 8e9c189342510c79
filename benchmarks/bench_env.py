"""Benchmark: stepping rate of the learning environments, per kind, on NEDC.

For each vehicle (``series_phev``, ``parallel_p2``, ``power_split``), all in
one run, JIT warm-up excluded:

* baseline: a plain Python environment step written on the plant's Python
  convenience ``Plant.step`` (the same compiled plant step), as a user
  would write one without ``ems.envs``: for the P2 one call per gear (the
  fuel-best feasible gear, as the environment chooses it), for the power
  split one call with the engine on its line;
* ``EmsEnv.step`` through the plain Gymnasium API;
* ``VectorEmsEnv.step`` with 1024 episodes (one compiled call per batch);
* the compiled batch kernel alone, one thread.

Actions: a feasible pattern (APU at 12 kW for the series; for the P2 and
power split the engine off at standstill and at 15 kW while moving), and for
the vectorised rows also uniformly random powers in [0, P_max] (many
infeasible requests: the projection's cost). Targets (issue 21): >= 50,000
steps/s through the plain API and >= 1 million steps/s per core vectorised.
Run: ``python benchmarks/bench_env.py [--quick]`` (``--quick``: 128
episodes, for a loaded machine).
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

VEHICLES = ("series_phev", "parallel_p2", "power_split")


def rate(fn, steps, repeat=3):
    """Best steps per second over ``repeat`` timed calls of ``fn``."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return steps / best


def feasible_actions(vehicle_name, plant):
    """The feasible action pattern per step [W] (module docstring)."""
    if vehicle_name == "series_phev":
        return np.full(plant.demand.n_steps, 12000.0)
    return np.where(plant.demand.speed_mps > 0.5, 15000.0, 0.0)


def python_baseline(vehicle_name, plant, actions):
    """A Python environment written on ``Plant.step``: one episode (module docstring)."""
    d = plant.demand
    n = d.n_steps
    if vehicle_name == "series_phev":
        def episode():
            x = plant.initial_state()
            total = 0.0
            for k in range(n):
                p = actions[k]
                x, sig, code = plant.step(x, [1.0, p, 1.0], k)
                total -= sig["fuel_rate_kg_s"] * d.dt_s[k]
                obs = np.array([x[0], d.speed_mps[k], d.acceleration_mps2[k],
                                d.bus_power_w[k], x[3]])
            return total, obs
        return episode
    if vehicle_name == "parallel_p2":
        from ems.powertrains.parallel import MODE_OFF, MODE_ON
        idle = plant.vehicle.engine.idle_speed_rad_s

        def episode():
            x = plant.initial_state()
            total = 0.0
            for k in range(n):
                p = actions[k]
                best = None
                for g in range(1, plant.n_gears + 1):
                    w = max(d.shaft_speed_rad_s[g - 1, k], idle)
                    u = [g, p / w, MODE_ON] if p > 0 else [g, 0.0, MODE_OFF]
                    xn, sig, code = plant.step(x, u, k)
                    if code == 0 and (best is None or sig["fuel_rate_kg_s"] < best[1]):
                        best = (xn, sig["fuel_rate_kg_s"])
                x = best[0] if best is not None else xn
                total -= (best[1] if best is not None else 0.0) * d.dt_s[k]
                obs = np.array([x[0], d.speed_mps[k], d.acceleration_mps2[k],
                                d.wheel_power_w[k], x[3]])
            return total, obs
        return episode
    from ems.powertrains.power_split import MODE_OFF, MODE_ON
    line = plant.line

    def episode():
        x = plant.initial_state()
        total = 0.0
        for k in range(n):
            p = actions[k]
            w = float(np.interp(p, line.power_w, line.speed_rad_s))
            x, sig, code = plant.step(x, [MODE_ON, w, p / w] if p > 0 else [MODE_OFF, 0, 0], k)
            total -= sig["fuel_rate_kg_s"] * d.dt_s[k]
            obs = np.array([x[0], d.speed_mps[k], d.acceleration_mps2[k], d.wheel_power_w[k],
                            x[3]])
        return total, obs
    return episode


def kind_rows(vehicle_name, cycle, m):
    from ems.envs import EmsEnv, VectorEmsEnv
    env = EmsEnv(vehicle_name, cycle)
    plant = env.episodes.plants[0]
    n = plant.demand.n_steps
    actions = feasible_actions(vehicle_name, plant)
    baseline = python_baseline(vehicle_name, plant, actions)
    single = actions.astype(np.float32).reshape(-1, 1)

    def gym_env():
        env.reset(seed=0)
        for k in range(n):
            env.step(single[k])

    venv = VectorEmsEnv(vehicle_name, cycle, num_envs=m)
    batch = np.repeat(actions[:, None], m, axis=1)
    rng = np.random.default_rng(0)
    random = rng.uniform(0.0, venv.episodes.p_max_w, (n, m))

    def vector_env(table):
        def run():
            venv.reset(seed=0)
            for k in range(n):
                venv.step(table[k])
        return run

    b, e = venv._batch, venv.episodes  # noqa: SLF001 - the benchmark times the kernel alone

    def kernel():
        b.k[:] = 0
        for k in range(n):
            b.actions[:] = batch[k]
            e.kind.step(b, e)

    fns = (baseline, gym_env, vector_env(batch), vector_env(random), kernel)
    for f in fns:  # warm-up (JIT, caches)
        f()
    return [("baseline: Python step on Plant.step", rate(baseline, n, 2)),
            ("EmsEnv.step (Gymnasium API)", rate(gym_env, n)),
            (f"VectorEmsEnv.step, {m} episodes", rate(vector_env(batch), n * m)),
            (f"VectorEmsEnv.step, {m} episodes, random actions",
             rate(vector_env(random), n * m, 1)),
            (f"kernel alone, {m} episodes", rate(kernel, n * m))]


def main(argv=None):
    import numba
    from ems import cycles
    argv = sys.argv[1:] if argv is None else argv
    m = 128 if "--quick" in argv else 1024
    numba.set_num_threads(1)
    cycle = cycles.load("NEDC")
    load = os.getloadavg()[0]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{sys.version.split()[0]}; load average {load:.1f}")
    print(f"NEDC ({cycle.time_s.size - 1} steps); feasible actions: series APU at 12 kW, "
          f"P2 / power split engine at 15 kW while moving, off at standstill")
    met = []
    for name in VEHICLES:
        rows = kind_rows(name, cycle, m)
        print(f"\n{name}")
        print(f"{'variant':<54}{'steps/s':>14}{'x baseline':>12}")
        base = rows[0][1]
        for label, r in rows:
            print(f"{label:<54}{r:>14,.0f}{r / base:>12.1f}")
        met.append((name, rows[1][1] >= 5e4, rows[2][1] >= 1e6))
    print("\ntargets: Gymnasium API >= 50,000 steps/s; vectorised >= 1,000,000 steps/s per "
          "core (feasible actions)")
    for name, api, vec in met:
        print(f"  {name:<14} API {'met' if api else 'not met'}; vectorised "
              f"{'met' if vec else 'not met'}")


if __name__ == "__main__":
    main()
