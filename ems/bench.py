"""The strategy benchmark: vehicles x cycles x strategies, against the DP bound.

For every (vehicle, cycle) the plant is built once; every applicable
supervisor runs on it (ECMS with its equivalence factor tuned to be charge
sustaining on that cycle), and, where the SOC-only DP applies, the DP bound
is solved charge-sustaining and re-solved at each strategy's own final SOC,
so that the gap compares equal final states of charge. A vehicle that
cannot follow a cycle is reported with the reason and the rest goes on.

SOC correction (column ``fuel_corrected``): the strategy's consumption plus
the fuel it would take to restore its final SOC to the initial one, at the
APU's best efficiency from fuel to the battery's chemical energy
(integral of U_oc dQ between the two SOCs). The DP gap column does not need
the correction (the DP is re-solved at the strategy's final SOC).

Beside the DP bound, each (vehicle, cycle) gets the convex full-cycle bound
(:mod:`ems.convex`, charge sustaining), also for the fuel-cell vehicles the
SOC-only DP does not cover; ``mpc_qp`` is the OSQP MPC.
"""

from __future__ import annotations

import csv
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ems.errors import EmsInputError
from ems.kpis import consumption, fuel_kpis, fuel_mass_kg, soc_correction, unit_named
from ems.workers import pool_context

DEFAULT_MATRIX = {
    "series_phev": ("NEDC", "WLTC3b", "FTP75", "HWFET"),
    "microcab_h2ev": ("8xUDC", "ARTEMIS_URBAN"),
    "han_agv": ("AGV",),
    "parallel_p2": ("NEDC", "WLTC3b", "UDDS"),
}
#: Longest cycle [steps] on which the two-state DP is re-solved at each strategy's final SOC
#: (all default cycles; the AGV's 2268 steps have 18 distinct demands, so its solve runs
#: plant steps on 18 stages only; a cycle without repeated demands and with the step-up
#: bypass takes about 4 ms a step on two cores).
TWO_STATE_GAP_MAX_STEPS = 4000
DEFAULT_STRATEGIES = ("thermostatic", "soc_band", "power_follower", "ecms", "aecms",
                      "fixed_power", "microcab", "load_follower", "mpc", "mpc_causal", "mpc_qp")

COLUMNS = (
    ("vehicle", "vehicle", "{}"),
    ("cycle", "cycle", "{}"),
    ("strategy", "strategy", "{}"),
    ("consumption", "fuel", "{:.3f}"),
    ("unit", "unit", "{}"),
    ("final_soc", "final SOC [-]", "{:.4f}"),
    ("consumption_corrected", "SOC-corr. fuel", "{:.3f}"),
    ("apu_on_fraction", "APU on [-]", "{:.3f}"),
    ("apu_starts", "starts", "{}"),
    ("dp_at_final_soc", "DP same SOC", "{:.3f}"),
    ("gap_text", "gap to DP [%]", "{}"),
    ("wall_time_s", "wall [s]", "{:.3f}"),
    ("status", "status", "{}"),
)


#: Columns of the CSV file: the consumption figures named with their unit.
FILE_COLUMNS = ("vehicle", "cycle", "strategy", "fuel_l_per_100km", "h2_g_per_km", "final_soc",
                "fuel_corrected_l_per_100km", "h2_corrected_g_per_km", "apu_on_fraction",
                "apu_starts", "dp_at_final_soc_l_per_100km", "dp_at_final_soc_h2_g_per_km",
                "gap_percent", "grid_error_percent", "wall_time_s", "status")
def _warm_up(strategies):
    """Compile (or load) the loops once, so that wall times exclude JIT warm-up."""
    from ems.cycles import DriveCycle
    from ems.simulate import simulate
    from ems.strategies import REGISTRY
    tiny = DriveCycle("warm-up", np.arange(4.0), np.array([0.0, 1.0, 2.0, 0.0]))
    for vehicle in ("series_phev", "han_agv"):
        for name in strategies:
            cls = REGISTRY.get(name)
            if cls is not None and ("series" if vehicle == "series_phev" else "fuel_cell") in \
                    getattr(cls, "applies_to", ()):
                try:
                    simulate(vehicle, tiny, name)
                except Exception:  # the warm-up must never stop the benchmark
                    pass


