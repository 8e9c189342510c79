"""Fill numba's cache ahead of use: groups of kernels compiled in parallel processes.

numba compiles a kernel on its first call, on one core, and two processes that
call the same cold kernel both compile it. A fresh install (a CI run, a new
virtual environment) therefore pays every compilation once per process that
needs it. :func:`precompile` runs each :data:`GROUPS` entry (small calls of
the public API on a short cycle, so the types are the ones real calls use) in
its own worker process, longest first, ``jobs`` at a time: each kernel
compiles once, on all the cores, and every later process loads it from the
cache (``ems precompile``; the test suite does it before its workers start).

A group whose entry points are all cached already (:func:`ems.coldstart.is_cached`)
is skipped, so a warm cache costs a few index reads. A group that fails is
reported, never raised: warming a cache must not stop the work it speeds up.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Group:
    """Kernels compiled together.

    Attributes
    ----------
    name : str
    what : str
        One line for the table.
    entry_points : tuple of str
        "module:function" of the kernels the group's calls compile (the cache
        check; their callees are compiled into them).
    seconds : float
        About how long the group compiles from a cold cache on one core of the
        2-core benchmark machine [s] (the order: longest first).
    run : callable
        The calls (no arguments).
    """

    name: str
    what: str
    entry_points: tuple
    seconds: float
    run: Callable[[], None]


SHORT = "ECE15"


def series_loops() -> None:
    """The series, fuel-cell, BEV and conventional loops of the built-in supervisors (every
    decision used; no parallel kernel among them)."""
    from ems.simulate import simulate
    for vehicle, strategies in (
            ("series_phev", ("thermostatic", "soc_band", "power_follower", "ecms", "aecms",
                             "battery_only")),
            ("microcab_h2ev", ("microcab", "fixed_power", "load_follower", "soc_band", "ecms")),
            ("bev", (None,)), ("ice_baseline", (None,))):
        for strategy in strategies:
            simulate(vehicle, SHORT, strategy)


def _series_dp() -> None:
    from ems.dp import solve
    solve("series_phev", SHORT, nx=101, nu=21)
    solve("series_phev", SHORT, nx=101, nu=21, start_cost_kg=1e-4)


def _general_dp() -> None:
    from ems.dp.general import solve_general
    solve_general("han_agv", "AGV", nx=51, ny=3, nu=11)


def hybrid_loops() -> None:
    """The P2 and power-split simulation loops of every built-in supervisor (no parallel
    kernel among them: safe to compile beside a DP compilation, ``ems bench``)."""
    from ems.simulate_parallel import simulate_parallel
    from ems.simulate_power_split import simulate_power_split
    for strategy in ("p2_rules", "p2_ecms", "p2_aecms"):
        simulate_parallel("parallel_p2", SHORT, strategy)
    for strategy in ("ps_rules", "ps_ecms", "ps_aecms"):
        simulate_power_split("power_split", SHORT, strategy)


def _hybrid() -> None:
    from ems.dp.parallel import solve_parallel
    from ems.dp.power_split import solve_power_split
    hybrid_loops()
    for solve, vehicle in ((solve_parallel, "parallel_p2"), (solve_power_split, "power_split")):
        solve(vehicle, SHORT, nx=101, levels=7)
        solve(vehicle, SHORT, nx=101, levels=7, start_cost_kg=1e-4)


def _forward() -> None:
    from ems.forward import simulate_forward
    for vehicle, strategy in (("series_phev", "thermostatic"), ("microcab_h2ev", "microcab"),
                              ("bev", None), ("ice_baseline", None)):
        simulate_forward(vehicle, SHORT, strategy, dt_s=0.1)


def _envs() -> None:
    import numpy as np
    from ems.envs import EmsEnv, VectorEmsEnv
    for vehicle in ("series_phev", "parallel_p2", "power_split"):
        env = EmsEnv(vehicle, SHORT)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        venv = VectorEmsEnv(vehicle, SHORT, num_envs=2)
        venv.reset(seed=0)
        venv.step(np.stack([venv.single_action_space.sample() for _ in range(2)]))


def _sweep() -> None:
    from ems import cycles
    from ems.batch import run_summaries
    from ems.powertrains import build_plant
    from ems.presets import load_vehicle
    from ems.strategies import get_strategy
    plant = build_plant(load_vehicle("series_phev"), cycles.load(SHORT))
    run_summaries(plant, [get_strategy("soc_band"), get_strategy("soc_band")], 0.5)


#: The groups. The seconds: each group's wall time in one of two processes from a cold
#: cache, 2026-12-22 on the 2-core benchmark machine (``ems precompile --force``).
GROUPS: tuple[Group, ...] = (
    Group("series", "series, fuel-cell, BEV and conventional loops (every decision used)",
          ("ems.powertrains.drivetrain:drivetrain_points", "ems.strategies.dispatch:run_steps",
           "ems.powertrains.plant:plant_step"), 60.0, series_loops),
    Group("hybrid", "P2 and power-split loops, candidate tables and DPs",
          ("ems.simulate_parallel:run_parallel_steps", "ems.dp.hybrid:_compact",
           "ems.powertrains.power_split:candidate_table"), 105.0, _hybrid),
    Group("series_dp", "the series DP, one layer and with the APU state",
          ("ems.dp.kernels:backward_stages",
           "ems.dp.kernels:boundary_lines"), 85.0, _series_dp),
    Group("forward", "the forward-dynamic loop",
          ("ems.forward.loop:forward_steps",), 20.0, _forward),
    Group("general_dp", "the two-state DP",
          ("ems.dp.general:_stages_fast",), 20.0, _general_dp),
    Group("envs", "the learning environments' stepping",
          ("ems.envs.kernel:step_batch", "ems.envs.engine_kernel:p2_step_batch"), 20.0, _envs),
    Group("sweep", "the batched sweep kernel", ("ems.batch:summary_runs",), 10.0, _sweep),
)


def groups_named(names) -> list[Group]:
    """The :data:`GROUPS` entries called ``names`` (all for None); unknown names are refused."""
    from ems.errors import EmsInputError
    known = {g.name: g for g in GROUPS}
    if names is None:
        return list(GROUPS)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise EmsInputError(f"unknown precompile group(s) {', '.join(unknown)}; known: "
                            f"{', '.join(known)}", parameter="groups")
    return [known[n] for n in names]


def group_is_cached(group: Group) -> bool:
    """Whether numba's cache holds every entry point of ``group`` for the current source."""
    from ems.coldstart import entry_dispatcher, is_cached
    try:
        return all(is_cached(entry_dispatcher(entry)) for entry in group.entry_points)
    except (ImportError, AttributeError):  # an entry point renamed: compile to be sure
        return False


