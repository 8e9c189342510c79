"""The ``ems bench`` rows of a parallel (P2) or power-split hybrid: its strategies, gaps, DP.

:func:`ems.bench.run_pair` hands a ``parallel`` or ``power_split`` vehicle here
(the kind's plant, strategies, tuning and DP: :data:`KINDS`). The rows have
the benchmark's fields: the P2 strategies (``p2_ecms`` with its constant s
tuned to charge sustaining on the cycle, ``p2_aecms`` started from that s,
``p2_rules``), each with the DP re-solved at its final SOC
(:func:`ems.dp.parallel.solve_parallel`) and the gap, then the
charge-sustaining DP bound. The APU columns hold the engine's on-time and
starts. The SOC-corrected consumption is :func:`ems.kpis.soc_correction`'s
(the one definition: the chemical energy between the final and the initial SOC
priced at the engine's best brake efficiency); the gap at equal final SOC needs
no correction.
"""

from __future__ import annotations

import time

from ems.errors import EmsInputError
from ems.kpis import consumption, soc_correction

#: The P2 strategies benchmarked when the requested list names none.
P2_STRATEGIES = ("p2_ecms", "p2_aecms", "p2_rules")
#: The power-split strategies benchmarked when the requested list names none.
POWER_SPLIT_STRATEGIES = ("ps_ecms", "ps_aecms", "ps_rules")


def _kind_functions(kind):
    """(build plant, run, tune ECMS, solve DP, default strategies, ECMS names, DP control text)."""
    if kind == "power_split":
        from ems.dp.power_split import solve_power_split
        from ems.powertrains.power_split import build_power_split_plant
        from ems.simulate_power_split import run_power_split
        from ems.tuning import tune_power_split_ecms
        return (build_power_split_plant, run_power_split, tune_power_split_ecms,
                solve_power_split, POWER_SPLIT_STRATEGIES, ("ps_ecms", "ps_aecms"),
                "engine off / line power")
    from ems.dp.parallel import solve_parallel
    from ems.powertrains.parallel import build_parallel_plant
    from ems.simulate_parallel import run_parallel
    from ems.tuning import tune_parallel_ecms
    return (build_parallel_plant, run_parallel, tune_parallel_ecms, solve_parallel,
            P2_STRATEGIES, ("p2_ecms", "p2_aecms"), "gear x level")


def _names(name, label, dp_bound):
    """The row's ``strategy`` (the registry name, or ``dp_bound`` for the DP row) and
    ``label`` (the table's text)."""
    return {"strategy": dp_bound if name is None else name, "label": label}


def _dp_takes_ageing(solve_dp) -> bool:
    """Whether the kind's DP prices ageing (an ``ageing_weight`` keyword)."""
    import inspect
    return "ageing_weight" in inspect.signature(solve_dp).parameters


