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
    "power_split": ("UDDS", "HWFET"),
}
#: Longest cycle [steps] on which the two-state DP is re-solved at each strategy's final SOC
#: (all default cycles; the AGV's 2268 steps have 18 distinct demands, so its solve runs
#: plant steps on 18 stages only; a cycle without repeated demands and with the step-up
#: bypass takes about 4 ms a step on two cores).
TWO_STATE_GAP_MAX_STEPS = 4000
DEFAULT_STRATEGIES = ("thermostatic", "soc_band", "power_follower", "ecms", "aecms",
                      "fixed_power", "microcab", "load_follower", "mpc", "mpc_causal", "mpc_qp")

#: Registry-like names of the two bound rows (their ``label`` says more).
DP_BOUND = "dp_bound"
CONVEX_BOUND = "convex_bound"

COLUMNS = (
    ("vehicle", "vehicle", "{}"),
    ("cycle", "cycle", "{}"),
    ("label", "strategy", "{}"),
    ("consumption", "fuel", "{:.3f}"),
    ("unit", "unit", "{}"),
    ("final_soc", "final SOC [-]", "{:.4f}"),
    ("consumption_corrected", "SOC-corr. fuel", "{:.3f}"),
    ("apu_on_fraction", "APU on [-]", "{:.3f}"),
    ("apu_starts", "starts", "{}"),
    ("battery_capacity_loss_percent", "capacity loss [%]", "{:.2e}"),
    ("objective_kg", "objective [kg]", "{:.4f}"),
    ("dp_at_final_soc", "DP same SOC", "{:.3f}"),
    ("gap_text", "gap to DP [%]", "{}"),
    ("wall_time_s", "wall [s]", "{:.3f}"),
    ("status", "status", "{}"),
)


#: Columns of the CSV and Parquet files (tidy: ``strategy`` is the registry name, or
#: ``dp_bound`` / ``convex_bound``; ``label`` the table's text; each setting its own column;
#: consumption figures named with their unit; a missing number is empty, never ``-``).
FILE_COLUMNS = ("vehicle", "cycle", "strategy", "label", "equivalence_factor", "penalty_gain",
                "dp_grid", "fuel_l_per_100km", "h2_g_per_km", "final_soc",
                "fuel_corrected_l_per_100km", "h2_corrected_g_per_km", "apu_on_fraction",
                "apu_starts", "battery_capacity_loss_percent", "objective_kg",
                "dp_at_final_soc_l_per_100km", "dp_at_final_soc_h2_g_per_km",
                "gap_percent", "grid_error_percent", "wall_time_s", "status")


def _is_bound(row) -> bool:
    return row.get("strategy") in (DP_BOUND, CONVEX_BOUND)



def _vehicle(name, changes=None):
    """The preset or TOML ``name`` with ``changes`` (``section.field`` -> value) applied."""
    from ems.presets import load_vehicle, with_changes
    vehicle = load_vehicle(name)
    return with_changes(vehicle, **changes) if changes else vehicle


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
            r["gap_text"] = (f"{r['gap_percent']:+.1f}" if band is None or
                             r.get("strategy") == DP_BOUND else gap_text(r["gap_percent"], band))
        out.append(r)
    return out


