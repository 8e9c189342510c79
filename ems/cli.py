"""The ``ems`` command line.

Every command has ``--help``; every command that computes something prints a
table, or with ``--json`` the same fields as JSON (field names carry units).
User mistakes (an unknown cycle, a malformed file) end with a one-line
message naming the problem and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Sequence

from ems.errors import EmsInputError

# Table columns: (JSON field, header with unit, format).
CYCLE_COLUMNS = (
    ("name", "cycle", "{}"),
    ("duration_s", "duration [s]", "{:.0f}"),
    ("distance_km", "distance [km]", "{:.3f}"),
    ("max_speed_kmh", "max speed [km/h]", "{:.1f}"),
    ("mean_speed_kmh", "mean speed [km/h]", "{:.1f}"),
)


def format_table(rows: Sequence[dict], columns) -> str:
    """Plain-text table of ``rows`` with the given (field, header, format) columns."""
    cells = [[header for _, header, _ in columns]]
    for row in rows:
        cells.append([fmt.format(row[key]) if row.get(key) is not None else "-"
                      for key, _, fmt in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    numeric = [all(_is_number(r[i]) for r in cells[1:]) for i in range(len(columns))]
    lines = []
    for j, row in enumerate(cells):
        lines.append("  ".join(c.rjust(w) if numeric[i] else c.ljust(w)
                               for i, (c, w) in enumerate(zip(row, widths))).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text == "-"
    return True


def _emit(args, rows, columns, payload=None):
    if args.json:
        print(json.dumps(payload if payload is not None else rows, indent=2))
    else:
        print(format_table(rows, columns))


# ----------------------------------------------------------------- commands
def cmd_cycles(args) -> int:
    from ems import cycles

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems cycles show' needs a cycle name or CSV path",
                                parameter="name")
        cycle = cycles.load(args.name)
        info = cycle.summary()
        info["provenance"] = dict(cycle.provenance)
        info["phases"] = [{"phase": p, "start_s": a, "end_s": b} for p, a, b in cycle.phases()]
        if args.plot:
            from ems.plotting import plot_cycle, save_figure
            save_figure(plot_cycle(cycle), args.plot)
            info["plot"] = str(args.plot)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(format_table([info], CYCLE_COLUMNS))
            for key, value in cycle.provenance.items():
                print(f"{key}: {value}")
            for p in info["phases"]:
                print(f"phase {p['phase']}: {p['start_s']:.0f}-{p['end_s']:.0f} s")
            if args.plot:
                print(f"plot written to {args.plot}")
        return 0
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


def _parse_params(items):
    params = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise EmsInputError(f"expected NAME=VALUE, got {item!r}", parameter="--param")
        try:
            params[key] = float(value)
        except ValueError:
            raise EmsInputError(f"{key}: {value!r} is not a number", parameter="--param") from None
    return params


def cmd_simulate(args) -> int:
    from ems.simulate import timed_simulate

    result, wall = timed_simulate(args.vehicle, args.cycle, args.strategy,
                                  initial_soc=args.initial_soc, **_parse_params(args.param))
    row = {"vehicle": result.vehicle, "cycle": result.cycle, "strategy": result.strategy,
           **dict(result.kpis), "wall_time_s": wall}
    if args.csv:
        from ems.report import write_timeseries_csv
        write_timeseries_csv(result, args.csv)
    if args.plot:
        from ems.plotting import plot_result, save_figure
        save_figure(plot_result(result), args.plot)
    if args.json:
        print(json.dumps(row, indent=2))
    else:
        print(format_table([row], [c for c in KPI_COLUMNS if row.get(c[0]) is not None]))
        if not result.feasible:
            print(f"infeasible: {result.kpis['first_infeasible']}")
        for what, path in (("time series", args.csv), ("plot", args.plot)):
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
    ("dp_fuel", "DP fuel", "{:.4f}"),
    ("dp_final_soc", "DP final SOC", "{:.4f}"),
    ("gap_percent", "gap [%]", "{:+.1f}"),
)


def _final_soc_arg(text):
    if text in ("initial", "free"):
        return text
    try:
        return float(text)
    except ValueError:
        raise EmsInputError(f"--final-soc must be initial, free or a number, got {text!r}",
                            parameter="--final-soc") from None


def cmd_dp(args) -> int:
    from ems.dp.gap import fuel_kg, gap_to_optimum, grid_convergence, solve_bound

    if args.convergence:
        conv = grid_convergence(args.vehicle, args.cycle, final_soc=_final_soc_arg(
            args.final_soc), initial_soc=args.initial_soc)
        if args.json:
            print(json.dumps(conv, indent=2))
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
    start = None if args.start_cost_g is None else args.start_cost_g / 1000.0
    sol = solve_bound(args.vehicle, args.cycle, nx=args.nx, nu=args.nu,
                      final_soc=_final_soc_arg(args.final_soc), initial_soc=args.initial_soc,
                      start_cost_kg=start)
    k = sol.kpis
    row = {"vehicle": sol.result.vehicle, "cycle": sol.result.cycle,
           "states": "SOC x RC voltage" if len(sol.grid) == 3 else "SOC",
           "grid": "x".join(str(g) for g in sol.grid), "nx": sol.grid[0], "nu": sol.grid[-1],
           "final_soc_target": args.final_soc, "bound_kg": sol.bound_kg,
           "runtime_s": sol.runtime_s, **dict(k)}
    payload = {"bound": row}
    rows_gap = []
    if args.compare:
        from ems.simulate import simulate
        run = simulate(args.vehicle, args.cycle, args.compare, initial_soc=args.initial_soc)
        unit = "fuel_l_per_100km" if "fuel_l_per_100km" in k else "h2_g_per_km"
        unequal = {"comparison": f"{args.compare} vs this bound (final SOC differs)",
                   "strategy_fuel": run.kpis[unit], "strategy_final_soc": run.kpis["final_soc"],
                   "dp_fuel": k[unit], "dp_final_soc": k["final_soc"],
                   "gap_percent": 100 * (fuel_kg(run) / fuel_kg(sol.result) - 1)}
        rows_gap = [unequal]
        if not run.feasible:
            unequal["comparison"] += " [strategy infeasible]"
            payload["gap_unavailable"] = (f"{args.compare} cannot follow the cycle: "
                                          f"{run.kpis['first_infeasible']}")
        else:
            fair, fair_dp = gap_to_optimum(args.vehicle, args.cycle, args.compare, nx=args.nx,
                                           nu=args.nu, initial_soc=args.initial_soc,
                                           return_solution=True)
            rows_gap.append({"comparison": f"{args.compare} vs DP at its final SOC",
                             "strategy_fuel": fair[f"strategy_{unit}"],
                             "strategy_final_soc": fair["strategy_final_soc"],
                             "dp_fuel": fair[f"dp_{unit}"], "dp_final_soc": fair["dp_final_soc"],
                             "gap_percent": 100 * fair["gap"]})
        payload["gap"] = [{**r, "unit": unit} for r in rows_gap]
        if args.plot:
            # Against the DP at the strategy's final SOC (the headline gap) when there is one.
            from ems.plotting import plot_dp_comparison, save_figure
            optimum = fair_dp.result if run.feasible else sol.result
            label = "DP at equal final SOC" if run.feasible else "DP (final SOC differs)"
            save_figure(plot_dp_comparison(optimum, run, optimal_label=label), args.plot)
    elif args.plot:
        from ems.plotting import plot_result, save_figure
        save_figure(plot_result(sol.result), args.plot)
    if args.json:
        print(json.dumps(payload, indent=2, default=float))
    else:
        print(format_table([row], [c for c in DP_COLUMNS if row.get(c[0]) is not None]))
        if rows_gap:
            print()
            print(format_table(rows_gap, GAP_COLUMNS))
        if "gap_unavailable" in payload:
            print(f"no gap at equal final SOC: {payload['gap_unavailable']}")
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def cmd_bench(args) -> int:
    from ems import bench

    if args.vehicles or args.cycles:
        vehicles = args.vehicles.split(",") if args.vehicles else list(bench.DEFAULT_MATRIX)
        matrix = {}
        for v in vehicles:
            if args.cycles:
                matrix[v] = tuple(args.cycles.split(","))
            elif v in bench.DEFAULT_MATRIX:
                matrix[v] = bench.DEFAULT_MATRIX[v]
            else:
                raise EmsInputError(f"no default cycles for vehicle '{v}'; give --cycles",
                                    parameter="--cycles")
    else:
        matrix = None
    strategies = tuple(args.strategies.split(",")) if args.strategies else \
        bench.DEFAULT_STRATEGIES
    t0 = time.perf_counter()
    rows = bench.run_benchmark(matrix, strategies, initial_soc=args.initial_soc, jobs=args.jobs,
                               nx=args.nx, nu=args.nu, progress=not args.json)
    files = bench.write_outputs(rows, args.out)
    if args.json:
        print(json.dumps([bench.unit_named(r) for r in rows], indent=2, default=float))
    else:
        public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
        print(format_table(public, bench.COLUMNS))
        print(f"\n{len(rows)} rows in {time.perf_counter() - t0:.1f} s; written: "
              + ", ".join(str(f) for f in files))
    return 0


def cmd_sweep(args) -> int:
    from ems import bench, sweep

    params = sweep.parse_params(args.param)
    cycles = args.cycles.split(",")
    t0 = time.perf_counter()
    rows = sweep.run_sweep(args.vehicle, args.strategy, params, cycles,
                           initial_soc=args.initial_soc, jobs=args.jobs,
                           scheduler=args.scheduler, dask_workers=args.dask_workers,
                           progress=not args.json)
    wall = time.perf_counter() - t0
    files = sweep.write_sweep(rows, args.out, params, args.objective)
    best = sweep.best_row(rows, params, args.objective)
    if args.json:
        print(json.dumps({"rows": [bench.unit_named(r) for r in rows], "best": best,
                          "wall_time_s": wall}, indent=2, default=float))
    else:
        cols = [(n, n, "{:g}") for n in params] + [
            ("cycle", "cycle", "{}"), ("consumption", "fuel", "{:.3f}"), ("unit", "unit", "{}"),
            ("final_soc", "final SOC [-]", "{:.4f}"), ("fuel_corrected", "SOC-corr. fuel",
                                                       "{:.3f}"),
            ("apu_starts", "starts", "{}"), ("feasible", "feasible", "{}")]
        print(format_table(rows, cols))
        print(f"\nbest ({args.objective}, mean over cycles, feasible everywhere): {best}")
        print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / wall:.0f} runs/s); written: "
              + ", ".join(str(f) for f in files))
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
            print(json.dumps({"name": vehicle.name, "kind": vehicle.kind, "parameters": rows,
                              "variants": {k: v.get("description", "") for k, v in
                                           data.get("variants", {}).items()}}, indent=2))
        else:
            print(f"{vehicle.name} ({vehicle.kind}): {vehicle.description}")
            for variant, text in data.get("variants", {}).items():
                print(f"  variant {args.name}@{variant}: {text.get('description', '')}")
            print(format_table([{**r, "value": json.dumps(r["value"])} for r in rows],
                               (("parameter", "parameter", "{}"), ("value", "value", "{}"),
                                ("source", "source", "{}"))))
        return 0
    rows = []
    for name in presets.available():
        v = presets.load_vehicle(name)
        rows.append({"name": name, "kind": v.kind, "mass_kg": v.body.mass_kg,
                     "variants": ", ".join(f"@{k}" for k in presets.variants(name)),
                     "description": v.description})
    _emit(args, rows, VEHICLE_COLUMNS)
    return 0


# ------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ems",
        description="Energy management of hybrid and fuel-cell vehicles: drive cycles, "
                    "quasi-static plant, supervisors and the DP bound.")
    from ems import __version__
    parser.add_argument("--version", action="version", version=f"ems {__version__}")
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
    p.add_argument("--nx", type=int, default=1001, help="SOC grid points (default 1001)")
    p.add_argument("--nu", type=int, default=101, help="APU power levels (default 101)")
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
    p.add_argument("--nx", type=int, default=1001, help="DP SOC grid points (default 1001)")
    p.add_argument("--nu", type=int, default=101, help="DP APU power levels (default 101)")
    p.add_argument("--out", default="bench-results", help="output folder (default bench-results)")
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
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("vehicles", help="list the vehicle presets, or show one with sources",
                       description="Without arguments: list the presets. 'ems vehicles show "
                                   "NAME' prints every parameter with its source.")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="preset name or TOML path")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_vehicles)
    from ems.forward.cli import add_commands as add_forward_commands
    add_forward_commands(sub)
    from ems.diagnosis.cli import add_commands as add_diagnosis_commands
    add_diagnosis_commands(sub)
    return parser




def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except EmsInputError as exc:
        print(f"ems {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
