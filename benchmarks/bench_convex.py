"""Benchmark: the convex full-cycle bound (cvxpy + Clarabel) and the OSQP MPC.

Figures (medians of repeats; numba JIT warmed up first):

* convex NEDC (series_phev, 1180 steps): first solve including problem
  construction (cvxpy compilation) against re-solves of the same compiled
  program with new parameter values (initial and final SOC), and against a
  one-shot rebuild without the parameter machinery (``ignore_dpp``);
  target <= 0.2 s including construction;
* a 3 h cycle (NEDC repeated to 10 800 s, as the seed 001 Mobypost day):
  construction + solve, target <= 2 s;
* battery sizing: the joint program (capacity a variable) against a sweep
  of fixed sizes;
* OSQP MPC (H = 20 s, preview and causal): real-time factor (cycle
  duration / wall time of the closed loop), target >= 2000 on NEDC; the
  baseline is the same QP set up from scratch every step (no in-place
  update, no warm start); its gap to the DP bound at equal final SOC; the
  IPOPT MPC (``ems.strategies.mpc``) when it is present.

Run: ``python benchmarks/bench_convex.py [--quick]``.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from timing import median_time  # benchmarks/timing.py, beside this script


def main() -> int:
    import cvxpy as cp

    from ems import cycles
    from ems.convex import ConvexProgram, DirectProgram, convexify
    from ems.convex.sizing import BatterySizing
    from ems.dp import solve
    from ems.dp.gap import fuel_kg
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run
    from ems.strategies.mpc_qp import MpcQp

    quick = "--quick" in sys.argv
    reps = 2 if quick else 5
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, cvxpy {cp.__version__}, load average {os.getloadavg()[0]:.1f}")
    vehicle = load_vehicle("series_phev")
    nedc = cycles.load("NEDC")
    plant = build_plant(vehicle, nedc)
    model = convexify(plant)

    # ------------------------------------------------------------ convex NEDC
    def first():
        return ConvexProgram(model).solve()

    t_first, sol = median_time(first, reps)
    program = ConvexProgram(model)
    program.solve()
    socs = iter(np.linspace(0.40, 0.50, 100))
    t_resolve, _ = median_time(lambda: program.solve(initial_soc=next(socs)), reps)

    def one_shot():
        p = ConvexProgram(model)
        p.bus.value = plant.demand.bus_power_w * 1e-3
        p.e0.value = p.ef.value = float(model.battery.energy_j(0.45)) * 1e-6
        p.problem.solve(solver=cp.CLARABEL, ignore_dpp=True)
        return p.problem.value

    t_oneshot, _ = median_time(one_shot, reps)
    t_direct, direct = median_time(lambda: DirectProgram(model).solve(), reps)
    direct_program = DirectProgram(model)
    t_direct_resolve, _ = median_time(lambda: direct_program.solve(initial_soc=next(socs)), reps)
    dp_t, dp = median_time(lambda: solve(vehicle, nedc, plant=plant), 1 if quick else 3)
    print(f"convex NEDC ({plant.demand.n_steps} steps): {sol.fuel_kg * 1000:.2f} g, "
          f"{sol.certificate['iterations']} Clarabel iterations, duality gap "
          f"{sol.certificate['duality_gap']:.1e}")
    print(f"  first solve incl. construction : {t_first:7.3f} s   (target <= 0.2 s)")
    print(f"    of which build + compile     : {sol.build_time_s:7.3f} s, solve "
          f"{sol.solve_time_s:.3f} s")
    print(f"  re-solve, new parameters       : {t_resolve:7.3f} s   "
          f"({t_first / t_resolve:.1f} x faster than the first)")
    print(f"  one-shot without DPP           : {t_oneshot:7.3f} s")
    print(f"  direct Clarabel assembly       : {t_direct:7.3f} s incl. construction "
          f"({direct.build_time_s * 1e3:.1f} ms), re-solve {t_direct_resolve:.3f} s; "
          f"{t_first / t_direct:.1f} x faster than cvxpy's first solve")
    print(f"  DP 1001 x 101 incl. forward    : {dp_t:7.3f} s, bound {dp.bound_kg * 1000:.2f} g "
          f"(convex / DP = {sol.fuel_kg / dp.bound_kg:.3f})")

    # ------------------------------------------------------------ 3 h cycle
    long = nedc.repeat_until(10800.0, name="NEDC to 3 h")
    long_plant = build_plant(vehicle, long)
    long_model = convexify(long_plant)
    for label, make in (("cvxpy", lambda: ConvexProgram(long_model).solve()),
                        ("direct", lambda: DirectProgram(long_model).solve())):
        t_long, long_sol = median_time(make, 1)
        print(f"3 h cycle ({long_plant.demand.n_steps} steps), {label:6s}: {t_long:.3f} s incl. "
              f"construction (target <= 2 s; build {long_sol.build_time_s:.3f} s, solve "
              f"{long_sol.solve_time_s:.3f} s), {long_sol.fuel_kg:.3f} kg, "
              f"{long_sol.certificate['status']}")

    # ------------------------------------------------------------ sizing
    udds_plant = build_plant(vehicle, cycles.load("UDDS"))
    sizing = BatterySizing(convexify(udds_plant), initial_soc=0.9, final="free",
                           scale_range=(0.1, 2.0))
    scales = np.linspace(0.1, 2.0, 4 if quick else 8)
    t0 = time.perf_counter()
    sweep = [sizing.fuel_at(s) for s in scales]
    t_sweep = time.perf_counter() - t0
    t_joint, best = median_time(lambda: sizing.optimise(0.02), 1 if quick else 3)
    print(f"sizing (UDDS, charge depleting from 90 %): {len(scales)} fixed sizes {t_sweep:.3f} s; "
          f"joint program {t_joint:.3f} s -> {best.capacity_kwh:.2f} kWh at 0.02 kg/kWh, "
          f"fuel {best.fuel_kg * 1000:.1f} g")
    print("  fixed sizes [kWh: g]: " + ", ".join(f"{r.capacity_kwh:.1f}: {r.fuel_kg * 1000:.1f}"
                                                 for r in sweep))

    # ------------------------------------------------------------ MPC
    class Rebuilt(MpcQp):
        """Baseline: the same QP, set up from scratch each step (no update, no warm start)."""

        def step(self, obs):
            import osqp
            self.solver = osqp.OSQP()
            self.solver.setup(self.P, self.q, self.A, self.l, self.u, verbose=False,
                              warm_starting=False, polishing=False, eps_abs=self.tolerance,
                              eps_rel=self.tolerance, max_iter=self.max_iter)
            return super().step(obs)

    duration = float(nedc.duration_s)
    rows = []
    for label, sup in (("OSQP MPC, preview", MpcQp()), ("OSQP MPC, causal",
                                                        MpcQp(predictor="causal")),
                       ("baseline: set up every step", Rebuilt())):
        run(plant, sup, 0.45, loop="python")
        wall, res = median_time(lambda: run(plant, sup, 0.45, loop="python"), reps)
        rows.append((label, wall, res, sup.failures))
    try:
        import ems.strategies.mpc  # noqa: F401  the IPOPT MPC (another module), if present
        from ems.strategies import REGISTRY
        ipopt = REGISTRY["mpc"]()
        t0 = time.perf_counter()
        res = run(plant, ipopt, 0.45, loop="python")
        rows.append(("IPOPT MPC (ems.strategies.mpc)", time.perf_counter() - t0, res, 0))
    except (ImportError, KeyError):
        print("IPOPT MPC: ems.strategies.mpc not present in this tree")
    base = rows[2][1]
    print("MPC on NEDC, H = 20 s:")
    for label, wall, res, fails in rows:
        dp_same = solve(vehicle, nedc, plant=plant, final_soc=res.kpis["final_soc"],
                        final_tolerance=1e-4)
        gap = fuel_kg(res) / fuel_kg(dp_same.result) - 1
        print(f"  {label:32s}: {wall * 1e3:8.1f} ms, {wall / plant.demand.n_steps * 1e3:.3f} "
              f"ms/step, RTF {duration / wall:7.0f} (target >= 2000), "
              f"{res.kpis['fuel_l_per_100km']:.3f} L/100km, final SOC "
              f"{res.kpis['final_soc']:.4f}, gap to DP at equal SOC {100 * gap:+.2f} %, "
              f"failures {fails}, {base / wall:.1f} x the baseline")
    return 0


if __name__ == "__main__":
    sys.exit(main())