def run_pair(vehicle_name, cycle_name, strategies, initial_soc=None, nx=None, nu=None,
             vehicle_changes=None, objective=None):
    """All rows of one (vehicle, cycle): strategies, then the DP bound.

    ``vehicle_changes``: ``{"section.field": value}`` applied to the vehicle
    (:func:`ems.presets.with_changes`, ``ems bench --set``). ``objective``
    (:func:`ems.objective.parse_objective`): with an ageing weight w > 0,
    ECMS/A-ECMS and the SOC-only DP minimise fuel + w x ageing, every row
    reports that objective [kg] and the gap is on it.
    """
    from ems.objective import objective_kg, parse_objective
    from ems import cycles
    from ems.dp import solve, solve_general
    from ems.dp.gap import DEFAULT_NU, DEFAULT_NX, GAP_TOLERANCE, grid_error_percent
    from ems.powertrains import build_plant
    from ems.simulate import run
    from ems.strategies import REGISTRY, get_strategy
    from ems.strategies.parameters import declared
    from ems.tuning import tune_equivalence_factor

    vehicle = _vehicle(vehicle_name, vehicle_changes)
    if vehicle.kind in ("parallel", "power_split"):  # their own plants, strategies and DP
        from ems.bench_parallel import run_pair_parallel
        return run_pair_parallel(vehicle, cycle_name, strategies, initial_soc, nx, nu,
                                 dp_bound=DP_BOUND,
                                 ageing_weight=parse_objective(objective).ageing_weight)
    nx = DEFAULT_NX if nx is None else nx
    nu = DEFAULT_NU if nu is None else nu
    cycle = cycles.load(cycle_name)
    base = {"vehicle": vehicle.name, "cycle": cycle.name}
    plant = build_plant(vehicle, cycle)
    if plant.demand.infeasible.any():
        return [{**base, "strategy": None, "label": "(the vehicle cannot follow the cycle)",
                 "status": "infeasible: " + plant.demand.first_infeasible()}]
    soc0 = vehicle.initial_soc if initial_soc is None else initial_soc
    dp_ok = vehicle.kind == "series" and vehicle.battery.level == "rint"
    # Otherwise (Thevenin battery, step-up bypass): the two-state DP, SOC x RC voltage.
    two_state = not dp_ok and vehicle.has_apu and vehicle.battery.level == "thevenin"
    # One two-state solve per strategy (its gap at equal final SOC) only on cycles up to
    # TWO_STATE_GAP_MAX_STEPS steps (at most about 16 s each); longer ones get the
    # charge-sustaining row alone. A size rule, not a time one: the table stays reproducible.
    per_strategy_dp = dp_ok or (two_state and plant.demand.n_steps <= TWO_STATE_GAP_MAX_STEPS)
    band = grid_error_percent(not dp_ok, nx, nu)
    w = parse_objective(objective).ageing_weight
    # The stack's starts and load changes are in J; only the two-state DP has the APU
    # level as a state to price them (ems.dp.general, fuel_cell_events). The SOC-only DP
    # of a fuel-cell vehicle is no bound of J, so no gap is shown there.
    no_bound_of_j = w > 0.0 and vehicle.fuel_cell is not None and not two_state
    per_strategy_dp = per_strategy_dp and not no_bound_of_j

    solved = {}

    def bound(final_soc, tolerance):
        # One solve per (final SOC, tolerance) of this vehicle x cycle: strategies
        # that end at the same SOC (and the charge-sustaining row) share it.
        key = (float(final_soc) if not isinstance(final_soc, str) else final_soc,
               float(tolerance))
        if key not in solved:
            if dp_ok:
                solved[key] = solve(vehicle, cycle, nx=nx, nu=nu, final_soc=final_soc,
                                    initial_soc=soc0, final_tolerance=tolerance, plant=plant,
                                    ageing_weight=w)
            else:
                solved[key] = solve_general(vehicle, cycle, final_soc=final_soc,
                                            initial_soc=soc0, final_tolerance=tolerance,
                                            ageing_weight=w)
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
            # Every strategy that declares an ageing weight (ECMS, A-ECMS, the MPCs) gets J's.
            extra = ({"ageing_weight": w} if w > 0.0 and any(
                p.name == "ageing_weight" for p in declared(cls)) else {})
            t0 = time.perf_counter()
            result = run(plant, get_strategy(name, **params, **extra), soc0)
        except EmsInputError as exc:
            rows.append({**base, "strategy": name, "label": name, "status": f"error: {exc}"})
            continue
        wall = time.perf_counter() - t0
        k = result.kpis
        value, unit = consumption(vehicle, k)
        label = name + (f" (s={params['equivalence_factor']:.3f})" if params else "")
        row = {**base, "strategy": name, "label": label, **params,
               "consumption": value, "unit": unit, "final_soc": k["final_soc"],
               "consumption_corrected": value + soc_correction(vehicle, k, plant=plant),
               "apu_on_fraction": k["apu_on_fraction"], "apu_starts": k["apu_starts"],
               "battery_capacity_loss_percent": k.get("battery_capacity_loss_percent"),
               "objective_kg": objective_kg(k, vehicle, w),
               "wall_time_s": wall, "status": "ok" if result.feasible else
               "infeasible: " + k["first_infeasible"]}
        if k.get("mpc_solver_failures"):
            row["status"] += f" ({k['mpc_solver_failures']} MPC solver failures, fallback moves)"
        if per_strategy_dp and result.feasible and fuel_mass_kg(result.kpis) == 0.0 \
                and w == 0.0:  # (with ageing in J, battery-only driving still has a gap)
            # Battery only: no fuel is the floor, there is no gap to measure (a DP
            # re-solve would only show its own absolute grid error as -100 %).
            row["gap_percent"] = 0.0
            row["status"] += "; no fuel used: at the zero-fuel floor"
        elif no_bound_of_j and result.feasible:
            row["status"] += ("; no gap on J: the DP does not price the stack's starts and "
                              "load changes")
        elif two_state and result.feasible and not per_strategy_dp:
            row["status"] += (f"; no gap: the two-state DP is re-solved per strategy only on "
                              f"cycles up to {TWO_STATE_GAP_MAX_STEPS} steps (see the DP row)")
        elif per_strategy_dp and result.feasible:
            try:
                dp = bound(k["final_soc"], GAP_TOLERANCE)
                row["dp_at_final_soc"] = consumption(vehicle, dp.kpis)[0]
                d_kg = objective_kg(dp.result.kpis, vehicle, w)
                row["gap_percent"] = (100 * (row["objective_kg"] / d_kg - 1) if d_kg > 0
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
            rows.append({**base, "strategy": DP_BOUND, "label": label, "dp_grid": grid,
                         "consumption": value,
                         "unit": unit, "final_soc": k["final_soc"],
                         "consumption_corrected": value + soc_correction(vehicle, k, plant=plant),
                         "apu_on_fraction": k["apu_on_fraction"],
                         "apu_starts": k["apu_starts"], "dp_at_final_soc": value,
                         "battery_capacity_loss_percent": k.get("battery_capacity_loss_percent"),
                         "objective_kg": objective_kg(k, vehicle, w),
                         "gap_percent": 0.0, "wall_time_s": time.perf_counter() - t0,
                         "status": "ok" if not no_bound_of_j else "ok; not a bound of J: the "
                         "DP prices fuel and battery ageing, not the stack's starts and load "
                         "changes (its run's are in J)",
                         "_soc": dp.result.soc.tolist()})
        except EmsInputError as exc:
            rows.append({**base, "strategy": DP_BOUND, "label": "DP bound",
                         "status": f"error: {exc}"})
    rows.append(_convex_row(base, vehicle, plant, soc0, rows, w))
    if not (dp_ok or two_state):
        rows.append({**base, "strategy": DP_BOUND, "label": "DP bound",
                     "status": "not computed: the DP needs an "
                     "APU and an internal-resistance or Thevenin battery; this vehicle's "
                     f"battery is '{vehicle.battery.level}'"})
    return rows


def _convex_row(base, vehicle, plant, soc0, rows, ageing_weight=0.0):
    """The convex full-cycle bound (ems.convex), charge sustaining, beside the DP bound."""
    from ems.convex import solve_convex
    t0 = time.perf_counter()
    try:
        # Its ageing epigraph is the battery's; the stack's events are not convex.
        priced = vehicle.kind == "series"
        sol = solve_convex(vehicle, None, plant=plant, initial_soc=soc0,
                           ageing_weight=ageing_weight if priced else 0.0)
    except EmsInputError as exc:
        return {**base, "strategy": CONVEX_BOUND, "label": "convex bound",
                "status": f"error: {exc}"}
    km = plant.demand.distance_m / 1000.0
    value, unit = consumption(vehicle, fuel_kpis(vehicle, sol.fuel_kg, km))
    dp = next((r for r in rows if r.get("strategy") == DP_BOUND and "consumption" in r), None)
    # (A DP at zero fuel, battery only, gives no ratio.)
    vs_dp = (f" {100 * (value / dp['consumption'] - 1):+.1f} % vs DP"
             if dp and dp["consumption"] > 0 else "")
    on = float(np.dot(sol.apu_power_w > 1.0, plant.demand.dt_s) / np.sum(plant.demand.dt_s))
    cert = sol.certificate
    return {**base, "strategy": CONVEX_BOUND, "label": "convex bound (hull, R fit)",
            "consumption": value, "unit": unit,
            "final_soc": float(sol.soc[-1]), "consumption_corrected": value,
            # A relaxed on/off: no start count (missing, not "-").
            "apu_on_fraction": on, "apu_starts": None,
            "objective_kg": sol.fuel_kg + sol.ageing_kg,
            "dp_at_final_soc": dp["consumption"] if dp else None,
            "wall_time_s": time.perf_counter() - t0,
            # Not a strategy: no gap column (it is below the DP by construction).
            "status": (f"ok: lower bound{vs_dp}" if priced or ageing_weight == 0.0 else
                       "ok: a lower bound of fuel only, not of J (no ageing in its program for "
                       "this vehicle)") + f", {cert['solver']} {cert['status']}, duality gap "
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


def _compile_loops(hybrids):
    """Compile (or load) the simulation loops beside the DP kernels: the P2 and power-split
    ones if ``hybrids``, then the series hybrids' and fuel-cell hybrids'."""
    from ems.precompile import hybrid_loops, series_loops
    try:
        if hybrids:
            hybrid_loops()
        series_loops()
    except EmsInputError:  # the warm-up must never stop the benchmark
        pass


def _check_matrix(pairs, nx, nu, max_memory_bytes, vehicle_changes=None):
    """Every vehicle, cycle and grid checked before the first pair runs."""
    from ems import cycles
    from ems.dp.gap import DEFAULT_NU, DEFAULT_NX, needs_two_states
    from ems.dp.solver import check_grid
    soc_only = 0
    for v, c in pairs:
        vehicle = _vehicle(v, vehicle_changes)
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
                  max_memory_bytes=None, vehicle_changes=None, objective=None):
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
    vehicle_changes : dict, optional
        ``{"section.field": value}`` for every vehicle (``ems bench --set``).
    progress : bool
        A line on stderr as each pair starts (one process) and ends, with the
        elapsed time and an ETA.
    objective : str or Objective, optional
        ``"fuel"`` (default) or ``"fuel+ageing:w=..."`` (:mod:`ems.objective`).
    """
    from ems.objective import parse_objective
    objective = parse_objective(objective).name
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
    changes = dict(vehicle_changes or {})
    _check_matrix(pairs, nx, nu, max_memory_bytes, changes)
    log = None
    if out is not None:
        inputs = {"pairs": pairs, "strategies": list(strategies), "initial_soc": initial_soc,
                  "nx": nx, "nu": nu}
        if changes:  # only when given: a run without --set resumes an older log
            inputs["vehicle_changes"] = changes
        if objective != "fuel":
            inputs["objective"] = objective
        log = RowLog(out, "bench", inputs, resume=resume)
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
    from ems.progress import Progress
    counter = Progress(len(pairs), "pairs", done=len(pairs) - len(todo), enabled=progress)

    def finish(i, rows):
        results[i] = rows
        if log is not None:
            log.add(key(i), rows)
        v, c = pairs[i]
        counter.advance(f"{v} on {c}")

    try:
        if jobs > 1 and len(todo) > 1:
            # Compile the parallel DP kernels first, in one worker: workers compiling
            # the same parallel function at once can write mismatched cache files
            # (numba issue #10128, a segfault); afterwards they only load them. The
            # simulation loops (no parallel kernel) compile beside it in a second
            # worker: on a cold cache the two take about as long.
            hybrids = any(_vehicle(pairs[i][0], changes).kind in ("parallel", "power_split")
                          for i in todo)
            with ProcessPoolExecutor(max_workers=2, mp_context=pool_context()) as pool:
                warm = [pool.submit(_compile_dp_kernels), pool.submit(_compile_loops, hybrids)]
                for future in warm:
                    future.result()
            run_in_pool(run_pair, [(*pair, strategies, initial_soc, nx, nu, changes, objective)
                                   for pair in pairs], todo, jobs, finish)
        else:
            for i in todo:
                counter.start(f"{pairs[i][0]} on {pairs[i][1]}")
                finish(i, run_pair(*pairs[i], strategies, initial_soc, nx, nu, changes,
                                   objective))
    except BaseException:  # Ctrl-C or a crash: say where the finished pairs are
        if log is not None:
            log.interrupted(len(pairs), "(vehicle, cycle) pairs")
        raise
    if log is not None:
        log.close("rows complete; tables and plots not written yet")
    return [row for rows in results for row in rows]


def write_outputs(rows, folder, *, dpi=None, vehicle_changes=None) -> list[Path]:
    """CSV, JSON, Parquet, Markdown and plots of the benchmark into ``folder``, atomically.

    Existing files are announced before they are replaced; the folder's
    ``manifest.json`` lists this run's files (and ``rows.jsonl``, the rows
    as they finished), so a file from an earlier run can never pass for one
    of this run's. ``results.parquet`` (the CSV's columns, typed) is written
    when pyarrow is installed; ``results.md`` is a Markdown pipe table.

    Parameters
    ----------
    dpi : int, optional
        Resolution of the plots (default :data:`ems.plotting.DEFAULT_DPI`).
    vehicle_changes : dict, optional
        The ``--set`` changes the rows were run with (the SOC plot re-runs them).
    """
    from ems import io_safety
    from ems.tables import format_markdown_table
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    named = [unit_named(r) for r in rows]
    io_safety.announce_overwrite([folder / n for n in ("results.csv", "results.json",
                                                        "results.parquet", "results.md")])
    out = []
    with io_safety.atomic_path(folder / "results.csv") as tmp:
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=FILE_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(io_safety.json_safe(named))
    out.append(folder / "results.csv")
    io_safety.atomic_write_text(folder / "results.json", io_safety.dumps(named))
    out.append(folder / "results.json")
    parquet = _write_parquet(named, folder / "results.parquet")
    if parquet:
        out.append(parquet)
    md = ["# ems benchmark", "", "Consumption in the unit column; SOC-corrected: the fuel that "
          "restores the initial SOC at the APU's best efficiency is added; gap: against the DP "
          "bound re-solved at the strategy's own final SOC, with the DP's grid-error band "
          "(a gap inside it cannot be told from zero).", "",
          format_markdown_table(table_rows(public), COLUMNS), ""]
    io_safety.atomic_write_text(folder / "results.md", "\n".join(md))
    out.append(folder / "results.md")
    out += _plots(rows, folder, dpi=dpi, vehicle_changes=vehicle_changes)
    io_safety.complete_manifest(folder, out, command="bench")
    return out


def _write_parquet(named_rows, path):
    """The CSV's columns as a typed Parquet table (missing numbers null); None without pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    from ems import io_safety
    safe = io_safety.json_safe(named_rows)
    columns = {}
    for name in FILE_COLUMNS:
        values = [r.get(name) for r in safe]
        numbers = [v for v in values if v is not None]
        if numbers and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           for v in numbers):
            # int and float mixed (apu_starts of a DP row is an int, a gap a float): float64.
            kind = pa.int64() if all(isinstance(v, int) for v in numbers) else pa.float64()
            columns[name] = pa.array(values, type=kind)
        else:
            columns[name] = pa.array([None if v is None else str(v) for v in values],
                                     type=pa.string())
    with io_safety.atomic_path(path) as tmp:
        pq.write_table(pa.table(columns), tmp)
    return Path(path)