def table_rows(rows) -> list[dict]:
    """Rows for the table: the gap as text with its grid-error band (see
    :func:`ems.dp.gap.gap_text`), so no gap inside the band reads as a plain number."""
    from ems.dp.gap import gap_text
    out = []
    for r in rows:
        r = dict(r)
        if r.get("gap_percent") is not None:
            band = r.get("grid_error_percent")
            r["gap_text"] = (f"{r['gap_percent']:+.1f}" if band is None or r["strategy"]
                             .startswith("DP bound") else gap_text(r["gap_percent"], band))
        out.append(r)
    return out


def run_pair(vehicle_name, cycle_name, strategies, initial_soc=None, nx=None, nu=None):
    """All rows of one (vehicle, cycle): strategies, then the DP bound."""
    from ems import cycles
    from ems.dp import solve, solve_general
    from ems.dp.gap import DEFAULT_NU, DEFAULT_NX, GAP_TOLERANCE, grid_error_percent
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run
    from ems.strategies import REGISTRY, get_strategy
    from ems.tuning import tune_equivalence_factor

    if load_vehicle(vehicle_name).kind == "parallel":  # its own plant, strategies and DP
        from ems.bench_parallel import run_pair_parallel
        return run_pair_parallel(load_vehicle(vehicle_name), cycle_name, strategies,
                                 initial_soc, nx, nu)
    nx = DEFAULT_NX if nx is None else nx
    nu = DEFAULT_NU if nu is None else nu
    vehicle = load_vehicle(vehicle_name)
    cycle = cycles.load(cycle_name)
    base = {"vehicle": vehicle.name, "cycle": cycle.name}
    plant = build_plant(vehicle, cycle)
    if plant.demand.infeasible.any():
        return [{**base, "strategy": "-", "status": "infeasible: "
                 + plant.demand.first_infeasible()}]
    soc0 = vehicle.initial_soc if initial_soc is None else initial_soc
    dp_ok = vehicle.kind == "series" and vehicle.battery.level == "rint"
    # Otherwise (Thevenin battery, step-up bypass): the two-state DP, SOC x RC voltage.
    two_state = not dp_ok and vehicle.has_apu and vehicle.battery.level == "thevenin"
    # One two-state solve per strategy (its gap at equal final SOC) only on cycles up to
    # TWO_STATE_GAP_MAX_STEPS steps (at most about 16 s each); longer ones get the
    # charge-sustaining row alone. A size rule, not a time one: the table stays reproducible.
    per_strategy_dp = dp_ok or (two_state and plant.demand.n_steps <= TWO_STATE_GAP_MAX_STEPS)
    band = grid_error_percent(not dp_ok, nx, nu)

    solved = {}

    def bound(final_soc, tolerance):
        # One solve per (final SOC, tolerance) of this vehicle x cycle: strategies
        # that end at the same SOC (and the charge-sustaining row) share it.
        key = (float(final_soc) if not isinstance(final_soc, str) else final_soc,
               float(tolerance))
        if key not in solved:
            if dp_ok:
                solved[key] = solve(vehicle, cycle, nx=nx, nu=nu, final_soc=final_soc,
                                    initial_soc=soc0, final_tolerance=tolerance, plant=plant)
            else:
                solved[key] = solve_general(vehicle, cycle, final_soc=final_soc,
                                            initial_soc=soc0, final_tolerance=tolerance)
        return solved[key]
    _warm_up(strategies)
    rows = []
    for name in strategies:
        cls = REGISTRY[name]
        if vehicle.kind not in getattr(cls, "applies_to", ()):
            continue
        params = {}
        t0 = time.perf_counter()
        try:
            if name == "ecms":
                # Tuned without the SOC penalty, and run as tuned.
                tuned = tune_equivalence_factor(vehicle, cycle, initial_soc=soc0)
                params = {"equivalence_factor": tuned["equivalence_factor"],
                          "penalty_gain": 0.0}
            if name == "aecms":
                params = {"equivalence_factor": tune_equivalence_factor(
                    vehicle, cycle, initial_soc=soc0)["equivalence_factor"]}
            t0 = time.perf_counter()
            result = run(plant, get_strategy(name, **params), soc0)
        except EmsInputError as exc:
            rows.append({**base, "strategy": name, "status": f"error: {exc}"})
            continue
        wall = time.perf_counter() - t0
        k = result.kpis
        value, unit = consumption(vehicle, k)
        label = name + (f" (s={params['equivalence_factor']:.3f})" if params else "")
        row = {**base, "strategy": label,
               "consumption": value, "unit": unit, "final_soc": k["final_soc"],
               "consumption_corrected": value + soc_correction(vehicle, k, plant=plant),
               "apu_on_fraction": k["apu_on_fraction"], "apu_starts": k["apu_starts"],
               "wall_time_s": wall, "status": "ok" if result.feasible else
               "infeasible: " + k["first_infeasible"]}
        if k.get("mpc_solver_failures"):
            row["status"] += f" ({k['mpc_solver_failures']} MPC solver failures, fallback moves)"
        if per_strategy_dp and result.feasible and fuel_mass_kg(result.kpis) == 0.0:
            # Battery only: no fuel is the floor, there is no gap to measure (a DP
            # re-solve would only show its own absolute grid error as -100 %).
            row["gap_percent"] = 0.0
            row["status"] += "; no fuel used: at the zero-fuel floor"
        elif two_state and result.feasible and not per_strategy_dp:
            row["status"] += (f"; no gap: the two-state DP is re-solved per strategy only on "
                              f"cycles up to {TWO_STATE_GAP_MAX_STEPS} steps (see the DP row)")
        elif per_strategy_dp and result.feasible:
            try:
                dp = bound(k["final_soc"], GAP_TOLERANCE)
                row["dp_at_final_soc"] = consumption(vehicle, dp.kpis)[0]
                d_kg = fuel_mass_kg(dp.result.kpis)
                row["gap_percent"] = (100 * (fuel_mass_kg(result.kpis) / d_kg - 1) if d_kg > 0
                                      else None)
                row["grid_error_percent"] = band
            except EmsInputError as exc:
                row["status"] += f"; no DP at this final SOC: {exc}"
        rows.append(row)
    if dp_ok or two_state:
        t0 = time.perf_counter()
        try:
            from ems.dp.solver import FINAL_TOLERANCE
            dp = bound("initial", FINAL_TOLERANCE)
            k = dp.kpis
            value, unit = consumption(vehicle, k)
            grid = "x".join(str(g) for g in dp.grid)
            label = f"DP bound ({grid})" if dp_ok else f"DP bound, SOC x RC voltage ({grid})"
            rows.append({**base, "strategy": label, "consumption": value,
                         "unit": unit, "final_soc": k["final_soc"],
                         "consumption_corrected": value + soc_correction(vehicle, k, plant=plant),
                         "apu_on_fraction": k["apu_on_fraction"],
                         "apu_starts": k["apu_starts"], "dp_at_final_soc": value,
                         "gap_percent": 0.0, "wall_time_s": time.perf_counter() - t0,
                         "status": "ok", "_soc": dp.result.soc.tolist()})
        except EmsInputError as exc:
            rows.append({**base, "strategy": "DP bound", "status": f"error: {exc}"})
    rows.append(_convex_row(base, vehicle, plant, soc0, rows))
    if not (dp_ok or two_state):
        rows.append({**base, "strategy": "DP bound", "status": "not computed: the DP needs an "
                     "APU and an internal-resistance or Thevenin battery; this vehicle's "
                     f"battery is '{vehicle.battery.level}'"})
    return rows


