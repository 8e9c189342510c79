"""Tuning and sizing sweeps: a grid of strategy and component parameters over cycles.

A parameter is either a strategy parameter (``soc_on``) or a component
field written ``section.field`` (``battery.capacity_ah``, ``body.mass_kg``),
swept as ``lo:hi:n`` (n values, ends included) or as a comma list. The
grid runs in batches of up to 100 runs on one (component variant, cycle), so
each batch builds its plant once and runs its strategy variants on it
through the compiled loop; batches go to local worker processes or to a Dask cluster
(``distributed``), and the rows come back in the grid's order whatever
ran where, so local and distributed runs give identical tables.
"""

from __future__ import annotations

import itertools
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from ems.errors import EmsInputError
from ems.workers import pool_context, share_cores

COMPONENT_SECTIONS = ("body", "battery", "transmission", "auxiliary", "regen", "tank")
#: Runs per batch sent to a worker.
BATCH = 100


def parse_values(spec: str, name: str) -> list[float]:
    """``"0.3:0.6:4"`` -> [0.3, 0.4, 0.5, 0.6]; ``"1,2,5"`` -> [1, 2, 5]."""
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            count = int(n)
            if count < 1:
                raise ValueError
            return [float(v) for v in np.linspace(float(lo), float(hi), count)]
        return [float(v) for v in spec.split(",")]
    except ValueError:
        raise EmsInputError(f"parameter {name}: expected lo:hi:n or a comma list of numbers, "
                            f"got {spec!r}", parameter=name) from None


def parse_params(items) -> dict[str, list[float]]:
    """``["soc_on=0.3:0.5:3", ...]`` -> {name: values}."""
    out = {}
    for item in items or []:
        name, sep, spec = item.partition("=")
        if not sep or not name:
            raise EmsInputError(f"expected NAME=lo:hi:n, got {item!r}", parameter="--param")
        out[name.strip()] = parse_values(spec.strip(), name.strip())
    if not out:
        raise EmsInputError("give at least one --param NAME=lo:hi:n", parameter="--param")
    return out


def _vehicle_variant(vehicle, changes: dict):
    for key, value in changes.items():
        section, _, field = key.partition(".")
        if section not in COMPONENT_SECTIONS or getattr(vehicle, section, None) is None:
            raise EmsInputError(f"cannot sweep '{key}': sections are "
                                f"{', '.join(COMPONENT_SECTIONS)} (present on this vehicle)",
                                parameter=key)
        part = getattr(vehicle, section)
        names = [f.name for f in fields(part)]
        if field not in names:
            import difflib
            hint = difflib.get_close_matches(field, names, n=1)
            tip = f"; did you mean '{section}.{hint[0]}'?" if hint else ""
            raise EmsInputError(f"'{key}' is not a field of {section}{tip}", parameter=key)
        vehicle = replace(vehicle, **{section: replace(part, **{field: value})})
    return vehicle


def run_batch(vehicle_name, cycle_name, strategy, component_changes, strategy_grid,
              initial_soc=None):
    """Rows of one batch: one plant, all strategy variants."""
    from ems import cycles
    from ems.bench import _consumption, _soc_correction
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.simulate import run
    from ems.strategies import get_strategy

    vehicle = _vehicle_variant(load_vehicle(vehicle_name), component_changes)
    cycle = cycles.load(cycle_name)
    plant = build_plant(vehicle, cycle)
    soc0 = vehicle.initial_soc if initial_soc is None else initial_soc
    rows = []
    for params in strategy_grid:
        row = {**component_changes, **params, "cycle": cycle.name}
        try:
            k = run(plant, get_strategy(strategy, **params), soc0, summary=True)
        except EmsInputError as exc:
            rows.append({**row, "feasible": False, "status": str(exc)})
            continue
        value, unit = _consumption(k, vehicle)
        rows.append({**row, "consumption": value, "unit": unit, "final_soc": k["final_soc"],
                     "fuel_corrected": value + _soc_correction(vehicle, k, plant),
                     "apu_starts": k["apu_starts"], "apu_on_fraction": k["apu_on_fraction"],
                     "feasible": k["feasible"],
                     "status": "ok" if k["feasible"] else k["first_infeasible"]})
    return rows


