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
* the compiled batch kernel alone, one thread;
* the kind's own compiled simulation loop replaying the same controls
  (the floor: the same plant step without an environment).

Actions: a charge-sustaining rule on the observation (while moving, the
demand plus 200 kW per unit of SOC below the initial SOC, clipped to
[0, P_max]; off at standstill), the same for every kind: no request of it is
infeasible on NEDC (printed), so the rows time the stepping; and for the
vectorised rows also uniformly random powers in [0, P_max], many of them
infeasible (the projection's cost). Targets (issue 21): >= 50,000 steps/s
through the plain API and >= 1 million steps/s per core vectorised.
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


GAIN_W = 2e5  # W per unit of SOC


def rule(obs, soc0, p_max):
    """The charge-sustaining rule (module docstring), on one observation or a batch."""
    obs = np.atleast_2d(obs)
    return np.where(obs[:, 1] > 0.5, np.clip(obs[:, 3] + GAIN_W * (soc0 - obs[:, 0]), 0.0,
                                             p_max), 0.0)


def rule_one(obs, soc0, p_max):
    """:func:`rule` on one observation, in plain Python (the single-episode rows)."""
    if obs[1] <= 0.5:
        return 0.0
    return min(max(float(obs[3]) + GAIN_W * (soc0 - float(obs[0])), 0.0), p_max)


def python_baseline(vehicle_name, plant, soc0, p_max):
    """A Python environment written on ``Plant.step``: one episode under the rule."""
    d = plant.demand
    n = d.n_steps
    demand = d.bus_power_w if vehicle_name == "series_phev" else d.wheel_power_w
    if vehicle_name == "parallel_p2":
        from ems.powertrains.parallel import MODE_OFF, MODE_ON
        idle = plant.vehicle.engine.idle_speed_rad_s

        def step(x, p, k):
            best = None
            for g in range(1, plant.n_gears + 1):
                w = max(d.shaft_speed_rad_s[g - 1, k], idle)
                xn, sig, code = plant.step(x, [g, p / w, MODE_ON] if p > 0 else
                                           [g, 0.0, MODE_OFF], k)
                if code == 0 and (best is None or sig["fuel_rate_kg_s"] < best[1]["fuel_rate_kg_s"]):
                    best = (xn, sig)
            return best if best is not None else (xn, sig)
    elif vehicle_name == "power_split":
        from ems.powertrains.power_split import MODE_OFF, MODE_ON
        line = plant.line

        def step(x, p, k):
            w = float(np.interp(p, line.power_w, line.speed_rad_s))
            xn, sig, _ = plant.step(x, [MODE_ON, w, p / w] if p > 0 else [MODE_OFF, 0, 0], k)
            return xn, sig
    else:
        def step(x, p, k):
            xn, sig, _ = plant.step(x, [1.0, p, 1.0] if p > 0 else [0.0, 0.0, 0.0], k)
            return xn, sig

    def episode():
        x = plant.initial_state(soc0)
        total = 0.0
        obs = np.array([x[0], d.speed_mps[0], d.acceleration_mps2[0], demand[0], x[3]])
        for k in range(n):
            x, sig = step(x, rule_one(obs, soc0, p_max), k)
            total -= sig["fuel_rate_kg_s"] * d.dt_s[k]
            j = min(k + 1, n - 1)
            obs = np.array([x[0], d.speed_mps[j], d.acceleration_mps2[j], demand[j], x[3]])
        return total
    return episode


def simulator_floor(vehicle_name, env):
    """The kind's compiled loop on the controls the rule applied (one episode)."""
    from ems.envs import PolicySupervisor
    plant = env.episodes.plants[0]
    soc0 = env.initial_soc
    p_max = env.episodes.p_max_w
    if vehicle_name == "series_phev":
        from ems.simulate import run
        from ems.strategies import get_strategy
        return lambda: run(plant, get_strategy("soc_band"), soc0, summary=True)
    sup = PolicySupervisor(lambda o: rule_one(o, soc0, p_max))
    sup.reset(plant, soc0)  # the plan, made once
    if vehicle_name == "parallel_p2":
        from ems.simulate_parallel import ImposedParallel, run_parallel
        imposed = ImposedParallel(sup.controls)
        return lambda: run_parallel(plant, imposed, soc0)
    from ems.simulate_power_split import ImposedPowerSplit, run_power_split
    imposed = ImposedPowerSplit(sup.controls)
    return lambda: run_power_split(plant, imposed, soc0)


def kind_rows(vehicle_name, cycle, m):
    from ems.envs import EmsEnv, VectorEmsEnv
    env = EmsEnv(vehicle_name, cycle)
    plant = env.episodes.plants[0]
    n = plant.demand.n_steps
    soc0, p_max = env.initial_soc, env.episodes.p_max_w
    baseline = python_baseline(vehicle_name, plant, soc0, p_max)
    infeasible = [0]

    def gym_env():
        obs, _ = env.reset(seed=0)
        for _ in range(n):
            obs, _, _, _, info = env.step(np.array([rule_one(obs, soc0, p_max)],
                                                   dtype=np.float32))
            infeasible[0] += info["code"] != 0

    venv = VectorEmsEnv(vehicle_name, cycle, num_envs=m)
    rng = np.random.default_rng(0)
    random = rng.uniform(0.0, p_max, (n, m))

    def vector_env():
        obs, _ = venv.reset(seed=0)
        for _ in range(n):
            obs = venv.step(rule(obs, soc0, p_max))[0]

    def vector_random():
        venv.reset(seed=0)
        for k in range(n):
            venv.step(random[k])

    b, e = venv._batch, venv.episodes  # noqa: SLF001 - the benchmark times the kernel alone

    def kernel():
        venv.reset(seed=0)
        for _ in range(n):
            b.actions[:] = rule(b.obs, soc0, p_max)
            e.kind.step(b, e)

    floor = simulator_floor(vehicle_name, env)
    fns = (baseline, gym_env, vector_env, vector_random, kernel, floor)
    for f in fns:  # warm-up (JIT, caches)
        f()
    infeasible[0] = 0
    gym_env()
    rows = [("baseline: Python step on Plant.step", rate(baseline, n, 2)),
            ("EmsEnv.step (Gymnasium API)", rate(gym_env, n)),
            (f"VectorEmsEnv.step, {m} episodes", rate(vector_env, n * m)),
            (f"VectorEmsEnv.step, {m} episodes, random actions", rate(vector_random, n * m, 1)),
            (f"kernel alone, {m} episodes (+ the rule in NumPy)", rate(kernel, n * m)),
            ("the kind's compiled loop (floor)", rate(floor, n, 20))]
    return rows, infeasible[0]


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
    print(f"NEDC ({cycle.time_s.size - 1} steps), the charge-sustaining rule "
          f"(module docstring), one thread")
    met = []
    for name in VEHICLES:
        rows, infeasible = kind_rows(name, cycle, m)
        print(f"\n{name} (infeasible requests of the rule in one episode: {infeasible})")
        print(f"{'variant':<54}{'steps/s':>14}{'x baseline':>12}")
        base = rows[0][1]
        for label, r in rows:
            print(f"{label:<54}{r:>14,.0f}{r / base:>12.1f}")
        met.append((name, rows[1][1] >= 5e4, rows[2][1] >= 1e6))
    print("\ntargets: Gymnasium API >= 50,000 steps/s; vectorised >= 1,000,000 steps/s per "
          "core (the rule's actions)")
    for name, api, vec in met:
        print(f"  {name:<14} API {'met' if api else 'not met'}; vectorised "
              f"{'met' if vec else 'not met'}")


if __name__ == "__main__":
    main()
