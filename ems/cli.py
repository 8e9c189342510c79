"""The ``ems`` command line.

Every command has ``--help``; every command that computes something prints a
table, or with ``--json`` the same fields as JSON in one envelope,
``{"ems_version", "schema", "command", "inputs", "results"}`` (docs/cli.md;
field names carry units; never NaN or Infinity: ``null`` with a
``*_null_reason`` beside it).

Start-up is kept short (``ems --help`` and ``--version`` import neither
numpy nor the commands): each command's options are added only when that
command runs (:data:`COMMANDS`), and every command imports what it needs
inside its function.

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
import math
import os
import sys
import time
from typing import Sequence

from ems import io_safety
from ems.errors import (EXIT_ENVIRONMENT, EXIT_INPUT, EXIT_INTERRUPTED, EmsInputError)
from ems.arguments import (SPEED_UNIT_COLUMNS, check_soc, cycle_of, load_cycle,
                           strategy_params, vehicle_changes)
from ems.tables import decimals_for, format_table


def unit_named(row):
    """:func:`ems.kpis.unit_named` (imported when called: ems.kpis needs numpy)."""
    from ems.kpis import unit_named as named
    return named(row)

# Table columns: (JSON field, header with unit, format).
CYCLE_COLUMNS = (
    ("name", "cycle", "{}"),
    ("duration_s", "duration [s]", "{:.0f}"),
    ("distance_km", "distance [km]", "{:.3f}"),
    ("max_speed_kmh", "max speed [km/h]", "{:.1f}"),
    ("mean_speed_kmh", "mean speed [km/h]", "{:.1f}"),
)


def _command_name(args) -> str:
    action = getattr(args, "action", None)
    return f"{args.command} {action}" if action else args.command


def _print_json(args, results, **resolved):
    """The command's results in the one ``--json`` envelope (docs/cli.md)."""
    print(io_safety.dumps_envelope(_command_name(args), io_safety.cli_inputs(args, **resolved),
                                   results))


def _emit(args, rows, columns):
    if args.json:
        _print_json(args, rows)
    else:
        print(format_table(rows, columns))


#: Resolution of plots the CLI writes when --dpi is not given [dots per inch]
#: (ems.plotting.DEFAULT_DPI, repeated so that the parser does not import matplotlib).
DEFAULT_DPI = 150


def _check_dpi(args, suffix=".png"):
    """``--dpi`` in range, and (for a raster ``suffix``) small enough that the largest
    figure the CLI draws stays within :data:`ems.limits.PLOT_PIXELS` (checked before
    computing; ``save_figure`` checks each figure's own size again)."""
    dpi = getattr(args, "dpi", None)
    if dpi is not None and not 10 <= dpi <= 2400:
        raise EmsInputError(f"must be 10 to 2400 dots per inch, got {dpi}", parameter="--dpi")
    if dpi is not None:
        from ems import limits
        limits.check_plot_pixels(*limits.LARGEST_CLI_FIGURE_IN, dpi, suffix)
    return DEFAULT_DPI if dpi is None else dpi


def _plot_path(args):
    """``--plot``, checked (format, folder, --dpi) before computing; ``x`` becomes ``x.png``."""
    _check_dpi(args, ".svg")  # the range; the pixel count once the format is known
    if getattr(args, "plot", None) is None:
        return None
    path = io_safety.check_output_file(args.plot, "--plot", suffixes=io_safety.PLOT_SUFFIXES,
                                       default_suffix=".png")
    _check_dpi(args, path.suffix)
    return path


def _write_plot(figure, path, args):
    """Save a returned Figure to the checked ``--plot`` path at ``--dpi`` (atomically)."""
    from ems.plotting import save_figure
    io_safety.announce_overwrite([path])
    return save_figure(figure, path, dpi=_check_dpi(args, path.suffix))