def _plots(rows, folder, dpi=None, vehicle_changes=None):
    from ems import io_safety
    from ems.plotting import DEFAULT_DPI, plot_gap_to_dp, plot_soc_traces, save_figure
    dpi = DEFAULT_DPI if dpi is None else dpi
    paths = []
    gaps = [r for r in rows if r.get("gap_percent") is not None and not _is_bound(r)]
    if gaps:
        io_safety.announce_overwrite([folder / "gap_to_dp.png"])
        paths.append(save_figure(plot_gap_to_dp(rows), folder / "gap_to_dp.png", dpi=dpi))
    dp_rows = [r for r in rows if "_soc" in r]
    if dp_rows:
        first = dp_rows[0]
        from ems import cycles as cyc_lib
        from ems.powertrains import build_plant
        from ems.simulate import run
        from ems.strategies import get_strategy
        from ems.strategies.parameters import declared
        from ems.strategies import REGISTRY
        vehicle = _vehicle(first["vehicle"], vehicle_changes)
        cycle = cyc_lib.load(first["cycle"])
        plant = build_plant(vehicle, cycle)
        traces = [("DP optimum", cycle.time_s, first["_soc"])]
        for r in rows:
            if (r["vehicle"], r["cycle"]) == (first["vehicle"], first["cycle"]) and \
                    r.get("status", "").startswith("ok") and \
                    not _is_bound(r):
                name = r["strategy"]
                # The settings the row ran with are its own columns (tidy rows).
                known = {p.name for p in declared(REGISTRY[name])}
                params = {k: r[k] for k in known if r.get(k) is not None}
                res = run(plant, get_strategy(name, **params), vehicle.initial_soc)
                traces.append((name, res.time_s, res.soc))
        fig = plot_soc_traces(traces, title=f"{first['vehicle']} on {first['cycle']}")
        name = folder / f"soc_{first['vehicle']}_{first['cycle']}.png"
        io_safety.announce_overwrite([name])
        paths.append(save_figure(fig, name, dpi=dpi))
    return paths