def _run_group(name: str) -> tuple[str, float, str]:
    """Worker: run one group; (name, seconds, error text or "")."""
    import warnings
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    try:
        next(g for g in GROUPS if g.name == name).run()
        return name, time.perf_counter() - t0, ""
    except Exception as exc:  # reported, never raised (module docstring)
        return name, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"


def precompile(groups=None, *, jobs: int = 2, force: bool = False, stream=None) -> list[dict]:
    """Compile the kernels of ``groups`` (default all of :data:`GROUPS`) in ``jobs`` processes.

    Parameters
    ----------
    groups : sequence of str, optional
        Group names (:data:`GROUPS`).
    jobs : int
        Worker processes (the groups run longest first).
    force : bool
        Run groups whose entry points are cached too.
    stream : file, optional
        Progress lines (default ``sys.stderr``).

    Returns
    -------
    list of dict
        Per group: ``group``, ``what``, ``status`` ("compiled", "cached" or
        "failed: ..."), ``wall_time_s``.
    """
    from ems.errors import EmsInputError
    if int(jobs) != jobs or jobs < 1:
        raise EmsInputError(f"jobs must be an integer >= 1, got {jobs}", parameter="jobs")
    stream = sys.stderr if stream is None else stream
    chosen = groups_named(groups)
    rows = {g.name: {"group": g.name, "what": g.what, "status": "cached", "wall_time_s": 0.0}
            for g in chosen}
    todo = sorted((g for g in chosen if force or not group_is_cached(g)),
                  key=lambda g: -g.seconds)
    if not todo:
        return list(rows.values())
    estimate = sum(g.seconds for g in todo) / min(int(jobs), len(todo))
    print(f"ems: compiling {len(todo)} kernel group(s) in {min(int(jobs), len(todo))} "
          f"process(es), about {estimate:.0f} s on a 2-core machine (once; numba caches "
          f"them)", file=stream, flush=True)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    with ProcessPoolExecutor(max_workers=min(int(jobs), len(todo)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_run_group, g.name): g.name for g in todo}
        for future in as_completed(futures):
            try:
                name, seconds, error = future.result()
            except Exception as exc:  # the worker died (a crash in compiled code, a kill)
                name, seconds, error = futures[future], 0.0, f"{type(exc).__name__}: {exc}"
            rows[name]["wall_time_s"] = seconds
            rows[name]["status"] = f"failed: {error}" if error else "compiled"
            print(f"ems: {name}: {rows[name]['status']} in {seconds:.1f} s", file=stream,
                  flush=True)
    return list(rows.values())


__all__ = ["GROUPS", "Group", "group_is_cached", "precompile"]
