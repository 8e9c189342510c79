"""The simulation loop of the parallel (P2) hybrid, its KPIs and the ECMS tuning.

``simulate_parallel(vehicle, cycle, "p2_ecms", equivalence_factor=2.6)``
builds the P2 plant (:func:`ems.powertrains.parallel.build_parallel_plant`,
cycle-only part once), runs the supervisor in one compiled loop
(:func:`run_parallel_steps`: the decision of the supervisor's
``p2_code``, then :func:`~ems.powertrains.parallel.parallel_step`) and
returns an :class:`ems.simulate.Result` with the P2 signals and KPIs.

Supervisors (``PARALLEL_STRATEGIES``): ``p2_rules``
(:mod:`ems.strategies.parallel_rules`), ``p2_ecms`` and ``p2_aecms``
(:mod:`ems.strategies.parallel_ecms`), and the imposed plan of the DP's
forward pass (code 3, :class:`ImposedParallel`).
"""

from __future__ import annotations


import numpy as np
from numba import njit

from ems.ageing import run_ageing_kpis
from ems.cycles import DriveCycle, load as load_cycle
from ems.errors import EmsInputError, checked_soc
from ems.kpis import charge_energy_j, fuel_kpis
from ems.layout import N_BATTERY_OUT
from ems.powertrains.parallel import (CODE_TEXT, N_CONTROL, N_DRIVE_OUT, N_SIGNALS, N_STATE,
                                      S_GEAR, S_PWHEEL, S_TLOSS, SIGNALS,
                                      SOC, U_ENGINE_TORQUE, U_GEAR, U_MODE, ParallelPlant,
                                      build_parallel_plant, parallel_step)
from ems.views import borrowed, keep_alive
from ems.result import Result, kind_strategy, plant_result, resolve_vehicle
from ems.strategies.parallel_ecms import ParallelAECMS, ParallelECMS, p2_ecms_decide
from ems.strategies.parallel_rules import ParallelRules, p2_rules_decide

RULES, ECMS, IMPOSED = 1, 2, 3

#: The P2 supervisors by name.
PARALLEL_STRATEGIES = {cls.name: cls for cls in (ParallelRules, ParallelECMS, ParallelAECMS)}


class ImposedParallel:
    """Replay a plan of controls (n, 3): gear, engine torque [N m], mode (code 3)."""

    name = "imposed"
    p2_code = IMPOSED
    applies_to = ("parallel",)

    def __init__(self, controls, name="imposed"):
        self.controls = np.ascontiguousarray(controls, dtype=float)
        if self.controls.ndim != 2 or self.controls.shape[1] != N_CONTROL:
            raise EmsInputError("an imposed P2 plan is (n, 3): gear, engine torque, mode",
                                parameter="controls")
        self.name = name
        self.params = np.zeros(1)
        self.memory = np.zeros(1)

    def reset(self, plant, initial_soc):
        """Check the plan's length against the cycle."""
        if self.controls.shape[0] != plant.demand.n_steps:
            raise EmsInputError(f"the plan has {self.controls.shape[0]} steps, the cycle "
                                f"{plant.demand.n_steps}", parameter="controls")


