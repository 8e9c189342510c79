"""The ``ems`` command line.

Every command has ``--help``; every command that computes something prints a
table, or with ``--json`` the same fields as JSON (field names carry units;
never NaN or Infinity: ``null`` with a ``*_null_reason`` beside it).

:func:`main` is the one error boundary. Every failure ends with a one-line
message and a documented exit status, never a traceback (``--debug`` shows
it): 2 for bad input (a file, a parameter, a value, a limit refused), 1 for
the environment (a file-system, memory or network error), 130 on Ctrl-C; a
closed output pipe (``ems ... | head``) ends quietly. Output paths
(``--out``, ``--csv``, ``--plot``, ``-o``, ``--report``) are checked before
anything is computed, and the paths printed are the paths written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Sequence

from ems import io_safety
from ems.errors import (EXIT_ENVIRONMENT, EXIT_INPUT, EXIT_INTERRUPTED, EmsInputError)
from ems.arguments import check_soc, strategy_params
from ems.kpis import unit_named
from ems.tables import format_table

# Table columns: (JSON field, header with unit, format).
CYCLE_COLUMNS = (
    ("name", "cycle", "{}"),
    ("duration_s", "duration [s]", "{:.0f}"),
    ("distance_km", "distance [km]", "{:.3f}"),
    ("max_speed_kmh", "max speed [km/h]", "{:.1f}"),
    ("mean_speed_kmh", "mean speed [km/h]", "{:.1f}"),
)


def _emit(args, rows, columns, payload=None):
    if args.json:
        print(io_safety.dumps(payload if payload is not None else rows))
    else:
        print(format_table(rows, columns))


def _plot_path(args):
    """``--plot``, checked (format, folder) before computing; ``x`` becomes ``x.png``."""
    if getattr(args, "plot", None) is None:
        return None
    return io_safety.check_output_file(args.plot, "--plot", suffixes=io_safety.PLOT_SUFFIXES,
                                       default_suffix=".png")


def _write_plot(figure, path):
    """Save a returned Figure to the checked ``--plot`` path (atomically, overwrite announced)."""
    from ems.plotting import save_figure
    io_safety.announce_overwrite([path])
    return save_figure(figure, path)


# ----------------------------------------------------------------- commands
def cmd_cycles(args) -> int:
    from ems import cycles

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems cycles show' needs a cycle name or CSV path",
                                parameter="name")
        plot = _plot_path(args)
        cycle = cycles.load(args.name)
        info = cycle.summary()
        info["provenance"] = dict(cycle.provenance)
        info["phases"] = [{"phase": p, "start_s": a, "end_s": b} for p, a, b in cycle.phases()]
        if plot:
            from ems.plotting import plot_cycle
            _write_plot(plot_cycle(cycle), plot)
            info["plot"] = str(plot)
        if args.json:
            print(io_safety.dumps(info))
        else:
            print(format_table([info], CYCLE_COLUMNS))
            for key, value in cycle.provenance.items():
                print(f"{key}: {value}")
            for p in info["phases"]:
                print(f"phase {p['phase']}: {p['start_s']:.0f}-{p['end_s']:.0f} s")
            if plot:
                print(f"plot written to {plot}")
        return 0
    if args.name or args.plot is not None:
        raise EmsInputError("'ems cycles list' takes no name and no --plot; use 'ems cycles "
                            "show NAME'", parameter="name")
    rows = [cycles.load(name).summary() for name in cycles.available()]
    _emit(args, rows, CYCLE_COLUMNS)
    return 0


KPI_COLUMNS = (
    ("vehicle", "vehicle", "{}"),
    ("cycle", "cycle", "{}"),
    ("strategy", "strategy", "{}"),
    ("fuel_l_per_100km", "fuel [L/100km]", "{:.3f}"),
    ("h2_g_per_km", "H2 [g/km]", "{:.2f}"),
    ("battery_wh_per_km", "battery [Wh/km]", "{:.1f}"),
    ("final_soc", "final SOC [-]", "{:.4f}"),
    ("apu_on_fraction", "APU on [-]", "{:.3f}"),
    ("apu_starts", "APU starts", "{}"),
    ("feasible", "feasible", "{}"),
)


# The shared argument checks live in ems.arguments (the sub-commands' CLIs use them too).
_strategy_params = strategy_params
_check_soc = check_soc


def cmd_simulate(args) -> int:
    from ems.simulate import timed_simulate

    csv_path = (io_safety.check_output_file(args.csv, "--csv", suffixes=(".csv", ".txt"),
                                            default_suffix=".csv") if args.csv is not None
                else None)
    plot = _plot_path(args)
    _check_soc(args.initial_soc)
    result, wall = timed_simulate(args.vehicle, args.cycle, args.strategy,
                                  initial_soc=args.initial_soc, **_strategy_params(args))
    row = {"vehicle": result.vehicle, "cycle": result.cycle, "strategy": result.strategy,
           **dict(result.kpis), "wall_time_s": wall}
    if csv_path:
        from ems.report import write_timeseries_csv
        io_safety.announce_overwrite([csv_path])
        with io_safety.atomic_path(csv_path) as tmp:
            write_timeseries_csv(result, tmp)
    if plot:
        from ems.plotting import plot_result
        _write_plot(plot_result(result), plot)
    if args.json:
        print(io_safety.dumps(row))
    else:
        print(format_table([row], [c for c in KPI_COLUMNS if row.get(c[0]) is not None]))
        if not result.feasible:
            print(f"infeasible: {result.kpis['first_infeasible']}")
        for what, path in (("time series", csv_path), ("plot", plot)):
            if path:
                print(f"{what} written to {path}")
    return 0


DP_COLUMNS = (
    ("vehicle", "vehicle", "{}"),
    ("cycle", "cycle", "{}"),
    ("states", "states", "{}"),
    ("grid", "grid", "{}"),
    ("final_soc_target", "target", "{}"),
    ("bound_kg", "bound [kg]", "{:.5f}"),
    ("fuel_kg", "optimal run [kg]", "{:.5f}"),
    ("fuel_l_per_100km", "optimal run [L/100km]", "{:.4f}"),
    ("h2_g_per_km", "optimal run [g H2/km]", "{:.3f}"),
    ("final_soc", "final SOC [-]", "{:.4f}"),
    ("apu_on_fraction", "APU on [-]", "{:.3f}"),
    ("apu_starts", "starts", "{}"),
    ("runtime_s", "backward [s]", "{:.3f}"),
)
GAP_COLUMNS = (
    ("comparison", "comparison", "{}"),
    ("strategy_fuel", "strategy fuel", "{:.4f}"),
    ("strategy_final_soc", "strategy final SOC", "{:.4f}"),
    ("strategy_fuel_soc_corrected", "SOC-corrected to DP", "{:.4f}"),
    ("dp_fuel", "DP fuel", "{:.4f}"),
    ("dp_final_soc", "DP final SOC", "{:.4f}"),
    ("gap_text", "gap [%]", "{}"),
)


def _final_soc_arg(text):
    if text in ("initial", "free"):
        return text
    try:
        return float(text)
    except ValueError:
        raise EmsInputError(f"--final-soc must be initial, free or a number, got {text!r}",
                            parameter="--final-soc") from None


def _max_memory(args):
    gb = getattr(args, "max_memory_gb", None)
    if gb is None:
        return None
    if not gb > 0:
        raise EmsInputError(f"must be > 0, got {gb}", parameter="--max-memory-gb")
    return gb * 1024 ** 3


def cmd_dp(args) -> int:
    from ems.dp.gap import (fuel_kg, gap_text, gap_to_optimum, grid_convergence,
                            grid_error_percent, needs_two_states, solve_bound)
    from ems.kpis import soc_corrected_consumption
    from ems.presets import load_vehicle

    plot = _plot_path(args)
    _check_soc(args.initial_soc)
    final_soc = _final_soc_arg(args.final_soc)
    vehicle = load_vehicle(args.vehicle)
    two_state = needs_two_states(vehicle)
    memory = _max_memory(args)
    if args.convergence:
        if two_state:
            raise EmsInputError(f"--convergence studies the SOC-only DP; vehicle "
                                f"'{vehicle.name}' needs the two-state DP",
                                parameter="--convergence")
        for flag, value in (("--nx", args.nx), ("--nu", args.nu), ("--compare", args.compare),
                            ("--plot", args.plot), ("--start-cost-g", args.start_cost_g)):
            if value is not None:
                raise EmsInputError(f"--convergence runs its own grids and plots nothing; "
                                    f"drop {flag}", parameter=flag)
        conv = grid_convergence(vehicle, args.cycle, final_soc=final_soc,
                                initial_soc=args.initial_soc)
        if args.json:
            print(io_safety.dumps(conv))
        else:
            print(format_table([{**r, "error_percent": 100 * r["error_vs_extrapolated"]}
                                for r in conv["rows"]],
                               (("nx", "Nx", "{}"), ("nu", "Nu", "{}"),
                                ("bound_kg", "bound [kg]", "{:.6f}"),
                                ("fuel_kg", "forward fuel [kg]", "{:.6f}"),
                                ("error_percent", "vs extrapolated [%]", "{:+.3f}"),
                                ("runtime_s", "backward [s]", "{:.3f}"))))
            print(f"extrapolated bound: {conv['extrapolated_kg']:.6f} kg (observed order "
                  f"{conv['order']:.2f})")
        return 0
    if args.start_cost_g is not None and not args.start_cost_g >= 0:
        raise EmsInputError(f"--start-cost-g must be >= 0, got {args.start_cost_g}",
                            parameter="--start-cost-g")
    if args.compare:
        from ems.strategies import get_strategy
        get_strategy(args.compare)  # an unknown name fails before the solve
    start = None if args.start_cost_g is None else args.start_cost_g / 1000.0
    extra = {} if memory is None else {"max_memory_bytes": memory}
    sol = solve_bound(vehicle, args.cycle, nx=args.nx, nu=args.nu, final_soc=final_soc,
                      initial_soc=args.initial_soc, start_cost_kg=start, **extra)
    band = grid_error_percent(two_state, sol.grid[0], sol.grid[-1])
    k = sol.kpis
    row = {"vehicle": sol.result.vehicle, "cycle": sol.result.cycle,
           "states": "SOC x RC voltage" if len(sol.grid) == 3 else "SOC",
           "grid": "x".join(str(g) for g in sol.grid), "nx": sol.grid[0], "nu": sol.grid[-1],
           "final_soc_target": args.final_soc, "bound_kg": sol.bound_kg,
           "runtime_s": sol.runtime_s, "grid_error_percent": band, **dict(k)}
    payload = {"bound": row}
    rows_gap = []
    if args.compare:
        from ems.simulate import simulate
        run = simulate(vehicle, args.cycle, args.compare, initial_soc=args.initial_soc)
        unit = "fuel_l_per_100km" if "fuel_l_per_100km" in k else "h2_g_per_km"
        dp_kg = fuel_kg(sol.result)
        unequal = {"comparison": f"{args.compare} vs this bound (final SOC differs)",
                   "strategy_fuel": run.kpis[unit], "strategy_final_soc": run.kpis["final_soc"],
                   "dp_fuel": k[unit], "dp_final_soc": k["final_soc"],
                   "gap_percent": 100 * (fuel_kg(run) / dp_kg - 1) if dp_kg > 0 else None}
        # The strategy's consumption brought to the DP's final SOC (ems.kpis.soc_correction,
        # the definition ems bench uses): a comparison at equal SOC without a second solve.
        corrected = soc_corrected_consumption(vehicle, run.kpis, k["final_soc"])
        unequal["strategy_fuel_soc_corrected"] = corrected
        unequal["soc_corrected_difference_percent"] = (100 * (corrected / k[unit] - 1)
                                                       if k[unit] > 0 else None)
        rows_gap = [unequal]
        if not run.feasible:
            unequal["comparison"] += " [strategy infeasible]"
            payload["gap_unavailable"] = (f"{args.compare} cannot follow the cycle: "
                                          f"{run.kpis['first_infeasible']}")
        else:
            fair, fair_dp = gap_to_optimum(vehicle, args.cycle, args.compare, nx=args.nx,
                                           nu=args.nu, initial_soc=args.initial_soc,
                                           return_solution=True)
            rows_gap.append({"comparison": f"{args.compare} vs DP at its final SOC",
                             "strategy_fuel": fair[f"strategy_{unit}"],
                             "strategy_final_soc": fair["strategy_final_soc"],
                             "dp_fuel": fair[f"dp_{unit}"], "dp_final_soc": fair["dp_final_soc"],
                             "gap_percent": 100 * fair["gap"]})
        for r in rows_gap:
            r["grid_error_percent"] = band
            r["within_grid_error"] = (r["gap_percent"] is not None
                                      and abs(r["gap_percent"]) <= band)
            r["gap_text"] = gap_text(r["gap_percent"], band)
        # At another final SOC the figure is no gap to a bound: a plain difference.
        if unequal["gap_percent"] is not None:
            unequal["gap_text"] = f"{unequal['gap_percent']:+.2f} (not at equal final SOC)"
        payload["gap"] = [{**r, "unit": unit} for r in rows_gap]
        if plot:
            # Against the DP at the strategy's final SOC (the headline gap) when there is one.
            from ems.plotting import plot_dp_comparison
            optimum = fair_dp.result if run.feasible else sol.result
            label = "DP at equal final SOC" if run.feasible else "DP (final SOC differs)"
            _write_plot(plot_dp_comparison(optimum, run, optimal_label=label), plot)
    elif plot:
        from ems.plotting import plot_result
        _write_plot(plot_result(sol.result), plot)
    if args.json:
        print(io_safety.dumps(payload))
    else:
        print(format_table([row], [c for c in DP_COLUMNS if row.get(c[0]) is not None]))
        if rows_gap:
            print()
            print(format_table(rows_gap, GAP_COLUMNS))
        if "gap_unavailable" in payload:
            print(f"no gap at equal final SOC: {payload['gap_unavailable']}")
        if plot:
            print(f"plot written to {plot}")
    return 0


def _check_jobs(jobs):
    if jobs is not None and jobs < 1:
        raise EmsInputError(f"must be >= 1 worker process, got {jobs}", parameter="--jobs")


def _names(text, option):
    names = [n.strip() for n in text.split(",")]
    if any(not n for n in names):
        raise EmsInputError(f"empty name in {text!r}; give a comma-separated list",
                            parameter=option)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EmsInputError(f"{', '.join(dup)} given twice", parameter=option)
    return names


def cmd_bench(args) -> int:
    from ems import bench

    _check_jobs(args.jobs)
    _check_soc(args.initial_soc)
    out = io_safety.check_output_dir(args.out, "--out")
    if args.vehicles or args.cycles:
        vehicles = _names(args.vehicles, "--vehicles") if args.vehicles else \
            list(bench.DEFAULT_MATRIX)
        matrix = {}
        for v in vehicles:
            if args.cycles:
                matrix[v] = tuple(_names(args.cycles, "--cycles"))
            elif v in bench.DEFAULT_MATRIX:
                matrix[v] = bench.DEFAULT_MATRIX[v]
            else:
                raise EmsInputError(f"no default cycles for vehicle '{v}'; give --cycles",
                                    parameter="--cycles")
    else:
        matrix = None
    strategies = tuple(_names(args.strategies, "--strategies")) if args.strategies else \
        bench.DEFAULT_STRATEGIES
    t0 = time.perf_counter()
    rows = bench.run_benchmark(matrix, strategies, initial_soc=args.initial_soc, jobs=args.jobs,
                               nx=args.nx, nu=args.nu, progress=not args.json, out=out,
                               resume=args.resume, max_memory_bytes=_max_memory(args),
                               objective=args.objective)
    files = bench.write_outputs(rows, out)
    if args.json:
        print(io_safety.dumps([unit_named(r) for r in rows]))
    else:
        public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
        print(format_table(bench.table_rows(public), bench.COLUMNS))
        print(f"\n{len(rows)} rows in {time.perf_counter() - t0:.1f} s; written: "
              + ", ".join(str(f) for f in files))
    return 0


def cmd_sweep(args) -> int:
    from ems import limits, sweep

    _check_jobs(args.jobs)
    _check_soc(args.initial_soc)
    if args.dask_workers is not None and args.dask_workers < 1:
        raise EmsInputError(f"must be >= 1 worker, got {args.dask_workers}",
                            parameter="--dask-workers")
    if args.scheduler is not None:
        sweep.check_scheduler_address(args.scheduler)
    given = [f for f, v in (("--jobs", args.jobs if args.jobs != 1 else None),
                            ("--dask-workers", args.dask_workers),
                            ("--scheduler", args.scheduler)) if v is not None]
    if len(given) > 1:
        raise EmsInputError(f"{' and '.join(given)} exclude each other: run locally, on a "
                            "local Dask cluster or on a scheduler", parameter=given[0])
    max_runs = limits.SWEEP_RUNS if args.max_runs is None else args.max_runs
    if max_runs < 1:
        raise EmsInputError(f"must be >= 1, got {max_runs}", parameter="--max-runs")
    params = sweep.parse_params(args.param, max_values=max_runs)
    cycles = _names(args.cycles, "--cycles")
    out = io_safety.check_output_dir(args.out, "--out")
    t0 = time.perf_counter()
    rows = sweep.run_sweep(args.vehicle, args.strategy, params, cycles,
                           initial_soc=args.initial_soc, jobs=args.jobs,
                           scheduler=args.scheduler, dask_workers=args.dask_workers,
                           progress=not args.json, out=out, resume=args.resume,
                           max_runs=max_runs)
    wall = time.perf_counter() - t0
    files = sweep.write_sweep(rows, out, params, args.objective)
    best = sweep.best_row(rows, params, args.objective)
    if args.json:
        print(io_safety.dumps({"rows": [unit_named(r) for r in rows], "best": best,
                               "wall_time_s": wall}))
    else:
        cols = [(n, n, "{:g}") for n in params] + [
            ("cycle", "cycle", "{}"), ("consumption", "fuel", "{:.3f}"), ("unit", "unit", "{}"),
            ("final_soc", "final SOC [-]", "{:.4f}"), ("fuel_corrected", "SOC-corr. fuel",
                                                       "{:.3f}"),
            ("apu_starts", "starts", "{}"), ("feasible", "feasible", "{}")]
        print(format_table(rows, cols))
        print(f"\nbest ({args.objective}, mean over cycles, feasible everywhere): {best}")
        print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / max(wall, 1e-9):.0f} runs/s); "
              "written: " + ", ".join(str(f) for f in files))
    return 0


VEHICLE_COLUMNS = (("name", "vehicle", "{}"), ("kind", "kind", "{}"),
                   ("mass_kg", "mass [kg]", "{:.0f}"), ("variants", "variants", "{}"),
                   ("description", "description", "{}"))


def cmd_vehicles(args) -> int:
    from ems import presets

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems vehicles show' needs a preset name or TOML path",
                                parameter="name")
        vehicle = presets.load_vehicle(args.name)
        data = presets.vehicle_data(args.name)
        sources = data.get("sources", {})
        rows = []
        for key, value in data.items():
            if isinstance(value, dict):
                if key in ("sources", "variants"):
                    continue
                for sub, v in value.items():
                    rows.append({"parameter": f"{key}.{sub}", "value": v,
                                 "source": sources.get(f"{key}.{sub}", "")})
            else:
                rows.append({"parameter": key, "value": value, "source": sources.get(key, "")})
        if args.json:
            print(io_safety.dumps({"name": vehicle.name, "kind": vehicle.kind, "parameters": rows,
                                   "variants": {k: v.get("description", "") for k, v in
                                                data.get("variants", {}).items()}}))
        else:
            print(f"{vehicle.name} ({vehicle.kind}): {vehicle.description}")
            for variant, text in data.get("variants", {}).items():
                print(f"  variant {args.name}@{variant}: {text.get('description', '')}")
            print(format_table([{**r, "value": json.dumps(r["value"])} for r in rows],
                               (("parameter", "parameter", "{}"), ("value", "value", "{}"),
                                ("source", "source", "{}"))))
        return 0
    if args.name:
        raise EmsInputError("'ems vehicles list' takes no name; use 'ems vehicles show NAME'",
                            parameter="name")
    rows = []
    for name in presets.available():
        v = presets.load_vehicle(name)
        rows.append({"name": name, "kind": v.kind, "mass_kg": v.body.mass_kg,
                     "variants": ", ".join(f"@{k}" for k in presets.variants(name)),
                     "description": v.description})
    _emit(args, rows, VEHICLE_COLUMNS)
    return 0


STRATEGY_COLUMNS = (("name", "strategy", "{}"), ("applies_to", "powertrains", "{}"),
                    ("parameters", "parameters", "{}"), ("summary", "what it does", "{}"))
PARAM_COLUMNS = (("parameter", "parameter", "{}"), ("type", "type", "{}"),
                 ("unit", "unit", "{}"), ("range", "range", "{}"),
                 ("default", "default", "{}"), ("description", "description", "{}"))


def cmd_strategies(args) -> int:
    from ems.strategies import REGISTRY, get_strategy
    from ems.strategies.parameters import declared, describe

    def summary(cls):
        doc = (cls.__doc__ or "").strip().splitlines()
        return doc[0].rstrip(".") if doc else ""

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems strategies show' needs a strategy name", parameter="name")
        if args.name not in REGISTRY:
            get_strategy(args.name)  # the unknown-name message, with the closest name
        cls = REGISTRY[args.name]
        rows = describe(cls)
        rules = [f"{a} {op} {b}" for a, op, b in getattr(cls, "PARAMETER_RULES", ())]
        info = {"name": args.name, "applies_to": list(getattr(cls, "applies_to", ())),
                "summary": summary(cls), "parameters": rows, "rules": rules}
        if args.json:
            print(io_safety.dumps(info))
        else:
            print(f"{args.name} ({', '.join(info['applies_to'])}): {info['summary']}")
            if rows:
                print(format_table([{**r, "default": str(r["default"])} for r in rows],
                                   PARAM_COLUMNS))
            else:
                print("no parameters")
            for r in rules:
                print(f"rule: {r}")
            print("set with --param NAME=VALUE (ems simulate, compare-forward) or sweep with "
                  "--param NAME=lo:hi:n (ems sweep)")
        return 0
    if args.name:
        raise EmsInputError("'ems strategies list' takes no name; use 'ems strategies show "
                            "NAME'", parameter="name")
    rows = [{"name": n, "applies_to": ", ".join(getattr(c, "applies_to", ())),
             "parameters": ", ".join(p.name for p in declared(c)) or "-",
             "summary": summary(c)} for n, c in sorted(REGISTRY.items())]
    _emit(args, rows, STRATEGY_COLUMNS)
    return 0


# ------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ems",
        description="Energy management of hybrid and fuel-cell vehicles: drive cycles, "
                    "quasi-static plant, supervisors and the DP bound.")
    from ems import __version__
    parser.add_argument("--version", action="version", version=f"ems {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of a failure (anywhere on the line)")
    parser.add_argument("--allow-map-paths", action="store_true",
                        help="let vehicle TOMLs and measured-data headers name files outside "
                             "their own folder (anywhere on the line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("cycles", help="list the bundled drive cycles, or show one",
                       description="Without arguments: list the bundled drive cycles with "
                                   "duration, distance, maximum and mean speed. "
                                   "'ems cycles show NAME' shows one (a CSV or QSS .mat path "
                                   "works wherever a name does).")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list",
                   help="list (default) or show")
    p.add_argument("name", nargs="?", help="cycle name, alias (UDC, WLTC, ...) or file path")
    p.add_argument("--plot", metavar="FILE.png", help="write a plot of speed and gear")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_cycles)

    p = sub.add_parser("simulate", help="simulate one vehicle on one cycle under one strategy",
                       description="Quasi-static simulation; prints consumption, final SOC, APU "
                                   "on-time and feasibility.")
    p.add_argument("--vehicle", default="series_phev",
                   help="preset name or TOML path (default series_phev)")
    p.add_argument("--cycle", default="NEDC", help="cycle name or file (default NEDC)")
    p.add_argument("--strategy", default=None,
                   help="strategy name (default: thermostatic for series hybrids, fixed_power "
                        "for fuel-cell hybrids, battery_only for BEVs)")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="strategy parameter, e.g. --param power_w=2500 (repeatable)")
    p.add_argument("--csv", metavar="FILE", help="write the time series as CSV")
    p.add_argument("--plot", metavar="FILE.png", help="plot speed, SOC, power split, APU on/off")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("dp", help="the cycle-optimal fuel (DP lower bound) and gaps to it",
                       description="Grid dynamic programming over SOC (boundary-line final "
                                   "constraint), forward re-simulation on the true state. "
                                   "--compare STRATEGY adds its gap, both as published "
                                   "comparisons do (whatever final SOC each ends at) and at "
                                   "equal final SOC (DP re-solved at the strategy's).")
    p.add_argument("--vehicle", default="series_phev", help="preset or TOML (default series_phev)")
    p.add_argument("--cycle", default="NEDC", help="cycle name or file (default NEDC)")
    p.add_argument("--nx", type=int, default=None, help="SOC grid points (default 1001; "
                   "SOC-only DP)")
    p.add_argument("--nu", type=int, default=None, help="APU power levels (default 101; "
                   "SOC-only DP)")
    p.add_argument("--max-memory-gb", type=float, default=None,
                   help="refuse a DP grid estimated above this memory (default 2 GiB)")
    p.add_argument("--final-soc", default="initial",
                   help="initial (charge sustaining, default), free, or a number")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--start-cost-g", type=float, default=None,
                   help="APU start cost [g of fuel]; makes APU on/off a state")
    p.add_argument("--compare", metavar="STRATEGY", help="gap of a strategy to the optimum")
    p.add_argument("--convergence", action="store_true",
                   help="bound on successively finer grids and its extrapolation")
    p.add_argument("--plot", metavar="FILE.png", help="optimal SOC and power split (against "
                   "the --compare strategy's)")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=cmd_dp)

    p = sub.add_parser("bench", help="benchmark strategies x cycles x vehicles against the DP "
                       "bound (the main job)",
                       description="Without arguments: series_phev on NEDC, WLTC 3b, FTP-75, "
                                   "HWFET; microcab_h2ev on 8 x UDC and Artemis urban; han_agv on "
                                   "its AGV cycle; every applicable strategy and the DP bound. "
                                   "Prints a table and writes CSV, JSON, Markdown and plots.")
    p.add_argument("--vehicles", help="comma-separated presets (default: the three seed vehicles)")
    p.add_argument("--cycles", help="comma-separated cycles for every vehicle (default: each "
                   "vehicle's own)")
    p.add_argument("--strategies", help="comma-separated strategies (default: all registered "
                   "ones that apply)")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--nx", type=int, default=None, help="SOC-only DP SOC grid points "
                   "(default 1001)")
    p.add_argument("--nu", type=int, default=None, help="SOC-only DP APU power levels "
                   "(default 101)")
    p.add_argument("--max-memory-gb", type=float, default=None,
                   help="refuse a DP grid estimated above this memory (default 2 GiB)")
    p.add_argument("--out", default="bench-results", help="output folder (default bench-results)")
    p.add_argument("--resume", action="store_true",
                   help="keep the (vehicle, cycle) pairs already in OUT/rows.jsonl from an "
                        "interrupted run with the same inputs, run the rest")
    p.add_argument("--objective", default="fuel",
                   help="'fuel' (default) or 'fuel+ageing:w=W': ECMS, A-ECMS and the SOC-only "
                        "DP minimise fuel + W x the ageing's equivalent fuel (docs/ageing.md); "
                        "the table adds that objective [kg] and the gap is on it")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sweep", help="tuning and sizing sweeps over strategy and component "
                       "parameters", description="Runs the grid of --param values on each "
                       "cycle (in parallel), writes a tidy table and a heat map or Pareto plot. "
                       "Component parameters are written section.field (battery.capacity_ah).")
    p.add_argument("--vehicle", default="series_phev", help="preset (default series_phev)")
    p.add_argument("--strategy", default="thermostatic", help="strategy (default thermostatic)")
    p.add_argument("--param", action="append", metavar="NAME=lo:hi:n",
                   help="swept parameter, n values from lo to hi, or NAME=a,b,c (repeatable)")
    p.add_argument("--cycles", default="NEDC", help="comma-separated cycles (default NEDC)")
    p.add_argument("--objective", default="fuel_corrected",
                   choices=["fuel_corrected", "consumption"], help="what --best minimises")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", help="Dask scheduler address, tcp://HOST:PORT")
    p.add_argument("--dask-workers", type=int, help="start a local Dask cluster of N workers")
    p.add_argument("--out", default="sweep-results", help="output folder")
    p.add_argument("--resume", action="store_true",
                   help="keep the batches already in OUT/rows.jsonl from an interrupted run "
                        "with the same inputs, run the rest")
    p.add_argument("--max-runs", type=int, default=None,
                   help="refuse a sweep of more runs (grid points x cycles; default 200000)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("vehicles", help="list the vehicle presets, or show one with sources",
                       description="Without arguments: list the presets. 'ems vehicles show "
                                   "NAME' prints every parameter with its source.")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="preset name or TOML path")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_vehicles)

    p = sub.add_parser("strategies", help="list the strategies, or show one's parameters",
                       description="Without arguments: list the registered strategies with "
                                   "the powertrains they drive and their parameters. 'ems "
                                   "strategies show NAME' prints each parameter's type, unit, "
                                   "range, default and meaning: what --param accepts.")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="strategy name")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_strategies)
    from ems.forward.cli import add_commands as add_forward_commands
    add_forward_commands(sub)
    from ems.diagnosis.cli import add_commands as add_diagnosis_commands
    add_diagnosis_commands(sub)
    return parser




def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _environment_message(exc: BaseException) -> str:
    if isinstance(exc, MemoryError):
        return ("out of memory; make the request smaller (a coarser grid, a shorter cycle, "
                "fewer runs)")
    if isinstance(exc, OSError) and (exc.filename or exc.strerror):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if isinstance(exc, ConnectionError) and exc.args and isinstance(exc.args[0], str):
        return exc.args[0]
    return f"{type(exc).__name__}: {exc}"


def _quiet_broken_pipe() -> None:
    """stdout's reader has gone (``| head``): send the rest to /dev/null, print nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``ems`` command; returns the exit status (README, "Exit statuses").

    0 success; 2 bad input (a file, a parameter, a value, a limit refused;
    argparse's own usage errors too); 1 the environment failed (file system,
    memory, network) or an unexpected error; 130 interrupted (Ctrl-C). With
    ``--debug`` anywhere on the line the traceback is shown instead.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("EMS_DEBUG", "") not in ("", "0")
    if "--allow-map-paths" in argv:
        from ems.presets import ALLOW_MAP_PATHS_ENV
        os.environ[ALLOW_MAP_PATHS_ENV] = "1"  # worker processes inherit it
    argv = [a for a in argv if a not in ("--debug", "--allow-map-paths")]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    prefix = f"ems {args.command}: "
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the boundary, not at exit
        return status
    except BrokenPipeError:
        if debug:
            raise
        _quiet_broken_pipe()
        return EXIT_ENVIRONMENT
    except EmsInputError as exc:
        if debug:
            raise
        print(f"{prefix}error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"{prefix}interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (OSError, MemoryError) as exc:
        if debug:
            raise
        print(f"{prefix}error: {_one_line(_environment_message(exc))}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except Exception as exc:  # the boundary: anything else is a bug or a foreign library's error
        if debug:
            raise
        print(f"{prefix}unexpected error: {_one_line(f'{type(exc).__name__}: {exc}')} "
              "(rerun with --debug for the traceback)", file=sys.stderr)
        return EXIT_ENVIRONMENT


if __name__ == "__main__":
    raise SystemExit(main())
