"""The simulation loop of the power-split (THS) hybrid, its KPIs and the ECMS tuning.

``simulate_power_split(vehicle, cycle, "ps_ecms", equivalence_factor=2.6)``
builds the plant (:func:`ems.powertrains.power_split.build_power_split_plant`,
cycle-only part and engine line once), runs the supervisor in one compiled loop
(:func:`run_power_split_steps`: the decision of the supervisor's ``ps_code``,
then :func:`~ems.powertrains.power_split.power_split_step`) and returns an
:class:`ems.simulate.Result` with the power-split signals and KPIs.

Supervisors (``POWER_SPLIT_STRATEGIES``): ``ps_rules``
(:mod:`ems.strategies.power_split_rules`), ``ps_ecms`` and ``ps_aecms``
(:mod:`ems.strategies.power_split_ecms`), and the imposed plan of the DP's
forward pass (code 3, :class:`ImposedPowerSplit`).
"""

from __future__ import annotations


import numpy as np
from numba import njit

from ems.ageing import run_ageing_kpis
from ems.cycles import DriveCycle, load as load_cycle
from ems.errors import EmsInputError, checked_soc
from ems.kpis import charge_energy_j, fuel_kpis
from ems.layout import N_BATTERY_OUT
from ems.powertrains.power_split import (CODE_TEXT, N_CONTROL, N_DRIVE_OUT, N_SIGNALS, N_STATE,
                                         S_PWHEEL, S_TLOSS, SIGNALS, SOC, U_ENGINE_SPEED,
                                         U_ENGINE_TORQUE, U_MODE, PowerSplitPlant,
                                         build_power_split_plant, power_split_step)
from ems.views import borrowed, keep_alive
from ems.result import Result, kind_strategy, plant_result, resolve_vehicle
from ems.strategies.power_split_ecms import PowerSplitAECMS, PowerSplitECMS, ps_ecms_decide
from ems.strategies.power_split_rules import PowerSplitRules, ps_rules_decide

RULES, ECMS, IMPOSED = 1, 2, 3

#: The power-split supervisors by name.
POWER_SPLIT_STRATEGIES = {cls.name: cls for cls in (PowerSplitRules, PowerSplitECMS,
                                                     PowerSplitAECMS)}


class ImposedPowerSplit:
    """Replay a plan of controls (n, 3) in the ``U_*`` slots: mode, engine speed, torque."""

    name = "imposed"
    ps_code = IMPOSED
    applies_to = ("power_split",)

    def __init__(self, controls, name="imposed"):
        self.controls = np.ascontiguousarray(controls, dtype=float)
        if self.controls.ndim != 2 or self.controls.shape[1] != N_CONTROL:
            raise EmsInputError("an imposed power-split plan is (n, 3): mode, engine speed "
                                "[rad/s], engine torque [N m]", parameter="controls")
        self.name = name
        self.params = np.zeros(1)
        self.memory = np.zeros(1)

    def reset(self, plant, initial_soc):
        """Check the plan's length against the cycle."""
        if self.controls.shape[0] != plant.demand.n_steps:
            raise EmsInputError(f"the plan has {self.controls.shape[0]} steps, the cycle "
                                f"{plant.demand.n_steps}", parameter="controls")


