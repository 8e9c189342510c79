"""Variable-step check of the fixed-step forward model through ``scipy.integrate.solve_ivp``.

The same driver, wheel-to-bus chain and plant step as :mod:`ems.forward.loop`,
written as a continuous-time right-hand side and integrated by an adaptive
Runge-Kutta method between supervisor samples (the control, the gear and the
reference's slope change only there, so each interval is smooth). It is a
reference for the fixed-step integrator, not a production path: the
right-hand side runs in Python (about a second per NEDC).

The battery's derivatives come from the plant step itself: a step of
``h = 1e-6 s`` gives (x(t + h) - x(t)) / h, exact for the SOC and the lumped
temperature (both Euler-linear in the step) and within h / tau of the RC
voltage, so no battery equation is written twice.

Discrete events (APU start-up timer, compressor latch) and the APU's own
lags are not part of this check: it accepts only dynamics with those
switched off (the driver, the vehicle and the battery states are what an
adaptive step can check).
"""

from __future__ import annotations

import numpy as np

from ems.components.auxiliaries import auxiliary_power_w
from ems.cycles import DriveCycle, load as load_cycle
from ems.errors import EmsInputError, checked_soc
from ems.forward.drivetrain import accel_at_force, accel_at_torque_limit
from ems.forward.params import DriverParams, ForwardDynamics, pack_driver
from ems.layout import (DRIVE_OUT_ELECTRICAL_POWER, DRIVE_OUT_LIMIT, DRIVE_OUT_TORQUE_REQUEST,
                        DRIVER_BRAKE_FORCE, DRIVER_FEEDFORWARD, DRIVER_KI, DRIVER_KP,
                        DRIVER_PERFECT, N_CONTROL, N_DRIVE_OUT)
from ems.layout import (IVP_BUS_ENERGY, IVP_DISTANCE, IVP_ERROR_INTEGRAL, IVP_ERROR_SQUARED,
                        IVP_FUEL, IVP_SOC, IVP_SPEED, IVP_TEMP, IVP_V_RC, N_IVP, N_WORK_COLUMNS,
                        N_WORK_ROWS)
from ems.powertrains.drivetrain import drivetrain_point, pack_drivetrain, wheel_force_n
from ems.powertrains.plant import (N_SIGNALS, N_STATE, S_FUEL, S_UBATT, SOC, TEMP, V_RC,
                                   build_plant, plant_step)
from ems.simulate import DEFAULT_STRATEGY, resolve_vehicle
from ems.strategies.base import Observation, check_applies, get_strategy

_H = 1e-6
_UNSUPPORTED = ("genset_ramp", "genset_inertia", "apu_start", "fuel_cell_lag", "compressor_limit")


def _plant_state(y):
    """The plant state (``ems.powertrains.plant``: SOC, RC voltage, temperature; APU off) in
    the ODE state ``y`` (slots ``ems.layout.IVP_*``)."""
    x = np.zeros(N_STATE)
    x[SOC], x[V_RC], x[TEMP] = y[IVP_SOC], y[IVP_V_RC], y[IVP_TEMP]
    return x