def _vehicle_and_cycle(args):
    """The vehicle with ``--set`` applied, and the cycle (default: the vehicle's own).

    Returns (vehicle, cycle, resolved inputs for the JSON envelope).
    """
    from ems.presets import load_vehicle
    vehicle, changes = vehicle_changes(load_vehicle(args.vehicle), getattr(args, "set", None))
    name, cycle = cycle_of(args.vehicle, args.cycle, getattr(args, "speed_unit", None))
    return vehicle, cycle, {"cycle": name, "set": changes or None}


# ----------------------------------------------------------------- commands
def cmd_cycles(args) -> int:
    from ems import cycles

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems cycles show' needs a cycle name or CSV path",
                                parameter="name")
        plot = _plot_path(args)
        cycle = load_cycle(args.name, args.speed_unit)
        info = cycle.summary()
        info["provenance"] = dict(cycle.provenance)
        info["phases"] = [{"phase": p, "start_s": a, "end_s": b} for p, a, b in cycle.phases()]
        if plot:
            from ems.plotting import plot_cycle
            _write_plot(plot_cycle(cycle), plot, args)
            info["plot"] = str(plot)
        if args.json:
            _print_json(args, info)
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
    parquet_path = None
    if args.parquet is not None:
        parquet_path = io_safety.check_output_file(args.parquet, "--parquet",
                                                   suffixes=(".parquet",),
                                                   default_suffix=".parquet")
        import importlib.util
        missing = [m for m in ("pandas", "pyarrow") if importlib.util.find_spec(m) is None]
        if missing:  # before the run, not after it
            raise EmsInputError(f"--parquet needs {' and '.join(missing)}: pip install "
                                "'ems[dataframe]'", parameter="--parquet")
    plot = _plot_path(args)
    _check_soc(args.initial_soc)
    vehicle, cycle, resolved = _vehicle_and_cycle(args)
    result, wall = timed_simulate(vehicle, cycle, args.strategy,
                                  initial_soc=args.initial_soc, **_strategy_params(args))
    resolved["strategy"] = result.strategy
    row = {"vehicle": result.vehicle, "cycle": result.cycle, "strategy": result.strategy,
           **dict(result.kpis), "wall_time_s": wall}
    if csv_path:
        from ems.report import write_timeseries_csv
        io_safety.announce_overwrite([csv_path])
        with io_safety.atomic_path(csv_path) as tmp:
            write_timeseries_csv(result, tmp)
    if parquet_path:
        # The same rows as the CSV (one per step, at its end time), typed; KPIs in metadata.
        io_safety.announce_overwrite([parquet_path])
        with io_safety.atomic_path(parquet_path) as tmp:
            result.to_parquet(tmp)
    if plot:
        from ems.plotting import plot_result
        _write_plot(plot_result(result), plot, args)
    if args.json:
        _print_json(args, row, **resolved)
    else:
        print(format_table([row], [c for c in KPI_COLUMNS if row.get(c[0]) is not None]))
        if not result.feasible:
            print(f"infeasible: {result.kpis['first_infeasible']}")
        for what, path in (("time series", csv_path), ("time series", parquet_path),
                           ("plot", plot)):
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
        return float(text)  # NaN and out-of-window values: the DP names the battery's window
    except ValueError:
        raise EmsInputError(f"--final-soc must be initial, free or a number, got {text!r}",
                            parameter="--final-soc") from None