def _convex_row(base, vehicle, plant, soc0, rows):
    """The convex full-cycle bound (ems.convex), charge sustaining, beside the DP bound."""
    from ems.convex import solve_convex
    t0 = time.perf_counter()
    try:
        sol = solve_convex(vehicle, None, plant=plant, initial_soc=soc0)
    except EmsInputError as exc:
        return {**base, "strategy": "convex bound", "status": f"error: {exc}"}
    km = plant.demand.distance_m / 1000.0
    value, unit = consumption(vehicle, fuel_kpis(vehicle, sol.fuel_kg, km))
    dp = next((r for r in rows if r["strategy"].startswith("DP bound")), None)
    vs_dp = f" {100 * (value / dp['consumption'] - 1):+.1f} % vs DP" if dp else ""
    on = float(np.dot(sol.apu_power_w > 1.0, plant.demand.dt_s) / np.sum(plant.demand.dt_s))
    cert = sol.certificate
    return {**base, "strategy": "convex bound (hull, R fit)", "consumption": value, "unit": unit,
            "final_soc": float(sol.soc[-1]), "consumption_corrected": value,
            "apu_on_fraction": on, "apu_starts": "-",
            "dp_at_final_soc": dp["consumption"] if dp else None,
            "wall_time_s": time.perf_counter() - t0,
            # Not a strategy: no gap column (it is below the DP by construction).
            "status": f"ok: lower bound{vs_dp}, {cert['solver']} {cert['status']}, duality gap "
                      f"{cert['duality_gap']:.0e}"}


