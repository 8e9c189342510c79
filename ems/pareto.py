"""The fuel-against-battery-ageing Pareto front, with the DP front as the bound.

``pareto_front(vehicle, cycle, weights)`` solves the SOC-only DP charge
sustaining at every ageing weight w of the objective fuel + w x ageing
(:mod:`ems.objective`) and runs ageing-aware ECMS / A-ECMS at the same weights
(equivalence factor tuned charge sustaining at each weight). Each strategy
point is also given the DP at its own final SOC and weight, so that it is
judged at equal final SOC: for every weight the DP's objective there is the
least any controller can reach (up to the DP's grid error), so no strategy
point can lie below the DP front. ``plot_pareto(points, ax=)`` draws it.
"""

from __future__ import annotations

from ems.errors import EmsInputError

#: The strategies whose cost takes the ageing weight.
AGEING_AWARE = ("ecms", "aecms")
#: Lowest equivalence factor the charge-sustaining tuning searches [-].
TUNING_LOW = 1e-3


def _point(source, w, result, vehicle, **extra) -> dict:
    from ems.kpis import fuel_mass_kg
    from ems.objective import objective_kg
    k = result.kpis
    return {"source": source, "ageing_weight": float(w), "fuel_kg": fuel_mass_kg(k),
            "battery_capacity_loss_percent": k.get("battery_capacity_loss_percent"),
            "final_soc": k["final_soc"], "objective_kg": objective_kg(k, vehicle, w),
            "feasible": bool(result.feasible), **extra}


def pareto_front(vehicle, cycle, weights, *, strategies=AGEING_AWARE, nx=None, nu=None,
                 initial_soc=None, dp_at_final_soc=True, progress=None) -> list[dict]:
    """Points of the fuel / capacity-loss trade-off for the DP and ageing-aware strategies.

    Parameters
    ----------
    vehicle : Vehicle or str
        A series hybrid with an internal-resistance battery (the SOC-only DP).
    cycle : DriveCycle or str
    weights : sequence of float
        Ageing weights w >= 0 (:mod:`ems.objective`), any order.
    strategies : sequence of str
        Among :data:`AGEING_AWARE`.
    nx, nu : int, optional
        DP grid (default 1001 x 101).
    dp_at_final_soc : bool
        Also solve the DP at each strategy point's final SOC and weight
        (``dp_objective_at_final_soc_kg``, ``gap_percent`` on the objective).
    progress : callable, optional
        Called with a line of text per point (e.g. ``print`` to stderr).

    Returns
    -------
    list of dict
        ``source`` ("DP" or the strategy), ``ageing_weight``, ``fuel_kg``,
        ``battery_capacity_loss_percent``, ``final_soc``, ``objective_kg``
        (fuel + w x ageing [kg]), ``feasible``; DP points add ``bound_kg``,
        strategy points ``equivalence_factor`` and, with ``dp_at_final_soc``,
        ``dp_objective_at_final_soc_kg`` and ``gap_percent``. DP points first,
        by increasing weight.
    """
    from ems import cycles
    from ems.ageing import check_ageing_weight
    from ems.dp import solve
    from ems.dp.gap import DEFAULT_NU, DEFAULT_NX, GAP_TOLERANCE
    from ems.objective import objective_kg
    from ems.powertrains import build_plant
    from ems.simulate import resolve_vehicle, run
    from ems.strategies import get_strategy
    from ems.tuning import tune_equivalence_factor

    nx = DEFAULT_NX if nx is None else nx
    nu = DEFAULT_NU if nu is None else nu
    v = resolve_vehicle(vehicle)
    cyc = cycle if not isinstance(cycle, str) else cycles.load(cycle)
    ws = sorted({check_ageing_weight(w) for w in weights})
    if not ws:
        raise EmsInputError("need at least one ageing weight", parameter="weights")
    unknown = [s for s in strategies if s not in AGEING_AWARE]
    if unknown:
        raise EmsInputError(f"strategies without an ageing weight: {', '.join(unknown)}; "
                            f"use {', '.join(AGEING_AWARE)}", parameter="strategies")
    plant = build_plant(v, cyc)
    soc0 = v.initial_soc if initial_soc is None else float(initial_soc)
    say = progress or (lambda text: None)
    points = []
    for w in ws:
        sol = solve(v, cyc, nx=nx, nu=nu, initial_soc=soc0, plant=plant, ageing_weight=w)
        points.append(_point("DP", w, sol.result, v, bound_kg=sol.bound_kg))
        say(f"DP w={w:g}: {points[-1]['fuel_kg']:.4f} kg, "
            f"{points[-1]['battery_capacity_loss_percent']:.3e} %")
    for name in strategies:
        for w in ws:
            # An ageing weight keeps the battery idle, so the charge-sustaining s can
            # fall far below the fuel-only one: search down to TUNING_LOW.
            note = None
            try:
                s = tune_equivalence_factor(v, cyc, initial_soc=soc0, low=TUNING_LOW,
                                            ageing_weight=w)["equivalence_factor"]
            except EmsInputError as exc:
                # At a large weight the ageing term alone keeps the battery near zero
                # current and regeneration ends the cycle above its start whatever s is:
                # the lowest s is the closest; the point is judged at its own final SOC.
                s = TUNING_LOW
                note = f"not charge sustaining at any s: {exc}"
            params = {"equivalence_factor": s, "ageing_weight": w}
            if name == "ecms":
                params["penalty_gain"] = 0.0  # run as tuned
            result = run(plant, get_strategy(name, **params), soc0)
            point = _point(name, w, result, v, equivalence_factor=s)
            if note:
                point["status"] = note
            if dp_at_final_soc and result.feasible:
                try:
                    dp = solve(v, cyc, nx=nx, nu=nu, initial_soc=soc0, plant=plant,
                               final_soc=point["final_soc"], final_tolerance=GAP_TOLERANCE,
                               ageing_weight=w)
                    j = objective_kg(dp.result.kpis, v, w)
                    point["dp_objective_at_final_soc_kg"] = j
                    point["gap_percent"] = 100.0 * (point["objective_kg"] / j - 1.0)
                except EmsInputError as exc:
                    point["status"] = f"no DP at this final SOC: {exc}"
            points.append(point)
            say(f"{name} w={w:g}: {point['fuel_kg']:.4f} kg, "
                f"{point['battery_capacity_loss_percent']:.3e} %")
    return points