def _check_grid_flags(args):
    """``--nx``/``--nu`` before any loading: the SOC-only DP needs nx >= 3 and nu >= 2
    (ems.dp.problem), so the message is the same whatever the vehicle."""
    for flag, value, low, what in (("--nx", args.nx, 3, "SOC grid points"),
                                   ("--nu", args.nu, 2, "APU power levels")):
        if value is not None and value < low:
            raise EmsInputError(f"must be >= {low} {what}, got {value}", parameter=flag)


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

    plot = _plot_path(args)
    _check_soc(args.initial_soc)
    final_soc = _final_soc_arg(args.final_soc)
    _check_grid_flags(args)
    if args.start_cost_g is not None and not 0 <= args.start_cost_g < math.inf:
        raise EmsInputError(f"must be a finite number >= 0 g, got {args.start_cost_g}",
                            parameter="--start-cost-g")
    vehicle, cycle, resolved = _vehicle_and_cycle(args)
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
        from ems.dp.gap import CONVERGENCE_GRIDS
        from ems.progress import Progress
        # A line as each grid starts. The ETA weighs each grid by nx: the backward pass
        # grows as nx * nu, but on coarse grids the fixed costs (pilot, forward pass)
        # dominate; nx is between the two (a rough ETA either way).
        counter = Progress(len(CONVERGENCE_GRIDS), "grids", enabled=not args.json,
                           weights=[nx for nx, _ in CONVERGENCE_GRIDS])

        def level(i, n, nx, nu):
            if i:
                counter.advance()
            counter.start(f"grid {nx} x {nu}")
        conv = grid_convergence(vehicle, cycle, grids=CONVERGENCE_GRIDS, final_soc=final_soc,
                                initial_soc=args.initial_soc, progress=level)
        counter.advance()
        if args.json:
            _print_json(args, conv, **resolved)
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
    sol = solve_bound(vehicle, cycle, nx=args.nx, nu=args.nu, final_soc=final_soc,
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
        run = simulate(vehicle, cycle, args.compare, initial_soc=args.initial_soc)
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
            fair, fair_dp = gap_to_optimum(vehicle, cycle, args.compare, nx=args.nx,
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
            _write_plot(plot_dp_comparison(optimum, run, optimal_label=label), plot, args)
    elif plot:
        from ems.plotting import plot_result
        _write_plot(plot_result(sol.result), plot, args)
    if args.json:
        _print_json(args, payload, **resolved)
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
    _check_grid_flags(args)
    dpi = _check_dpi(args)
    out = io_safety.check_output_dir(args.out, "--out")
    # An empty value ('') is a mistake to report, not a request for the defaults.
    if args.vehicles is not None or args.cycles is not None:
        vehicles = _names(args.vehicles, "--vehicles") if args.vehicles is not None else \
            list(bench.DEFAULT_MATRIX)
        matrix = {}
        for v in vehicles:
            if args.cycles is not None:
                matrix[v] = tuple(_names(args.cycles, "--cycles"))
            elif v in bench.DEFAULT_MATRIX:
                matrix[v] = bench.DEFAULT_MATRIX[v]
            else:
                # Not a seed vehicle: its own default_cycle, if its file names one.
                from ems.presets import vehicle_data
                own = vehicle_data(v).get("default_cycle")
                if own is None:
                    raise EmsInputError(f"no default cycle for vehicle '{v}' (no "
                                        "default_cycle in its file); give --cycles",
                                        parameter="--cycles")
                matrix[v] = (own,)
        from ems.presets import looks_like_path
        files = sorted({c for cs in matrix.values() for c in cs if looks_like_path(str(c))})
        if files:
            # The bench's SOC plot and resume key reload cycles by name: a file would run
            # every pair and then fail at the end. Refused before any work.
            raise EmsInputError(f"{', '.join(files)}: ems bench runs bundled cycles (ems "
                                "cycles); for a cycle file use ems simulate or ems dp",
                                parameter="--cycles")
    else:
        matrix = None
    changes = {}
    if args.set:
        # Checked on the first vehicle here (a bad name fails at once); run_pair applies
        # them to every vehicle, and the matrix check refuses a section one lacks.
        from ems.presets import load_vehicle
        first = next(iter(matrix or bench.DEFAULT_MATRIX))
        changes = vehicle_changes(load_vehicle(first), args.set)[1]
    strategies = tuple(_names(args.strategies, "--strategies")) \
        if args.strategies is not None else \
        bench.DEFAULT_STRATEGIES
    t0 = time.perf_counter()
    rows = bench.run_benchmark(matrix, strategies, initial_soc=args.initial_soc, jobs=args.jobs,
                               nx=args.nx, nu=args.nu, progress=not args.json, out=out,
                               resume=args.resume, max_memory_bytes=_max_memory(args),
                               vehicle_changes=changes, objective=args.objective)
    files = bench.write_outputs(rows, out, dpi=dpi, vehicle_changes=changes)
    if args.json:
        # The files are in OUT/manifest.json (results: the rows, as results.json).
        _print_json(args, [unit_named(r) for r in rows], set=changes or None)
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
    dpi = _check_dpi(args)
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
    files = sweep.write_sweep(rows, out, params, args.objective, dpi=dpi)
    best = sweep.best_row(rows, params, args.objective)
    unit = next((r["unit"] for r in rows if r.get("unit")), None)
    if args.json:
        from ems.kpis import unit_suffix
        # The objective's value named with its unit, as every other consumption field.
        named_best = None if best is None else {
            **{n: best[n] for n in params},
            "objective": args.objective,
            f"{args.objective}_{unit_suffix(unit)}" if unit else args.objective:
                best[args.objective]}
        _print_json(args, {"rows": [unit_named(r) for r in rows], "best": named_best,
                           "wall_time_s": wall, "files": [str(f) for f in files]})
    else:
        from ems.plotting import parameter_label
        # One number of decimals per parameter column (0.35 beside 0.5067, not 0.506667).
        places = {n: decimals_for(v) for n, v in params.items()}
        cols = [(n, parameter_label(n), f"{{:.{places[n]}f}}") for n in params] + [
            ("cycle", "cycle", "{}"), ("consumption", "fuel", "{:.3f}"), ("unit", "unit", "{}"),
            ("final_soc", "final SOC [-]", "{:.4f}"), ("fuel_corrected", "SOC-corr. fuel",
                                                       "{:.3f}"),
            ("apu_starts", "APU starts", "{}"), ("feasible", "feasible", "{}")]
        print(format_table(rows, cols))
        what = {"fuel_corrected": "SOC-corrected consumption",
                "consumption": "consumption"}[args.objective]
        if best is None:
            print("\nbest: none (no parameter set is feasible on every cycle)")
        else:
            setting = ", ".join(_value_with_unit(n, best[n], places[n]) for n in params)
            print(f"\nbest (lowest mean {what} over the cycles, feasible on all): {setting}: "
                  f"{best[args.objective]:.3f} {unit or ''}".rstrip())
        print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / max(wall, 1e-9):.0f} runs/s); "
              "written: " + ", ".join(str(f) for f in files))
    return 0


