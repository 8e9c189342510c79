"""Benchmark: real-time factor of the MPC closed loop on the NEDC (series_phev, H = 20 s).

Figures: real-time factor (cycle duration / wall time of ``ems.simulate.run``
on a prebuilt plant, solver build excluded), time per supervisor step
(median and 95th percentile, including the Python around the solve), NLP
iterations per step, fuel and final SOC.

Variants, all in the same run and on the same NLP (``ems.strategies.mpc.horizon_problem``):

* baseline: a plain CasADi ``Opti`` loop, built once, parameters set with
  ``set_value`` and the previous solution (shifted) given with
  ``set_initial``; IPOPT with default options except printing;
* ``ems`` MPC: ``nlpsol`` built once (SX, multiple shooting), parameters
  only, primal-dual warm start with the tuned IPOPT options of
  ``ems.strategies.mpc.IPOPT_OPTIONS`` (warm-start init point, mu_init
  1e-5, tol 1e-4);
* the same with the NLP functions compiled by CasADi's ``jit`` (gcc -O2).

Target: real-time factor >= 300. Run: ``python benchmarks/bench_mpc.py``.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

import numpy as np


class Timed:
    """A supervisor wrapper that records the wall time of every step."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.times = []

    def reset(self, plant, initial_soc):
        self.inner.reset(plant, initial_soc)
        self.times = []

    def step(self, obs):
        t0 = time.perf_counter()
        u = self.inner.step(obs)
        self.times.append(time.perf_counter() - t0)
        return u

    def run_kpis(self):
        return self.inner.run_kpis()


class OptiMPC:
    """Baseline: the same horizon NLP through a plain ``casadi.Opti`` loop."""

    name = "mpc_opti"

    def __init__(self, horizon_s=20.0):
        from ems.strategies.mpc import MPC
        self.shape = MPC(horizon_s=horizon_s, predictor="preview")
        self.opti = None

    def reset(self, plant, initial_soc):
        import casadi as ca
        from ems.strategies.mpc import horizon_problem, n_parameters
        s = self.shape
        s.reset(plant, initial_soc)     # the same parameters, bounds and predictor
        h = s.h
        if self.opti is None:
            opti = ca.Opti()
            self.sigma, self.power, self.soc = (opti.variable(h), opti.variable(h),
                                                opti.variable(h))
            self.p = opti.parameter(n_parameters(h))
            # No ramp limit (the default MPC): no ramp constraints.
            f, g = horizon_problem(self.sigma, self.power, self.soc, self.p, h, ramp=False)
            opti.minimize(f)
            x = ca.vertcat(self.sigma, self.power, self.soc)
            opti.subject_to(opti.bounded(s.lbx, x, s.ubx))
            opti.subject_to(g[:h] == 0)
            opti.subject_to(opti.bounded(s.lbg[h:3 * h], g[h:3 * h], s.ubg[h:3 * h]))
            opti.solver("ipopt", {"print_time": False, "error_on_fail": False},
                        {"print_level": 0, "sb": "yes"})
            self.opti, self.x = opti, x
        self.failures = 0
        self.iterations = []
        self.previous = None

    def step(self, obs):
        from ems.strategies.mpc import _PPREV
        s, opti, h = self.shape, self.opti, self.shape.h
        par = s.parameters(obs)
        s.predictor.predict(obs.k, obs.bus_power_w, np.where(par[-h:] > 0, par[-h:], 1.0),
                            s._bus)
        par[-2 * h:-h] = s._bus
        par[_PPREV] = s.last_power_w
        opti.set_value(self.p, par)
        if self.previous is not None:
            opti.set_initial(self.x, self.previous)
        try:
            sol = opti.solve()
            xs = np.asarray(sol.value(self.x)).ravel()
            ok = sol.stats()["success"]
            self.iterations.append(sol.stats()["iter_count"])
        except RuntimeError:
            ok = False
        if not ok:
            self.failures += 1
            xs = np.asarray(opti.debug.value(self.x)).ravel()
        self.previous = np.concatenate([np.append(b[1:], b[-1]) for b in xs.reshape(3, h)])
        s.last_power_w = float(xs[h])
        return np.array([1.0, xs[h], 1.0]) if xs[0] >= 0.5 else np.zeros(3)

    def run_kpis(self):
        return {"mpc_solver_failures": self.failures,
                "mpc_iterations_mean": float(np.mean(self.iterations))}


def measure(label, supervisor, plant, repeats):
    from ems.simulate import run
    timed = Timed(supervisor)
    walls, steps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run(plant, timed, 0.45)
        walls.append(time.perf_counter() - t0)
        steps.extend(timed.times)
    wall = statistics.median(walls)
    k = result.kpis
    return {"label": label, "rtf": float(np.sum(plant.demand.dt_s)) / wall,
        "wall_s": wall, "step_median_ms": 1e3 * float(np.median(steps)),
        "step_p95_ms": 1e3 * float(np.percentile(steps, 95)),
        "iterations": k.get("mpc_iterations_mean", float("nan")),
        "failures": k.get("mpc_solver_failures", 0), "fuel": k["fuel_l_per_100km"],
        "final_soc": k["final_soc"]}


def main() -> int:
    from ems import cycles
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run
    from ems.strategies.mpc import MPC, cached_solver

    quick = "--quick" in sys.argv
    plant = build_plant(load_vehicle("series_phev"), cycles.load("NEDC"))
    rows = []
    t0 = time.perf_counter()
    cached_solver(20)
    build_s = time.perf_counter() - t0
    run(plant, MPC(), 0.45)       # warm-up: solver build, numba, casadi plugin loading
    rows.append(measure("baseline: Opti loop, IPOPT defaults, warm start", OptiMPC(), plant, 1))
    rows.append(measure("ems MPC: nlpsol, tuned warm start", MPC(), plant, 1 if quick else 3))
    if not quick:
        t0 = time.perf_counter()
        cached_solver(20, None, True)
        jit_build_s = time.perf_counter() - t0
        run(plant, MPC(jit=True), 0.45)
        rows.append(measure("ems MPC + CasADi jit (gcc -O2)", MPC(jit=True), plant, 3))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load average {os.getloadavg()[0]:.1f}")
    print(f"series_phev on NEDC ({plant.demand.n_steps} steps), H = 20 s (20 steps); "
          f"nlpsol build {build_s * 1e3:.0f} ms" + ("" if quick else
                                                   f", jit build {jit_build_s:.1f} s"))
    head = f"{'variant':50s} {'RTF':>7s} {'median ms':>10s} {'p95 ms':>8s} {'iter':>5s} " \
           f"{'fail':>5s} {'L/100km':>8s} {'SOC end':>8s}"
    print(head)
    for r in rows:
        print(f"{r['label']:50s} {r['rtf']:7.0f} {r['step_median_ms']:10.2f} "
              f"{r['step_p95_ms']:8.2f} {r['iterations']:5.1f} {r['failures']:5d} "
              f"{r['fuel']:8.3f} {r['final_soc']:8.4f}")
    print(f"speed-up of the ems MPC over the Opti baseline: {rows[1]['rtf'] / rows[0]['rtf']:.1f} x"
          f" (target RTF >= 300: {'met' if rows[1]['rtf'] >= 300 else 'not met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