def _compile_dp_kernels():
    """Compile (or load) the DP kernels on a tiny problem of each kind."""
    from ems.cycles import DriveCycle
    from ems.dp import solve, solve_general
    tiny = DriveCycle("warm-up", np.arange(4.0), np.array([0.0, 1.0, 2.0, 0.0]))
    try:
        solve("series_phev", tiny, nx=11, nu=3, final_soc="free")
        solve_general("microcab_h2ev", tiny, nx=5, ny=3, nu=3, final_soc="free")
    except EmsInputError:  # the warm-up must never stop the benchmark
        pass


def _check_matrix(pairs, nx, nu, max_memory_bytes):
    """Every vehicle, cycle and grid checked before the first pair runs."""
    from ems import cycles
    from ems.dp.gap import DEFAULT_NU, DEFAULT_NX, needs_two_states
    from ems.dp.solver import check_grid
    from ems.presets import load_vehicle
    soc_only = 0
    for v, c in pairs:
        vehicle = load_vehicle(v)
        cycle = cycles.load(c)
        if vehicle.kind == "series" and vehicle.battery.level == "rint":
            soc_only += 1
            check_grid(cycle.n_samples - 1, DEFAULT_NX if nx is None else nx,
                       DEFAULT_NU if nu is None else nu, max_memory_bytes)
        elif (nx is not None or nu is not None) and needs_two_states(vehicle):
            print(f"note: --nx/--nu set the SOC-only DP; {vehicle.name} gets the two-state DP "
                  "with its own grid", file=sys.stderr)
    if (nx is not None or nu is not None) and not soc_only:
        raise EmsInputError("--nx/--nu set the SOC-only DP's grid, and no vehicle here uses it "
                            "(the two-state DP keeps its own grid): drop them", parameter="--nx")


def run_benchmark(matrix=None, strategies=DEFAULT_STRATEGIES, *, initial_soc=None, jobs=1,
                  nx=None, nu=None, progress=True, out=None, resume=False,
                  max_memory_bytes=None):
    """Rows of the benchmark, in a fixed order (reproducible whatever ``jobs`` is).

    Parameters
    ----------
    out : path-like, optional
        Output folder: each finished (vehicle, cycle) pair's rows are
        appended to ``out/rows.jsonl`` as soon as they are done
        (:class:`ems.runlog.RowLog`), so an interrupted run keeps them.
    resume : bool
        Skip the pairs already in ``out/rows.jsonl`` (same inputs only).
    max_memory_bytes : float, optional
        DP grid memory limit (default :data:`ems.limits.DP_MEMORY_BYTES`).
    """
    from ems.runlog import RowLog, run_in_pool
    from ems.strategies import REGISTRY
    matrix = DEFAULT_MATRIX if matrix is None else matrix
    unknown = [s for s in strategies if s not in REGISTRY]
    if unknown:
        raise EmsInputError(f"unknown strategies {', '.join(unknown)}; available: "
                            f"{', '.join(sorted(REGISTRY))}", parameter="--strategies")
    if int(jobs) < 1:
        raise EmsInputError(f"jobs must be >= 1, got {jobs}", parameter="--jobs")
    pairs = [(v, c) for v, cs in matrix.items() for c in cs]
    _check_matrix(pairs, nx, nu, max_memory_bytes)
    log = None
    if out is not None:
        log = RowLog(out, "bench", {"pairs": pairs, "strategies": list(strategies),
                                    "initial_soc": initial_soc, "nx": nx, "nu": nu},
                     resume=resume)
    key = (lambda i: f"{pairs[i][0]}|{pairs[i][1]}")
    results = [None] * len(pairs)
    if log is not None:
        for i in range(len(pairs)):
            if key(i) in log.done:
                results[i] = log.done[key(i)]
        if any(r is not None for r in results):  # said even with --json (on stderr)
            print(f"resuming: {sum(r is not None for r in results)} of {len(pairs)} pairs "
                  f"kept from {log.path}", file=sys.stderr)
    todo = [i for i in range(len(pairs)) if results[i] is None]
    done = len(pairs) - len(todo)

    def finish(i, rows):
        nonlocal done
        results[i] = rows
        if log is not None:
            log.add(key(i), rows)
        done += 1
        if progress:
            v, c = pairs[i]
            print(f"[{done}/{len(pairs)}] {v} on {c}", file=sys.stderr, flush=True)

    try:
        if jobs > 1 and len(todo) > 1:
            # Compile the parallel DP kernels first, in one worker: workers compiling
            # the same parallel function at once can write mismatched cache files
            # (numba issue #10128, a segfault); afterwards they only load them.
            with ProcessPoolExecutor(max_workers=1, mp_context=pool_context()) as pool:
                pool.submit(_compile_dp_kernels).result()
            run_in_pool(run_pair, [(*pair, strategies, initial_soc, nx, nu) for pair in pairs],
                        todo, jobs, finish)
        else:
            for i in todo:
                finish(i, run_pair(*pairs[i], strategies, initial_soc, nx, nu))
    except BaseException:  # Ctrl-C or a crash: say where the finished pairs are
        if log is not None:
            log.interrupted(len(pairs), "(vehicle, cycle) pairs")
        raise
    if log is not None:
        log.close("rows complete; tables and plots not written yet")
    return [row for rows in results for row in rows]