def _value_with_unit(name, value, places):
    """``battery.capacity_ah = 160 Ah``; ``soc_on = 0.35`` (a ``[-]`` unit is not written)."""
    from ems.plotting import parameter_label
    unit = parameter_label(name)[len(name):].strip(" []")
    return f"{name} = {value:.{places}f}" + ("" if unit in ("", "-") else f" {unit}")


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
            _print_json(args, {"name": vehicle.name, "kind": vehicle.kind, "parameters": rows,
                               "variants": {k: v.get("description", "") for k, v in
                                            data.get("variants", {}).items()}})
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
            _print_json(args, info)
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
def _strategy_names() -> str:
    from ems.strategies import REGISTRY
    return ", ".join(sorted(REGISTRY))


def _add_vehicle_set(p):
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="change a vehicle parameter, checked as in a vehicle file, e.g. --set "
                        "battery.capacity_ah=160 (repeatable; a wrong name lists the valid "
                        "ones)")


def _add_speed_unit(p):
    p.add_argument("--speed-unit", choices=list(SPEED_UNIT_COLUMNS), default=None,
                   help="unit of the speed in a cycle file: a QSS .mat's V_z (default m/s), "
                        "or instead of what a CSV's speed column name says")


def _add_dpi(p):
    p.add_argument("--dpi", type=float, default=None,
                   help=f"resolution of raster plots [dots per inch] (default {DEFAULT_DPI}); "
                        "the plot's suffix picks the format (.png, .svg, .pdf, ...)")