@njit(cache=True, error_model="numpy")
def run_parallel_steps(code, params, memory, controls, fuel_w, battery_w, torque, modes,
                       drive_code, time_s, x0, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds,
                       es, ew, et, efuel, elw, elt, mw, mt, mtab, mlw, mlt, b0, b1, b2, b3, b4,
                       sig_out, states, codes):
    """The compiled loop: decide (by ``code``), step the plant, log; every step of the cycle."""
    n = dt_s.size
    x = x0.copy()
    states[0] = x
    u = np.zeros(N_CONTROL)
    xn = np.empty(x.size)
    work = np.empty((2, max(N_DRIVE_OUT, N_BATTERY_OUT)))
    dwork = np.empty((2, max(N_DRIVE_OUT, N_BATTERY_OUT)))
    # The arguments the loop passes down, borrowed once (ems.views): each call would
    # otherwise count the references of some thirty arrays, more than the step's
    # arithmetic costs. The caller owns them for the whole call; the local arrays' owners
    # are kept to the end (numba releases a local after its last use).
    controls, fuel_w = borrowed(controls), borrowed(fuel_w)
    battery_w, torque = borrowed(battery_w), borrowed(torque)
    modes, drive_code = borrowed(modes), borrowed(drive_code)
    time_s, dt_s = borrowed(time_s), borrowed(dt_s)
    speed, shaft_w = borrowed(speed), borrowed(shaft_w)
    shaft_dw, shaft_t = borrowed(shaft_dw), borrowed(shaft_t)
    aux, ds, es, ew = borrowed(aux), borrowed(ds), borrowed(es), borrowed(ew)
    et, efuel, elw, elt = borrowed(et), borrowed(efuel), borrowed(elw), borrowed(elt)
    mw, mt, mtab, mlw = borrowed(mw), borrowed(mt), borrowed(mtab), borrowed(mlw)
    mlt, b0, b1, b2 = borrowed(mlt), borrowed(b0), borrowed(b1), borrowed(b2)
    b3, b4, sig_out, states = borrowed(b3), borrowed(b4), borrowed(sig_out), borrowed(states)
    params, memory = borrowed(params), borrowed(memory)
    owners = (x, u, xn, work, dwork)
    x, u, xn, work, dwork = borrowed(x), borrowed(u), borrowed(xn), borrowed(work), borrowed(dwork)
    for k in range(n):
        if code == RULES:
            p2_rules_decide(k, time_s[k] - dt_s[k], x, speed, shaft_w, shaft_dw, shaft_t, ds,
                            es, ew, et, efuel, elw, elt, mw, mt, mtab, mlw, mlt, params, memory,
                            u, dwork)
        elif code == ECMS:
            p2_ecms_decide(k, time_s[k], x, dt_s, speed, fuel_w, battery_w, torque, modes,
                           drive_code, b0, b1, b2, b3, b4, params, memory, u, dwork[1])
        else:
            u[U_GEAR] = controls[k, U_GEAR]
            u[U_ENGINE_TORQUE] = controls[k, U_ENGINE_TORQUE]
            u[U_MODE] = controls[k, U_MODE]
        codes[k] = parallel_step(x, u, k, dt_s, speed, shaft_w, shaft_dw, shaft_t, aux, ds, es,
                                 ew, et, efuel, elw, elt, mw, mt, mtab, mlw, mlt, b0, b1, b2, b3,
                                 b4, sig_out[k], xn, work)
        x[:] = xn
        states[k + 1] = x
    keep_alive(owners)