def simulate_forward_ivp(vehicle, cycle, strategy=None, *, driver=None, dynamics=None,
                         initial_soc=None, method="RK45", rtol=1e-8, atol=1e-10,
                         **strategy_params) -> dict:
    """Integrate the forward model with ``solve_ivp`` (adaptive step) for checking.

    Parameters
    ----------
    vehicle, cycle, strategy, initial_soc, **strategy_params
        As :func:`ems.forward.simulate_forward`.
    driver : DriverParams, optional
        Default: the PI driver.
    dynamics : ForwardDynamics, optional
        Default ``ForwardDynamics.off(supervisor_preview=False)``; the APU
        dynamics must be off (see the module docstring).
    method, rtol, atol
        Passed to ``scipy.integrate.solve_ivp``.

    Returns
    -------
    dict
        ``fuel_kg``, ``final_soc``, ``final_v_rc_v``, ``final_temp_k``,
        ``speed_error_rms_kmh``, ``driven_distance_km``, ``bus_energy_j``,
        ``rhs_evaluations``.
    """
    from scipy.integrate import solve_ivp

    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    driver = DriverParams() if driver is None else driver
    dynamics = ForwardDynamics.off(supervisor_preview=False) if dynamics is None else dynamics
    on = [name for name in _UNSUPPORTED if getattr(dynamics, name)]
    if on:
        raise EmsInputError(f"the solve_ivp check integrates driver, vehicle and battery only; "
                            f"switch off {', '.join(on)}", parameter="dynamics")
    if vehicle.kind == "conventional":
        raise EmsInputError("the solve_ivp check needs a battery (bev, series, fuel_cell)",
                            parameter="vehicle.kind")
    veh = pack_drivetrain(vehicle)
    plant = build_plant(vehicle, cycle)
    drv = pack_driver(driver, vehicle.body.mass_kg)
    soc0 = checked_soc(vehicle.initial_soc if initial_soc is None else initial_soc)
    if strategy is None:
        strategy = DEFAULT_STRATEGY[vehicle.kind]
    supervisor = get_strategy(strategy, **strategy_params)
    check_applies(supervisor, vehicle)
    supervisor.reset(plant, soc0)
    d = plant.demand
    t_c, v_c = cycle.time_s, cycle.speed_mps
    grade_c = np.zeros(t_c.size) if cycle.grade_rad is None else cycle.grade_rad
    out = np.empty(N_DRIVE_OUT)
    sig = np.empty(N_SIGNALS)
    xn = np.empty(N_STATE)
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    u = np.zeros(N_CONTROL)
    calls = [0]
    s, ratios, mw, mt, mtab, mlw, mlt = veh

    def rhs(t, y, k):
        calls[0] += 1
        a_ref = (v_c[k + 1] - v_c[k]) / (t_c[k + 1] - t_c[k])
        v_ref = v_c[k] + a_ref * (t - t_c[k])
        grade = grade_c[k] + (grade_c[k + 1] - grade_c[k]) * (t - t_c[k]) / (t_c[k + 1] - t_c[k])
        gear = int(d.gear[k])
        dy = np.zeros_like(y)
        if drv[DRIVER_PERFECT] > 0.5:
            v, a = v_ref, a_ref
        else:
            v = y[IVP_SPEED]
            err = v_ref - v
            a = (drv[DRIVER_FEEDFORWARD] * a_ref + drv[DRIVER_KP] * err
                 + drv[DRIVER_KI] * y[IVP_ERROR_INTEGRAL])
            saturated = False
            force = wheel_force_n(v, a, grade, s)
            if force > 0.0:
                if ratios[gear] <= 0.0:
                    a = accel_at_force(v, 0.0, grade, 0.0, s)
                    saturated = True
                else:
                    drivetrain_point(v, a, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt, out)
                    if out[DRIVE_OUT_TORQUE_REQUEST] > out[DRIVE_OUT_LIMIT]:
                        a = accel_at_torque_limit(v, a, grade, gear, 0.0, s, ratios, mw, mt,
                                                  mtab, mlw, mlt, out)
                        saturated = True
            elif force < -drv[DRIVER_BRAKE_FORCE]:
                a = accel_at_force(v, -drv[DRIVER_BRAKE_FORCE], grade, 0.0, s)
                saturated = True
            if v <= 0.0 and a < 0.0:
                a = 0.0
            dy[IVP_ERROR_INTEGRAL] = 0.0 if saturated else err
            dy[IVP_ERROR_SQUARED] = err * err
        drivetrain_point(v, a, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt, out)
        p_bus = out[DRIVE_OUT_ELECTRICAL_POWER] + float(auxiliary_power_w(vehicle.auxiliary, t))
        x = _plant_state(y)
        plant_step(x, u, p_bus, _H, *plant.arrays, sig, xn, work)
        dy[IVP_SPEED] = a
        dy[IVP_SOC] = (xn[SOC] - x[SOC]) / _H
        dy[IVP_V_RC] = (xn[V_RC] - x[V_RC]) / _H
        dy[IVP_TEMP] = (xn[TEMP] - x[TEMP]) / _H
        dy[IVP_FUEL] = sig[S_FUEL]
        dy[IVP_BUS_ENERGY] = p_bus
        dy[IVP_DISTANCE] = v
        return dy

    x0 = plant.initial_state(soc0)
    y = np.zeros(N_IVP)
    y[IVP_SPEED] = v_c[0]
    y[IVP_SOC], y[IVP_V_RC], y[IVP_TEMP] = x0[SOC], x0[V_RC], x0[TEMP]
    u_batt = 0.0
    p_measured = 0.0
    for k in range(d.n_steps):
        p_obs = float(d.bus_power_w[k]) if dynamics.supervisor_preview else p_measured
        state = _plant_state(y)
        obs = Observation(k, float(d.time_s[k]), float(y[IVP_SOC]), p_obs, state, u_batt)
        u[:] = np.asarray(supervisor.step(obs), dtype=float)
        e_bus = y[IVP_BUS_ENERGY]
        sol = solve_ivp(rhs, (t_c[k], t_c[k + 1]), y, method=method, rtol=rtol, atol=atol,
                        args=(k,))
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed in step {k}: {sol.message}")
        y = sol.y[:, -1].copy()
        p_measured = (y[IVP_BUS_ENERGY] - e_bus) / (t_c[k + 1] - t_c[k])
        u_batt = float(sig[S_UBATT])
    duration = t_c[-1] - t_c[0]
    return {"fuel_kg": float(y[IVP_FUEL]), "final_soc": float(y[IVP_SOC]),
            "final_v_rc_v": float(y[IVP_V_RC]), "final_temp_k": float(y[IVP_TEMP]),
            "speed_error_rms_kmh": float(np.sqrt(max(y[IVP_ERROR_SQUARED], 0.0) / duration)
                                         * 3.6),
            "driven_distance_km": float(y[IVP_DISTANCE] / 1000.0),
            "bus_energy_j": float(y[IVP_BUS_ENERGY]),
            "rhs_evaluations": calls[0]}