def _add_cycles(p):
    p.description = ("Without arguments: list the bundled drive cycles with duration, "
                     "distance, maximum and mean speed. 'ems cycles show NAME' shows one (a "
                     "CSV or QSS .mat path works wherever a name does).")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list",
                   help="list (default) or show")
    p.add_argument("name", nargs="?", help="cycle name, alias (UDC, WLTC, ...) or file path")
    _add_speed_unit(p)
    p.add_argument("--plot", metavar="FILE.png", help="write a plot of speed and gear")
    _add_dpi(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_cycles)


def _add_simulate(p):
    p.description = ("Quasi-static simulation; prints consumption, final SOC, APU on-time and "
                     "feasibility.")
    p.add_argument("--vehicle", default="series_phev",
                   help="preset name or TOML path (default series_phev)")
    p.add_argument("--cycle", default=None, help="cycle name or file (default: the vehicle's "
                   "default_cycle, else NEDC)")
    _add_speed_unit(p)
    p.add_argument("--strategy", default=None,
                   help=f"strategy: {_strategy_names()} (default: thermostatic for series "
                        "hybrids, fixed_power for fuel-cell hybrids, battery_only for BEVs)")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="strategy parameter, e.g. --param power_w=2500 (repeatable; 'ems "
                        "strategies show NAME' lists them)")
    _add_vehicle_set(p)
    p.add_argument("--csv", metavar="FILE", help="write the time series as CSV")
    p.add_argument("--parquet", metavar="FILE", help="write the time series as Parquet "
                   "(Result.to_parquet: the CSV's rows, typed, KPIs in the metadata; needs "
                   "pandas and pyarrow)")
    p.add_argument("--plot", metavar="FILE.png", help="plot speed, SOC, power split, APU on/off")
    _add_dpi(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_simulate)


def _add_dp(p):
    p.description = ("Grid dynamic programming over SOC (boundary-line final constraint), "
                     "forward re-simulation on the true state. --compare STRATEGY adds its "
                     "gap, both as published comparisons do (whatever final SOC each ends at) "
                     "and at equal final SOC (DP re-solved at the strategy's).")
    p.add_argument("--vehicle", default="series_phev", help="preset or TOML (default series_phev)")
    p.add_argument("--cycle", default=None, help="cycle name or file (default: the vehicle's "
                   "default_cycle, else NEDC)")
    _add_speed_unit(p)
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
    p.add_argument("--compare", metavar="STRATEGY",
                   help=f"gap of a strategy to the optimum: {_strategy_names()}")
    p.add_argument("--convergence", action="store_true",
                   help="bound on successively finer grids and its extrapolation")
    _add_vehicle_set(p)
    p.add_argument("--plot", metavar="FILE.png", help="optimal SOC and power split (against "
                   "the --compare strategy's)")
    _add_dpi(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=cmd_dp)


def _add_bench(p):
    p.description = ("Without arguments: series_phev on NEDC, WLTC 3b, FTP-75, HWFET; "
                     "microcab_h2ev on 8 x UDC and Artemis urban; han_agv on its AGV cycle; "
                     "parallel_p2 on NEDC, WLTC 3b and UDDS; power_split on UDDS and HWFET; "
                     "every applicable strategy and the DP bound. Prints a table and writes "
                     "CSV, JSON, Parquet (with pyarrow), a Markdown table and plots.")
    p.add_argument("--vehicles", help="comma-separated presets (default: the seed vehicles, "
                   "parallel_p2 and power_split)")
    p.add_argument("--cycles", help="comma-separated cycles for every vehicle (default: each "
                   "vehicle's own)")
    p.add_argument("--strategies", help=f"comma-separated strategies (default: all that "
                   f"apply): {_strategy_names()}")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--nx", type=int, default=None, help="SOC-only DP SOC grid points "
                   "(default 1001)")
    p.add_argument("--nu", type=int, default=None, help="SOC-only DP APU power levels "
                   "(default 101)")
    p.add_argument("--max-memory-gb", type=float, default=None,
                   help="refuse a DP grid estimated above this memory (default 2 GiB)")
    _add_vehicle_set(p)
    p.add_argument("--out", default="bench-results", help="output folder (default bench-results)")
    _add_dpi(p)
    p.add_argument("--resume", action="store_true",
                   help="keep the (vehicle, cycle) pairs already in OUT/rows.jsonl from an "
                        "interrupted run with the same inputs, run the rest")
    p.add_argument("--objective", default="fuel",
                   help="'fuel' (default) or 'fuel+ageing:w=W': ECMS, A-ECMS and the SOC-only "
                        "DP minimise fuel + W x the ageing's equivalent fuel (docs/ageing.md); "
                        "the table adds that objective [kg] and the gap is on it")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_bench)