def run_sweep(vehicle, strategy, params: dict, cycles, *, initial_soc=None, jobs=1,
              scheduler=None, dask_workers=None, progress=True):
    """All rows of the sweep, in grid order.

    Parameters
    ----------
    vehicle, strategy : str
        Preset and registered strategy.
    params : dict of name -> list of values
        Strategy parameters and ``section.field`` component parameters.
    cycles : sequence of str
    jobs : int
        Local worker processes.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``).
    dask_workers : int, optional
        Start a local Dask cluster with this many workers.
    """
    from ems.strategies import REGISTRY
    if strategy not in REGISTRY:
        raise EmsInputError(f"unknown strategy '{strategy}'", parameter="--strategy")
    comp_names = [n for n in params if "." in n]
    strat_names = [n for n in params if "." not in n]
    comp_grid = [dict(zip(comp_names, combo))
                 for combo in itertools.product(*(params[n] for n in comp_names))]
    strat_grid = [dict(zip(strat_names, combo))
                  for combo in itertools.product(*(params[n] for n in strat_names))]
    # Check every name once, before any work is sent out: a typo must not
    # come back as a table of failed runs.
    from ems.presets import load_vehicle
    from ems.strategies import get_strategy
    _vehicle_variant(load_vehicle(vehicle), comp_grid[0])
    get_strategy(strategy, **strat_grid[0])
    # Batches of at most BATCH runs on one plant: big enough that scheduling
    # costs little against sub-millisecond runs, small enough to spread.
    chunks = [strat_grid[i:i + BATCH] for i in range(0, len(strat_grid), BATCH)]
    batches = [(vehicle, c, strategy, comp, chunk, initial_soc)
               for comp in comp_grid for c in cycles for chunk in chunks]
    results = [None] * len(batches)

    def note(i):
        if progress:
            print(f"\r[{i + 1}/{len(batches)} batches of up to {BATCH} runs]",
                  end="", file=sys.stderr, flush=True)

    if scheduler or dask_workers:
        from dask.distributed import Client, LocalCluster
        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=int(dask_workers), threads_per_worker=1,
                                   processes=True, host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        try:
            futures = [client.submit(run_batch, *b, pure=False) for b in batches]
            for i, f in enumerate(futures):
                results[i] = f.result()
                note(i)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    elif jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, initializer=share_cores, initargs=(jobs,),
                                 mp_context=pool_context()) as pool:
            futures = [pool.submit(run_batch, *b) for b in batches]
            for i, f in enumerate(futures):
                results[i] = f.result()
                note(i)
    else:
        for i, b in enumerate(batches):
            results[i] = run_batch(*b)
            note(i)
    if progress:
        print(file=sys.stderr)
    return [row for rows in results for row in rows]


def write_sweep(rows, folder, params, objective="fuel_corrected") -> list[Path]:
    """Tidy CSV (and Parquet when pyarrow is installed), heat map or Pareto plot."""
    import csv
    from ems.bench import unit_named
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    named = [unit_named(r) for r in rows]
    keys = list(dict.fromkeys(k for r in named for k in r))
    out = [folder / "sweep.csv"]
    with out[0].open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(named)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
        pq.write_table(pa.Table.from_pylist(named), folder / "sweep.parquet")
        out.append(folder / "sweep.parquet")
    except ImportError:
        pass
    from ems.plotting import plot_sweep, save_figure
    # 2 parameters: heat map; 1: objective against the parameter per cycle; more: vs APU starts.
    name = {2: "heatmap.png", 1: "objective.png"}.get(len(params), "pareto.png")
    if rows:
        out.append(save_figure(plot_sweep(rows, params, objective), folder / name))
    return out


def best_row(rows, params, objective="fuel_corrected"):
    """The parameter set with the lowest mean objective over cycles (feasible on all)."""
    groups: dict = {}
    for r in rows:
        key = tuple(r[n] for n in params)
        groups.setdefault(key, []).append(r)
    best = None
    for key, rs in groups.items():
        if all(r.get("feasible") for r in rs):
            score = float(np.mean([r[objective] for r in rs]))
            if best is None or score < best[1]:
                best = (key, score)
    return None if best is None else {**dict(zip(params, best[0])), objective: best[1]}