def write_outputs(rows, folder) -> list[Path]:
    """CSV, JSON, Markdown and plots of the benchmark into ``folder``, each written atomically.

    Existing files are announced before they are replaced; the folder's
    ``manifest.json`` lists this run's files (and ``rows.jsonl``, the rows
    as they finished), so a file from an earlier run can never pass for one
    of this run's.
    """
    from ems import io_safety
    from ems.tables import format_table
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    named = [unit_named(r) for r in rows]
    io_safety.announce_overwrite([folder / n for n in ("results.csv", "results.json",
                                                        "results.md")])
    out = []
    with io_safety.atomic_path(folder / "results.csv") as tmp:
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=FILE_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(io_safety.json_safe(named))
    out.append(folder / "results.csv")
    io_safety.atomic_write_text(folder / "results.json", io_safety.dumps(named))
    out.append(folder / "results.json")
    md = ["# ems benchmark", "", "Consumption in the unit column; SOC-corrected: the fuel that "
          "restores the initial SOC at the APU's best efficiency is added; gap: against the DP "
          "bound re-solved at the strategy's own final SOC, with the DP's grid-error band "
          "(a gap inside it cannot be told from zero).", "", "```",
          format_table(table_rows(public), COLUMNS), "```", ""]
    io_safety.atomic_write_text(folder / "results.md", "\n".join(md))
    out.append(folder / "results.md")
    out += _plots(rows, folder)
    io_safety.complete_manifest(folder, out, command="bench")
    return out


def _plots(rows, folder):
    from ems import io_safety
    from ems.plotting import plot_gap_to_dp, plot_soc_traces, save_figure
    paths = []
    gaps = [r for r in rows if r.get("gap_percent") is not None and not
            r["strategy"].startswith(("DP", "convex"))]
    if gaps:
        io_safety.announce_overwrite([folder / "gap_to_dp.png"])
        paths.append(save_figure(plot_gap_to_dp(rows), folder / "gap_to_dp.png"))
    dp_rows = [r for r in rows if "_soc" in r]
    if dp_rows:
        first = dp_rows[0]
        from ems import cycles as cyc_lib
        from ems.powertrains import build_plant
        from ems.presets import load_vehicle
        from ems.simulate import run
        from ems.strategies import get_strategy
        vehicle = load_vehicle(first["vehicle"])
        cycle = cyc_lib.load(first["cycle"])
        plant = build_plant(vehicle, cycle)
        traces = [("DP optimum", cycle.time_s, first["_soc"])]
        for r in rows:
            if (r["vehicle"], r["cycle"]) == (first["vehicle"], first["cycle"]) and \
                    r.get("status", "").startswith("ok") and \
                    not r["strategy"].startswith(("DP", "convex")):
                name = r["strategy"].split(" ")[0]
                params = {}
                if "(s=" in r["strategy"]:
                    params["equivalence_factor"] = float(r["strategy"].split("s=")[1][:-1])
                    if name == "ecms":
                        params["penalty_gain"] = 0.0
                res = run(plant, get_strategy(name, **params), vehicle.initial_soc)
                traces.append((name, res.time_s, res.soc))
        fig = plot_soc_traces(traces, title=f"{first['vehicle']} on {first['cycle']}")
        name = folder / f"soc_{first['vehicle']}_{first['cycle']}.png"
        io_safety.announce_overwrite([name])
        paths.append(save_figure(fig, name))
    return paths