def _add_sweep(p):
    p.description = ("Runs the grid of --param values on each cycle (in parallel), writes a "
                     "tidy table and a heat map or Pareto plot. Component parameters are "
                     "written section.field (battery.capacity_ah).")
    p.add_argument("--vehicle", default="series_phev", help="preset (default series_phev)")
    p.add_argument("--strategy", default="thermostatic",
                   help=f"strategy (default thermostatic): {_strategy_names()}")
    p.add_argument("--param", action="append", metavar="NAME=lo:hi:n",
                   help="swept parameter, n values from lo to hi, or NAME=a,b,c (repeatable)")
    p.add_argument("--cycles", default="NEDC", help="comma-separated cycles (default NEDC)")
    p.add_argument("--objective", default="fuel_corrected",
                   choices=["fuel_corrected", "consumption"],
                   help="what the 'best' line and the plot's star minimise, as the mean over "
                        "the cycles (default fuel_corrected: SOC-corrected consumption)")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", help="Dask scheduler address, tcp://HOST:PORT")
    p.add_argument("--dask-workers", type=int, help="start a local Dask cluster of N workers")
    p.add_argument("--out", default="sweep-results", help="output folder")
    _add_dpi(p)
    p.add_argument("--resume", action="store_true",
                   help="keep the batches already in OUT/rows.jsonl from an interrupted run "
                        "with the same inputs, run the rest")
    p.add_argument("--max-runs", type=int, default=None,
                   help="refuse a sweep of more runs (grid points x cycles; default 200000)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_sweep)


def _add_vehicles(p):
    p.description = ("Without arguments: list the presets. 'ems vehicles show NAME' prints "
                     "every parameter with its source.")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="preset name or TOML path")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_vehicles)


def _add_strategies(p):
    p.description = ("Without arguments: list the registered strategies with the powertrains "
                     "they drive and their parameters. 'ems strategies show NAME' prints each "
                     "parameter's type, unit, range, default and meaning: what --param "
                     "accepts.")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    p.add_argument("name", nargs="?", help="strategy name")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_strategies)


PRECOMPILE_COLUMNS = (("group", "group", "{}"), ("status", "status", "{}"),
                      ("wall_time_s", "wall [s]", "{:.1f}"), ("what", "kernels", "{}"))


def cmd_precompile(args) -> int:
    from ems.precompile import precompile
    groups = [g.strip() for g in args.groups.split(",") if g.strip()] if args.groups else None
    rows = precompile(groups, jobs=args.jobs, force=args.force)
    _emit(args, rows, PRECOMPILE_COLUMNS)
    return 1 if any(r["status"].startswith("failed") for r in rows) else 0


def _add_precompile(p):
    from ems.precompile import GROUPS
    p.description = ("Compile numba's kernels ahead of use, each group once, in parallel "
                     "processes (a fresh install otherwise compiles on first use, one core "
                     "per process, for minutes). Groups already in the cache are skipped. "
                     "Groups: " + "; ".join(f"{g.name} ({g.what})" for g in GROUPS) + ".")
    p.add_argument("--groups", help="comma-separated groups (default: all)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--force", action="store_true", help="run cached groups too")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_precompile)