def run_parallel(plant: ParallelPlant, supervisor, initial_soc: float) -> Result:
    """Run a P2 ``supervisor`` on a built plant; the :class:`~ems.simulate.Result` of the run."""
    d = plant.demand
    n = d.n_steps
    supervisor.reset(plant, initial_soc)
    code = int(getattr(supervisor, "p2_code", 0))
    controls = supervisor.controls if code == IMPOSED else np.zeros((1, 3))
    sig = np.zeros((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    x0 = plant.initial_state(initial_soc)
    if code not in (RULES, ECMS, IMPOSED):
        raise EmsInputError(f"strategy '{supervisor.name}' does not drive a parallel hybrid (P2 "
                            f"strategies: {', '.join(sorted(PARALLEL_STRATEGIES))})",
                            parameter="strategy")
    if code == ECMS:
        t = plant.candidates(supervisor.levels)
        tables = (t.fuel_power_w, t.battery_power_w, t.engine_torque_nm, t.mode, t.code)
    else:
        z = np.zeros((1, 1, 1))
        zi = np.zeros((1, 1, 1), dtype=np.int64)
        tables = (z, z, z, zi, zi)
    run_parallel_steps(code, supervisor.params, supervisor.memory, controls, *tables, d.time_s,
                       x0, *plant.arrays, sig, states, codes)
    gear = sig[:, S_GEAR].astype(np.int64) - 1
    sig[:, S_TLOSS] = d.transmission_loss_w[gear, np.arange(n)]
    sig[:, S_PWHEEL] = d.wheel_power_w
    return parallel_result(plant, supervisor.name, sig, states, codes)


def parallel_kpis(plant: ParallelPlant, signals, states, codes) -> dict:
    """Fuel, SOC, engine use and feasibility of a P2 run (units in the keys)."""
    d = plant.demand
    v = plant.vehicle
    fuel_kg = float(np.sum(signals["fuel_rate_kg_s"] * d.dt_s))
    km = d.distance_m / 1000.0
    on = signals["engine_on"] > 0.5
    bad = np.flatnonzero(codes != 0)
    first = None
    if bad.size:
        k = int(bad[0])
        first = (f"step {k + 1} (t = {d.time_s[k]:g} s): {CODE_TEXT.get(int(codes[k]), '?')}; "
                 f"{bad.size} infeasible steps")
    out = {"distance_km": km, "initial_soc": float(states[0, SOC]),
           "final_soc": float(states[-1, SOC]), "feasible": not bad.size,
           "infeasible_steps": int(bad.size), "first_infeasible": first,
           "engine_on_fraction": float(np.mean(on)) if on.size else 0.0,
           "engine_starts": int(np.sum(on[1:] & ~on[:-1]) + (1 if on.size and on[0] else 0)),
           "battery_charge_change_j": -charge_energy_j(v.battery, states[0, SOC],
                                                       states[-1, SOC]),
           "fuel_energy_j": float(np.sum(signals["fuel_power_w"] * d.dt_s)),
           "battery_energy_j": float(np.sum(signals["battery_power_w"] * d.dt_s)),
           "motor_loss_j": float(np.sum((signals["motor_power_w"] - signals["motor_speed_rad_s"]
                                         * signals["motor_torque_nm"]) * d.dt_s)),
           "friction_brake_j": float(np.sum(signals["friction_brake_w"] * d.dt_s))}
    out.update(fuel_kpis(v, fuel_kg, km))
    # The battery's ageing (ems.ageing: life fraction, throughput, capacity loss); the
    # state's SOC and temperature slots are the ageing pass's.
    out.update(run_ageing_kpis(signals, states, d.dt_s, v))
    return out


def parallel_result(plant: ParallelPlant, strategy_name: str, sig, states, codes) -> Result:
    """The :class:`~ems.simulate.Result` of a P2 run from its arrays."""
    return plant_result(plant, strategy_name, sig, states, codes, SIGNALS, SOC, parallel_kpis)


def get_parallel_strategy(strategy, **params):
    """A P2 supervisor from its registered name (parameters checked), or an object as given."""
    return kind_strategy(strategy, "parallel", "parallel hybrid", PARALLEL_STRATEGIES, **params)


def simulate_parallel(vehicle, cycle, strategy="p2_rules", *, initial_soc=None,
                      plant: ParallelPlant | None = None, **params) -> Result:
    """Simulate a P2 vehicle on a cycle under a P2 supervisor (module docstring)."""
    if plant is None:
        vehicle = resolve_vehicle(vehicle)
        cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
        plant = build_parallel_plant(vehicle, cycle)
    soc0 = checked_soc(plant.vehicle.initial_soc if initial_soc is None else initial_soc)
    return run_parallel(plant, get_parallel_strategy(strategy, **params), soc0)


__all__ = ["ImposedParallel", "PARALLEL_STRATEGIES", "parallel_kpis", "parallel_result",
           "run_parallel", "run_parallel_steps", "simulate_parallel"]