@njit(cache=True, error_model="numpy")
def run_power_split_steps(code, params, memory, controls, fuel_w, battery_w, engine_w, engine_t,
                          modes, drive_code, line_p, line_w, time_s, x0, dt_s, speed, ring_w,
                          ring_dw, ring_t, aux, ds, es, ew, et, efuel, elw, elt, m1w, m1t, m1tab,
                          m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4, sig_out,
                          states, codes):
    """The compiled loop: decide (by ``code``), step the plant, log; every step of the cycle."""
    n = dt_s.size
    x = x0.copy()
    states[0] = x
    u = np.zeros(N_CONTROL)
    xn = np.empty(x.size)
    width = max(N_DRIVE_OUT, N_BATTERY_OUT)
    work = np.empty((2, width))
    scratch = np.empty(width)
    # The arguments borrowed once, and the local arrays with their owners kept to the end
    # (as in ems.simulate_parallel.run_parallel_steps, which says why).
    controls, fuel_w = borrowed(controls), borrowed(fuel_w)
    battery_w, engine_w = borrowed(battery_w), borrowed(engine_w)
    engine_t, modes = borrowed(engine_t), borrowed(modes)
    drive_code, line_p = borrowed(drive_code), borrowed(line_p)
    line_w, time_s = borrowed(line_w), borrowed(time_s)
    dt_s, speed = borrowed(dt_s), borrowed(speed)
    ring_w, ring_dw = borrowed(ring_w), borrowed(ring_dw)
    ring_t, aux = borrowed(ring_t), borrowed(aux)
    ds, es, ew, et = borrowed(ds), borrowed(es), borrowed(ew), borrowed(et)
    efuel, elw, elt, m1w = borrowed(efuel), borrowed(elw), borrowed(elt), borrowed(m1w)
    m1t, m1tab, m1lw, m1lt = borrowed(m1t), borrowed(m1tab), borrowed(m1lw), borrowed(m1lt)
    m2w, m2t, m2tab, m2lw = borrowed(m2w), borrowed(m2t), borrowed(m2tab), borrowed(m2lw)
    m2lt, b0, b1, b2 = borrowed(m2lt), borrowed(b0), borrowed(b1), borrowed(b2)
    b3, b4, sig_out, states = borrowed(b3), borrowed(b4), borrowed(sig_out), borrowed(states)
    params, memory = borrowed(params), borrowed(memory)
    owners = (x, u, xn, work, scratch)
    x, u, xn = borrowed(x), borrowed(u), borrowed(xn)
    work, scratch = borrowed(work), borrowed(scratch)
    for k in range(n):
        if code == RULES:
            ps_rules_decide(k, time_s[k] - dt_s[k], x, dt_s, speed, ring_w, ring_dw, ring_t,
                            aux, line_p, line_w, ds, es, ew, et, efuel, elw, elt, m1w, m1t,
                            m1tab, m1lw, m1lt, m2w, m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4,
                            params, memory, u, work[0], scratch)
        elif code == ECMS:
            ps_ecms_decide(k, time_s[k], x, dt_s, speed, fuel_w, battery_w, engine_w, engine_t,
                           modes, drive_code, b0, b1, b2, b3, b4, params, memory, u, scratch)
        else:
            u[U_MODE] = controls[k, U_MODE]
            u[U_ENGINE_SPEED] = controls[k, U_ENGINE_SPEED]
            u[U_ENGINE_TORQUE] = controls[k, U_ENGINE_TORQUE]
        codes[k] = power_split_step(x, u, k, dt_s, speed, ring_w, ring_dw, ring_t, aux, ds, es,
                                    ew, et, efuel, elw, elt, m1w, m1t, m1tab, m1lw, m1lt, m2w,
                                    m2t, m2tab, m2lw, m2lt, b0, b1, b2, b3, b4, sig_out[k], xn,
                                    work)
        x[:] = xn
        states[k + 1] = x
    keep_alive(owners)