def _add_compare_forward(p):
    from ems.forward.cli import add_compare_forward
    add_compare_forward(p)


def _add_diagnose(p):
    from ems.diagnosis.cli import add_diagnose
    add_diagnose(p)


def _add_synth(p):
    from ems.diagnosis.cli import add_synth
    add_synth(p)


#: Every command: its one-line help (shown by ``ems --help``) and the function that adds its
#: description and options. Only the command that runs gets its options (and imports what
#: they name), so ``ems --help`` and ``ems --version`` import no command.
COMMANDS = {
    "cycles": ("list the bundled drive cycles, or show one", _add_cycles),
    "simulate": ("simulate one vehicle on one cycle under one strategy", _add_simulate),
    "dp": ("the cycle-optimal fuel (DP lower bound) and gaps to it", _add_dp),
    "bench": ("benchmark strategies x cycles x vehicles against the DP bound (the main job)",
              _add_bench),
    "sweep": ("tuning and sizing sweeps over strategy and component parameters", _add_sweep),
    "vehicles": ("list the vehicle presets, or show one with sources", _add_vehicles),
    "strategies": ("list the strategies, or show one's parameters", _add_strategies),
    "compare-forward": ("quasi-static against forward-dynamic, difference by cause",
                        _add_compare_forward),
    "diagnose": ("compare a measured run with the model, name the cause, extend the model",
                 _add_diagnose),
    "synth": ("write synthetic measured data with a hidden effect", _add_synth),
    "precompile": ("compile the numba kernels ahead of use, in parallel (a fresh install)",
                   _add_precompile),
}


def _requested_command(argv) -> str | None:
    """The sub-command named on the line (the first word that is not an option)."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``ems`` parser; with ``argv``, only the command it names gets its options.

    Without ``argv`` every command is complete (for tests and documentation).
    """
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
    wanted = None if argv is None else _requested_command(argv)
    for name, (summary, add) in COMMANDS.items():
        p = sub.add_parser(name, help=summary)
        if argv is None or name == wanted:
            add(p)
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


def _interpreted_first_run(args, argv) -> int | None:
    """A one-run command on a cold cache: run it interpreted (ems.first_run); None to go on.

    The interpreted run's output is passed on as it is; if that process fails
    unexpectedly (not a user's error), nothing of it is shown and the run
    compiles here instead.
    """
    if args.command != "simulate":
        return None
    import warnings

    from ems.first_run import interpreted_first_run
    from ems.presets import load_vehicle

    def cycle_steps():
        with warnings.catch_warnings():  # the run itself says them
            warnings.simplefilter("ignore")
            return len(_vehicle_and_cycle(args)[1].time_s)  # bad input is refused here, first
    # The cycle is read only on a cold cache (the run reads it again).
    done = interpreted_first_run(args.command, argv, load_vehicle(args.vehicle).kind,
                                 cycle_steps)
    if done is None:
        return None
    if done.returncode in (0, EXIT_INPUT, EXIT_INTERRUPTED):
        sys.stdout.write(done.stdout)
        sys.stderr.write(done.stderr)
        sys.stdout.flush()
        return done.returncode
    print(f"ems {args.command}: the interpreted run failed (status {done.returncode}); "
          "compiling the kernels in this run instead", file=sys.stderr, flush=True)
    return None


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
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    prefix = f"ems {args.command}: "
    import warnings

    def note(message, category, filename, lineno, file=None, line=None):
        # A library warning (a cycle's ignored columns, ...) as one line, not a source dump.
        print(f"{prefix}note: {_one_line(message)}", file=sys.stderr)
    try:
        child = None if debug else _interpreted_first_run(args, argv)  # --debug: compiled
        if child is not None:
            return child
        from ems.coldstart import announce
        from ems.first_run import interpreted
        if not interpreted():
            announce(args.command)  # what compiles, and about how long, on a cold cache
        with warnings.catch_warnings():
            warnings.showwarning = note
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
