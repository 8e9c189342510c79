"""The simulation loop: it owns time and logging.

``simulate(vehicle, cycle, strategy)`` builds the plant (cycle-only demand
once, then the compiled step), runs the supervisor step by step and returns
a frozen :class:`Result` with time series and KPIs. Built-in supervisors run
inside one compiled loop; any other object implementing
:class:`~ems.strategies.Supervisor` runs in the Python loop, which calls the
same compiled plant step (``loop="python"`` forces it, as the reference).
"""

from __future__ import annotations

import time as _time
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ems.cycles import DriveCycle, load as load_cycle
from ems.errors import EmsInputError, checked_soc
from ems.kpis import SUMMARY_SIGNALS, compute_kpis
from ems.powertrains.plant import (SOC, N_SIGNALS, N_STATE, S_UBATT, SIGNALS, Plant, build_plant,
                                   plant_step)
from ems.result import Result, resolve_vehicle  # re-exported: ems.simulate.Result
from ems.strategies.base import Observation, check_applies, get_strategy
from ems.strategies.dispatch import check_compiled, literal_code, run_steps

#: Strategy used when none is named.
DEFAULT_STRATEGY = {"series": "thermostatic", "fuel_cell": "fixed_power", "bev": "battery_only",
                    "conventional": None}

DEMAND_SIGNALS = ("speed_mps", "acceleration_mps2", "gear", "wheel_power_w", "shaft_speed_rad_s",
                  "shaft_torque_nm", "transmission_loss_w", "rotor_kinetic_w", "friction_brake_w",
                  "motor_loss_w", "untransmitted_wheel_w", "motor_power_w", "auxiliary_power_w",
                  "bus_power_w", "engine_fuel_power_w")


# The compiled loop lives beside the dispatch (ems.strategies.dispatch.run_steps).
_run_compiled = run_steps