def run_power_split(plant: PowerSplitPlant, supervisor, initial_soc: float) -> Result:
    """Run a power-split ``supervisor`` on a built plant; the :class:`~ems.simulate.Result`."""
    d = plant.demand
    n = d.n_steps
    code = int(getattr(supervisor, "ps_code", 0) or 0)
    if code not in (RULES, ECMS, IMPOSED):
        raise EmsInputError(f"strategy '{supervisor.name}' does not drive a power-split hybrid "
                            f"(its strategies: {', '.join(sorted(POWER_SPLIT_STRATEGIES))})",
                            parameter="strategy")
    supervisor.reset(plant, initial_soc)
    controls = supervisor.controls if code == IMPOSED else np.zeros((1, N_CONTROL))
    sig = np.zeros((n, N_SIGNALS))
    states = np.empty((n + 1, N_STATE))
    codes = np.zeros(n, dtype=np.int64)
    x0 = plant.initial_state(initial_soc)
    if code == ECMS:
        t = plant.candidates(supervisor.levels)
        tables = (t.fuel_power_w, t.battery_power_w, t.engine_speed_rad_s, t.engine_torque_nm,
                  t.mode, t.code)
    else:
        z = np.zeros((1, 1))
        zi = np.zeros((1, 1), dtype=np.int64)
        tables = (z, z, z, z, zi, zi)
    run_power_split_steps(code, supervisor.params, supervisor.memory, controls, *tables,
                          *plant.line_arrays, d.time_s, x0, *plant.arrays, sig, states, codes)
    sig[:, S_TLOSS] = d.transmission_loss_w
    sig[:, S_PWHEEL] = d.wheel_power_w
    return power_split_result(plant, supervisor.name, sig, states, codes)


def machine_loss_j(signals, dt_s, machine: str) -> float:
    """Energy lost in ``machine`` ("mg1" or "mg2") over a run [J]: electrical minus shaft power."""
    return float(np.sum((signals[f"{machine}_power_w"] - signals[f"{machine}_speed_rad_s"]
                         * signals[f"{machine}_torque_nm"]) * dt_s))


def power_split_kpis(plant: PowerSplitPlant, signals, states, codes) -> dict:
    """Fuel, SOC, engine use, losses and feasibility of a power-split run (units in the keys)."""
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
           "engine_energy_j": float(np.sum(signals["engine_speed_rad_s"]
                                           * signals["engine_torque_nm"] * d.dt_s)),
           "battery_energy_j": float(np.sum(signals["battery_power_w"] * d.dt_s)),
           "mg1_loss_j": machine_loss_j(signals, d.dt_s, "mg1"),
           "mg2_loss_j": machine_loss_j(signals, d.dt_s, "mg2"),
           "friction_brake_j": float(np.sum(signals["friction_brake_w"] * d.dt_s))}
    out.update(fuel_kpis(v, fuel_kg, km))
    # The battery's ageing (ems.ageing: life fraction, throughput, capacity loss); the
    # state's SOC and temperature slots are the ageing pass's.
    out.update(run_ageing_kpis(signals, states, d.dt_s, v))
    return out


def power_split_result(plant: PowerSplitPlant, strategy_name: str, sig, states, codes) -> Result:
    """The :class:`~ems.simulate.Result` of a power-split run from its arrays."""
    return plant_result(plant, strategy_name, sig, states, codes, SIGNALS, SOC, power_split_kpis)


def get_power_split_strategy(strategy, **params):
    """A power-split supervisor from its registered name (parameters checked), or an object."""
    return kind_strategy(strategy, "power_split", "power-split hybrid", POWER_SPLIT_STRATEGIES, **params)


def simulate_power_split(vehicle, cycle, strategy="ps_rules", *, initial_soc=None,
                         plant: PowerSplitPlant | None = None, **params) -> Result:
    """Simulate a power-split vehicle on a cycle under one of its supervisors (module docstring)."""
    if plant is None:
        vehicle = resolve_vehicle(vehicle)
        cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
        plant = build_power_split_plant(vehicle, cycle)
    soc0 = checked_soc(plant.vehicle.initial_soc if initial_soc is None else initial_soc)
    return run_power_split(plant, get_power_split_strategy(strategy, **params), soc0)


__all__ = ["ImposedPowerSplit", "POWER_SPLIT_STRATEGIES", "machine_loss_j", "power_split_kpis",
           "power_split_result", "run_power_split", "run_power_split_steps",
           "simulate_power_split"]