#: A strategy point whose final SOC is this far from the DP front's is drawn hollow: it is
#: not comparable with the front in the plane, only with the DP at its own SOC [-].
SOC_MISMATCH = 1e-3


def plot_pareto(points, ax=None, title=None):
    """Fuel [kg] against battery capacity loss [%]: the DP front as a line, strategies as
    markers (hollow where their final SOC is more than :data:`SOC_MISMATCH` from the DP's:
    those compare with the DP at their own SOC, ``gap_percent``, not with the front).
    Returns the Figure (the backend is not changed)."""
    if ax is None:
        from ems.plotting import new_figure
        fig, axes = new_figure(figsize=(6.4, 4.4))
        ax = axes[0, 0]
    else:
        fig = ax.figure
    dp = sorted((p for p in points if p["source"] == "DP"), key=lambda p: p["ageing_weight"])
    if dp:
        ax.plot([p["battery_capacity_loss_percent"] for p in dp], [p["fuel_kg"] for p in dp],
                "k-o", label="DP front (bound)")
        for p in dp:
            ax.annotate(f"w={p['ageing_weight']:g}", (p["battery_capacity_loss_percent"],
                                                      p["fuel_kg"]),
                        textcoords="offset points", xytext=(4, 4), fontsize=7)
    markers = iter("s^vDP*")
    soc_dp = dp[0]["final_soc"] if dp else None
    for name in dict.fromkeys(p["source"] for p in points if p["source"] != "DP"):
        pts = sorted((p for p in points if p["source"] == name), key=lambda p: p["ageing_weight"])
        line, = ax.plot([p["battery_capacity_loss_percent"] for p in pts],
                        [p["fuel_kg"] for p in pts], linestyle=":", marker=next(markers, "o"),
                        label=name)
        off = [p for p in pts if soc_dp is not None
               and abs(p["final_soc"] - soc_dp) > SOC_MISMATCH]
        if off:
            ax.scatter([p["battery_capacity_loss_percent"] for p in off],
                       [p["fuel_kg"] for p in off], s=90, facecolors="white",
                       edgecolors=line.get_color(), marker=line.get_marker(), zorder=3,
                       label=f"{name}: final SOC off the DP's by > {SOC_MISMATCH:g}")
    ax.set_xlabel("battery capacity loss of the run [%]")
    ax.set_ylabel("fuel [kg]")
    ax.set_title(title or "fuel against battery ageing (final SOC: see the points)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


__all__ = ["AGEING_AWARE", "pareto_front", "plot_pareto"]