def _run_python(supervisor, plant: Plant, x0, p_bus, sig_out, x_out, codes):
    d = plant.demand
    x = x0.copy()
    x_out[0] = x
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    u_batt = 0.0
    for k in range(d.n_steps):
        obs = Observation(k, float(d.time_s[k]), float(x[SOC]), float(p_bus[k]), x.copy(),
                          u_batt)
        u = np.asarray(supervisor.step(obs), dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise EmsInputError(f"supervisor '{supervisor.name}' returned {u!r} at step {k}; "
                                "expected a finite (mode, a, b) control", parameter="strategy")
        codes[k] = plant_step(x, u, float(p_bus[k]), float(d.dt_s[k]), *plant.arrays,
                              sig, xn)
        u_batt = float(sig[S_UBATT])
        sig_out[k] = sig
        x[:] = xn
        x_out[k + 1] = x


def loop_arrays(plant: Plant, supervisor, x0, code=None, *, bus_power_w=None):
    """The step loop alone: a reset ``supervisor`` on ``plant`` from the full state ``x0``.

    Parameters
    ----------
    code : int or None
        The supervisor's checked ``compiled_code``
        (:func:`ems.strategies.dispatch.check_compiled`): the compiled loop;
        None: the Python loop (``supervisor.step`` at every step).
    bus_power_w : ndarray, optional
        The DC-bus demand the loop uses instead of the plant's [W] (a
        diagnosis knob on the motor's efficiency).

    Returns
    -------
    sig : ndarray (n, N_SIGNALS), states : ndarray (n + 1, N_STATE), codes : ndarray (n,)
    """
    d = plant.demand
    n = d.n_steps
    p_bus = d.bus_power_w if bus_power_w is None else np.ascontiguousarray(bus_power_w, float)
    sig = np.empty((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    if code is not None:
        _run_compiled(literal_code(code), supervisor.params, supervisor.memory, x0, p_bus, d.dt_s,
                      d.time_s, *plant.arrays, sig, states, codes)
    else:
        _run_python(supervisor, plant, x0, p_bus, sig, states, codes)
    return sig, states, codes


def _freeze(arrays: dict) -> Mapping:
    for a in arrays.values():
        a.setflags(write=False)
    return MappingProxyType(arrays)


def simulate(vehicle, cycle, strategy=None, *, initial_soc=None, loop="auto",
             **strategy_params) -> Result:
    """Simulate a vehicle on a cycle under a supervisor.

    Parameters
    ----------
    vehicle : Vehicle, str or path
        A vehicle, a preset name (``"series_phev"``) or a TOML file.
    cycle : DriveCycle, str or path
        A cycle, a bundled name (``"NEDC"``) or a file.
    strategy : str or Supervisor, optional
        Registered name (see ``ems.strategies.REGISTRY``) or an object;
        default :data:`DEFAULT_STRATEGY` for the vehicle's kind.
    initial_soc : float, optional
        Initial SOC [-]; default the vehicle's.
    loop : {"auto", "compiled", "python"}
        ``auto`` uses the compiled loop for built-in supervisors.
    **strategy_params
        Parameters of a named strategy.
    """
    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    if vehicle.kind == "parallel":  # the P2 plant has its own loop and supervisors
        from ems.simulate_parallel import simulate_parallel
        return simulate_parallel(vehicle, cycle, strategy or "p2_rules",
                                 initial_soc=initial_soc, **strategy_params)
    if vehicle.kind == "power_split":  # so has the power-split plant
        from ems.simulate_power_split import simulate_power_split
        return simulate_power_split(vehicle, cycle, strategy or "ps_rules",
                                    initial_soc=initial_soc, **strategy_params)
    soc0 = checked_soc(vehicle.initial_soc if initial_soc is None else initial_soc)
    plant = build_plant(vehicle, cycle)
    if vehicle.kind == "conventional":
        return _conventional_result(vehicle, plant)
    if strategy is None:
        strategy = DEFAULT_STRATEGY[vehicle.kind]
    supervisor = get_strategy(strategy, **strategy_params)
    check_applies(supervisor, vehicle)
    return run(plant, supervisor, soc0, loop=loop)


def run(plant: Plant, supervisor, initial_soc: float, *, loop: str = "auto",
        summary: bool = False):
    """Run ``supervisor`` on an already built plant (reused across runs by sweeps).

    With ``summary=True`` only the headline KPIs are returned (a dict:
    fuel, final SOC, APU on-time and starts, feasibility), without
    assembling the time series: sweeps need nothing else, and building the
    full :class:`Result` costs about as much as the run itself.
    """
    if loop not in ("auto", "compiled", "python"):
        raise EmsInputError(f"loop must be auto, compiled or python, got {loop!r}",
                            parameter="loop")
    x0 = plant.initial_state(initial_soc)
    supervisor.reset(plant, initial_soc)
    code = check_compiled(supervisor) if loop != "python" else None
    if loop == "compiled" and code is None:
        raise EmsInputError(f"strategy '{supervisor.name}' has no compiled form; use "
                            "loop='python'", parameter="loop")
    sig, states, codes = loop_arrays(plant, supervisor, x0, code)
    # A supervisor may report figures of its own run (the MPC: solver
    # failures and solve times); they join the KPIs.
    extra = getattr(supervisor, "run_kpis", None)
    extra = extra() if callable(extra) else {}
    if summary:
        # The summary reads these two signals only (views, no copy).
        plant_signals = {name: sig[:, SIGNALS.index(name)] for name in SUMMARY_SIGNALS}
        return {**compute_kpis(plant, plant_signals, states, codes, summary=True), **extra}
    return _result(plant, supervisor.name, sig, states, codes, extra)


def _demand_signals(d):
    return {name: np.array(getattr(d, name), dtype=float) for name in DEMAND_SIGNALS}


def _result(plant, strategy_name, sig, states, codes, extra_kpis=None) -> Result:
    d = plant.demand
    signals = _demand_signals(d)
    signals.update({name: sig[:, i].copy() for i, name in enumerate(SIGNALS)})
    kpis = compute_kpis(plant, signals, states, codes)
    kpis.update(extra_kpis or {})
    return Result(plant.vehicle.name, plant.cycle.name, strategy_name, plant.cycle.time_s.copy(),
                  states[:, 0].copy(), states, _freeze(signals), codes, MappingProxyType(kpis))


def result_from_arrays(plant: Plant, strategy_name: str, sig, states, codes) -> Result:
    """The :class:`Result` of a run whose loop ran elsewhere (the DP's compiled forward pass).

    ``sig`` (n, N_SIGNALS), ``states`` (n + 1, N_STATE) and ``codes`` (n,)
    as :func:`run` fills them; the KPIs are computed here as for any run.
    """
    return _result(plant, strategy_name, sig, states, codes)


def _conventional_result(vehicle, plant) -> Result:
    d = plant.demand
    n = d.n_steps
    signals = _demand_signals(d)
    engine = vehicle.engine
    zeros = np.zeros(n)
    for name in SIGNALS:
        signals[name] = zeros.copy()
    signals["fuel_power_w"] = d.engine_fuel_power_w.copy()
    signals["fuel_rate_kg_s"] = d.engine_fuel_power_w / engine.fuel_lhv_j_per_kg
    signals["apu_loss_w"] = d.engine_fuel_power_w - d.shaft_speed_rad_s * d.shaft_torque_nm
    signals["apu_on"] = np.ones(n)
    states = np.zeros((n + 1, N_STATE))
    codes = np.where(d.infeasible, 11, 0).astype(np.int64)
    kpis = compute_kpis(plant, signals, states, codes)
    return Result(vehicle.name, plant.cycle.name, "engine", plant.cycle.time_s.copy(),
                  states[:, 0].copy(), states, _freeze(signals), codes, MappingProxyType(kpis))


def timed_simulate(*args, **kwargs):
    """:func:`simulate` and its wall time [s]."""
    start = _time.perf_counter()
    result = simulate(*args, **kwargs)
    return result, _time.perf_counter() - start