def run_pair_parallel(vehicle, cycle_name, strategies, initial_soc=None, nx=None, nu=None, *,
                      dp_bound="dp_bound", ageing_weight=0.0):
    """All rows of one (P2 vehicle, cycle): strategies, then the DP bound.

    ``dp_bound``: the DP row's ``strategy`` (``ems.bench.DP_BOUND``, passed in so that
    this module does not import the bench that calls it). ``ageing_weight`` w > 0
    (``ems bench --objective fuel+ageing:w=...``): the strategies that declare an
    ``ageing_weight`` minimise fuel + w x battery ageing (the ECMS tuned with it),
    every row reports that objective J [kg], and the gap is on J where the kind's DP
    prices ageing too (else no gap: a fuel-only DP is no bound of J).
    """
    from ems import cycles
    from ems.objective import objective_kg
    from ems.strategies import REGISTRY, get_strategy
    from ems.strategies.parameters import declared

    (build_plant, run_kind, tune_ecms, solve_dp, defaults, ecms_names,
     control_text) = _kind_functions(vehicle.kind)
    nx = 1001 if nx is None else nx
    levels = 21 if nu is None else nu
    cycle = cycles.load(cycle_name)
    base = {"vehicle": vehicle.name, "cycle": cycle.name}
    plant = build_plant(vehicle, cycle)
    soc0 = vehicle.initial_soc if initial_soc is None else initial_soc
    names = [s for s in strategies
             if vehicle.kind in getattr(REGISTRY.get(s), "applies_to", ())]
    names = names or list(defaults)
    # The DP's grid error on these small packs: the final window (one grid spacing of
    # SOC or more) and the level spacing; the gap is reported with the band of the
    # series DP's default grid.
    from ems.dp.gap import SOC_GRID_ERROR_PERCENT
    band = SOC_GRID_ERROR_PERCENT
    w = float(ageing_weight)
    dp_ageing = {"ageing_weight": w} if w > 0.0 and _dp_takes_ageing(solve_dp) else {}
    # The DP of these kinds minimises fuel + w x ageing over the same candidates as the
    # ECMS, the friction brakes alone and each gear's regeneration among them
    # (ems.dp.hybrid): under an ageing price it is a bound of J, and the gap is on J.
    gap_on_j = w == 0.0 or bool(dp_ageing)
    no_bound = "no gap on J: this kind's DP is fuel-only (not a bound of fuel + ageing)"
    rows = []
    tuned_s = None
    for name in names:
        params = {}
        extra = ({"ageing_weight": w} if w > 0.0 and any(
            p.name == "ageing_weight" for p in declared(REGISTRY[name])) else {})
        t0 = time.perf_counter()
        try:
            if name in ecms_names:
                if tuned_s is None:
                    tuned_s = tune_ecms(plant, soc0, levels=levels,
                                        **extra)["equivalence_factor"]
                params = {"equivalence_factor": tuned_s, "levels": levels}
            t0 = time.perf_counter()
            result = run_kind(plant, get_strategy(name, **params, **extra), soc0)
        except EmsInputError as exc:
            rows.append({**base, **_names(name, name, dp_bound), "status": f"error: {exc}"})
            continue
        wall = time.perf_counter() - t0
        k = result.kpis
        value, unit = consumption(vehicle, k)
        label = name + (f" (s={params['equivalence_factor']:.3f})" if params else "")
        row = {**base, **_names(name, label, dp_bound), **params, "consumption": value,
               "unit": unit,
               "final_soc": k["final_soc"],
               "consumption_corrected": value + soc_correction(vehicle, k),
               "apu_on_fraction": k["engine_on_fraction"],
               "apu_starts": k["engine_starts"],
               "battery_capacity_loss_percent": k.get("battery_capacity_loss_percent"),
               "objective_kg": objective_kg(k, vehicle, w), "wall_time_s": wall,
               "status": "ok" if result.feasible else "infeasible: " + k["first_infeasible"]}
        if result.feasible and not gap_on_j:
            row["status"] += "; " + no_bound
        elif result.feasible:
            try:
                dp = solve_dp(None, plant=plant, nx=nx, levels=levels,
                              final_soc=k["final_soc"], initial_soc=soc0, **dp_ageing)
                row["dp_at_final_soc"] = consumption(vehicle, dp.kpis)[0]
                d_kg = objective_kg(dp.kpis, vehicle, w)
                row["gap_percent"] = (100 * (row["objective_kg"] / d_kg - 1) if d_kg > 0
                                      else None)
                row["grid_error_percent"] = band
                lo, hi = dp.final_window
                row["status"] += (f"; DP final SOC {dp.kpis['final_soc']:.4f} (window "
                                  f"{lo:.4f}..{hi:.4f})")
            except EmsInputError as exc:
                row["status"] += f"; no DP at this final SOC: {exc}"
        rows.append(row)
    t0 = time.perf_counter()
    final_low = None
    try:
        dp = solve_dp(None, plant=plant, nx=nx, levels=levels, initial_soc=soc0, **dp_ageing)
        final_low = dp.final_window[0]
        k = dp.kpis
        value, unit = consumption(vehicle, k)
        grid = "x".join(str(g) for g in dp.grid)
        rows.append({**base, **_names(None, f"DP bound ({grid}, {control_text})", dp_bound),
                     "dp_grid": grid, "consumption": value, "unit": unit,
                     "final_soc": k["final_soc"],
                     "consumption_corrected": value + soc_correction(vehicle, k),
                     "apu_on_fraction": k["engine_on_fraction"], "apu_starts": k["engine_starts"],
                     "battery_capacity_loss_percent": k.get("battery_capacity_loss_percent"),
                     "objective_kg": objective_kg(k, vehicle, w),
                     "dp_at_final_soc": value, "gap_percent": 0.0,
                     "wall_time_s": time.perf_counter() - t0,
                     "status": "ok" if gap_on_j else "ok; " + no_bound})
        # No "_soc" trace: the bench's SOC plot re-runs the strategies with the series
        # plant's loop (ems.bench._plots); the gap plot covers these rows.
    except EmsInputError as exc:
        rows.append({**base, **_names(None, "DP bound", dp_bound), "status": f"error: {exc}"})
    rows.append(_candidate_bound_row(base, vehicle, plant, soc0, levels, rows, dp_bound,
                                     final_low))
    return rows


def _candidate_bound_row(base, vehicle, plant, soc0, levels, rows, dp_bound, final_low):
    """The convex bound of the kind (:mod:`ems.convex.candidates`), at the DP's final window.

    Its ``strategy`` is ``convex_bound`` (``ems.bench.CONVEX_BOUND``); no gap (a bound,
    not a strategy), fuel only (its relaxation has no ageing term).
    """
    from ems.convex.candidates import candidate_bound
    from ems.kpis import fuel_kpis
    dp = next((r for r in rows if r.get("strategy") == dp_bound and "consumption" in r), None)
    t0 = time.perf_counter()
    try:
        # At the least final SOC of the charge-sustaining DP's window (the SOC itself
        # without a DP row).
        sol = candidate_bound(plant, soc0, final_soc=soc0 if final_low is None else final_low,
                              levels=levels)
    except EmsInputError as exc:
        return {**base, "strategy": "convex_bound", "label": "convex bound",
                "status": f"error: {exc}"}
    km = plant.demand.distance_m / 1000.0
    value, unit = consumption(vehicle, fuel_kpis(vehicle, sol.fuel_kg, km))
    vs_dp = (f" {100 * (value / dp['consumption'] - 1):+.1f} % vs DP"
             if dp and dp["consumption"] > 0 else "")
    return {**base, "strategy": "convex_bound",
            "label": f"convex bound (candidate envelope, s={sol.equivalence_factor:.3f})",
            "consumption": value, "unit": unit, "objective_kg": sol.fuel_kg,
            "dp_at_final_soc": dp["consumption"] if dp else None,
            "wall_time_s": time.perf_counter() - t0,
            "status": f"ok: lower bound of fuel{vs_dp} (dual of the per-step envelope)"}
