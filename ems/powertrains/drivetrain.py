"""The wheel -> transmission -> machine chain for one operating point: written once, compiled.

:func:`drivetrain_point` is the chain both models use: the quasi-static
demand (:func:`ems.powertrains.demand.cycle_demand`, which loops over it
with :func:`drivetrain_points` for every step and gear) and the forward
model (:mod:`ems.forward.loop`, at every fine step from the actual speed and
acceleration). It is built from the components' point kernels, each
equation written once:

* road load: :func:`ems.components.road_load.tractive_force_point_n`;
* transmission: :func:`ems.components.transmission.input_torque_nm`;
* regenerative braking limit: :func:`regen_limited_torque_nm` (here: a rule
  of the powertrain, between transmission and motor);
* motor: :func:`ems.components.electric_machine.machine_power_point_w`,
  ``machine_torque_limit_nm`` and ``machine_feasible``; or, for a vehicle
  whose engine drives the wheels, the engine's fuel kernel
  (:func:`ems.components.engine.engine_fuel_power_w`; the quasi-static demand
  of such a vehicle adds what a real engine does on a vehicle, see
  :func:`ems.components.engine.vehicle_engine_fuel_power_w`).

The scalars and the output row are named in :mod:`ems.layout`
(``DRIVE_*``, ``DRIVE_OUT_*``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.components.electric_machine import (FACTOR, machine_feasible, machine_power_point_w,
                                             machine_torque_limit_nm)
from ems.components.engine import engine_feasible, engine_fuel_power_w
from ems.components.interpolation import interp1
from ems.components.road_load import pack_body, tractive_force_point_n
from ems.components.transmission import input_torque_nm
from ems.layout import (BODY_RADIUS, DRIVE_EFFICIENCY, DRIVE_ENGINE, DRIVE_ENGINE_SCALARS,
                        DRIVE_FACTOR_MAP, DRIVE_IDLE_LOSS, DRIVE_INERTIA, DRIVE_MAX_SPEED,
                        DRIVE_MIN_OUTPUT_SPEED, DRIVE_OUT_ELECTRICAL_POWER, DRIVE_OUT_FEASIBLE,
                        DRIVE_OUT_FORCE, DRIVE_OUT_FRICTION, DRIVE_OUT_FUEL, DRIVE_OUT_LIMIT,
                        DRIVE_OUT_MACHINE_LOSS, DRIVE_OUT_ROTOR, DRIVE_OUT_SPEED,
                        DRIVE_OUT_TORQUE, DRIVE_OUT_TORQUE_REQUEST,
                        DRIVE_OUT_TRANSMISSION_LOSS, DRIVE_OUT_UNTRANSMITTED,
                        DRIVE_OUT_WHEEL_POWER, DRIVE_REGEN_FRACTION, DRIVE_REGEN_MAX_POWER,
                        DRIVE_REGEN_MIN_SPEED, N_BODY_SCALARS, N_DRIVE_OUT, N_DRIVE_SCALARS,
                        N_ENGINE_SCALARS)


def pack_drivetrain(vehicle):
    """Scalars and tables of the chain: (scalars, total ratios, machine tables...).

    The scalars (``DRIVE_*`` of :mod:`ems.layout`) begin with the body's
    (:func:`ems.components.road_load.pack_body`). The machine is the traction
    motor, or for a conventional vehicle the engine (its fuel table and
    full-load curve in the same places, its packed scalars at
    ``DRIVE_ENGINE_SCALARS``). The total ratios are indexed by gear (0:
    neutral).
    """
    tr, regen = vehicle.transmission, vehicle.regen
    s = np.zeros(N_DRIVE_SCALARS)
    s[:N_BODY_SCALARS] = pack_body(vehicle.body)
    ratios = np.concatenate(([0.0], np.asarray(tr.gear_ratios, float))) * tr.final_drive_ratio
    if vehicle.kind == "conventional":
        engine = vehicle.engine
        es, ew, et, efuel, elw, elt = engine.packed()
        s[DRIVE_ENGINE] = 1.0
        s[DRIVE_ENGINE_SCALARS:DRIVE_ENGINE_SCALARS + N_ENGINE_SCALARS] = es
        s[DRIVE_INERTIA] = engine.inertia_kg_m2
        s[DRIVE_MAX_SPEED] = engine.max_speed_rad_s
        tables = (np.asarray(ew, float), np.asarray(et, float), np.ascontiguousarray(efuel, float),
                  np.asarray(elw, float), np.asarray(elt, float))
    else:
        motor = vehicle.motor
        s[DRIVE_INERTIA] = motor.inertia_kg_m2
        s[DRIVE_FACTOR_MAP] = 1.0 if motor.kind == FACTOR else 0.0
        s[DRIVE_MAX_SPEED] = motor.max_speed_rad_s
        tables = (np.asarray(motor.speed_grid_rad_s, float),
                  np.asarray(motor.torque_grid_nm, float),
                  np.ascontiguousarray(motor.table, float),
                  np.asarray(motor.limit_speed_rad_s, float),
                  np.asarray(motor.limit_torque_nm, float))
    s[DRIVE_EFFICIENCY] = tr.efficiency
    s[DRIVE_IDLE_LOSS] = tr.idle_loss_w
    s[DRIVE_MIN_OUTPUT_SPEED] = tr.min_output_speed_rad_s
    s[DRIVE_REGEN_FRACTION] = regen.fraction
    s[DRIVE_REGEN_MIN_SPEED] = regen.min_speed_mps
    s[DRIVE_REGEN_MAX_POWER] = regen.max_power_w
    return (s, ratios) + tables


@njit(cache=True, error_model="numpy", inline="always")
def regen_limited_torque_nm(t_req, w, v_mean, limit, s):
    """Motor torque [N m] after the regenerative-braking limits; the rest is friction braking.

    Braking (``t_req`` < 0): the fraction offered to the motor, at most its
    torque limit and the power bound over the speed, nothing below the
    minimum vehicle speed. Driving torques pass unchanged.
    """
    if not t_req < 0:
        return t_req
    t = t_req * s[DRIVE_REGEN_FRACTION]
    t = max(t, -limit)
    if np.isfinite(s[DRIVE_REGEN_MAX_POWER]):
        t = max(t, -(s[DRIVE_REGEN_MAX_POWER] / max(w, 1e-9)))
    if v_mean < s[DRIVE_REGEN_MIN_SPEED]:
        t = 0.0
    return t


@njit(cache=True, error_model="numpy", inline="always")
def wheel_force_n(v_mean, a, grade, s):
    """Tractive force [N] at mean speed [m/s], acceleration [m/s^2], grade [rad] (rolling
    while v > 0)."""
    return tractive_force_point_n(v_mean, a, grade, v_mean > 0, s)


@njit(cache=True, error_model="numpy", inline="always")
def wheel_point(v_mean, a, grade, s):
    """The wheel side of one point: force [N], speed [rad/s], angular acceleration
    [rad/s^2], torque [N m] and power [W] (independent of the gear)."""
    force = wheel_force_n(v_mean, a, grade, s)
    r = s[BODY_RADIUS]
    return force, v_mean / r, a / r, force * r, force * v_mean


@njit(cache=True, error_model="numpy", inline="always")
def shaft_point(v_mean, force, w_wheel, dw_wheel, t_wheel, p_wheel, gear, s, ratios, mw, mt,
                mtab, mlw, mlt, out):
    """Transmission -> motor (or engine) at one point in ``gear``, from :func:`wheel_point`."""
    gamma = ratios[gear]
    engaged = gamma > 0
    t_in = input_torque_nm(t_wheel, w_wheel, gamma, s[DRIVE_EFFICIENCY], s[DRIVE_IDLE_LOSS],
                           s[DRIVE_MIN_OUTPUT_SPEED])
    w = gamma * w_wheel
    dw = gamma * dw_wheel
    # In neutral the wheel torque is not transmitted (no transmission loss).
    loss = t_in * w - t_wheel * w_wheel if engaged else 0.0
    t_req = t_in + s[DRIVE_INERTIA] * dw
    if s[DRIVE_ENGINE] > 0.5:
        es = s[DRIVE_ENGINE_SCALARS:DRIVE_ENGINE_SCALARS + N_ENGINE_SCALARS]
        t = max(t_req, 0.0)
        fuel = engine_fuel_power_w(w, t, es, mw, mt, mtab)
        p_el = 0.0
        m_loss = 0.0
        feasible = engine_feasible(w, t, es, mlw, mlt)
        limit = interp1(w, mlw, mlt)
    else:
        fuel = 0.0
        limit = machine_torque_limit_nm(w, mlw, mlt)
        t = regen_limited_torque_nm(t_req, w, v_mean, limit, s)
        p_el = machine_power_point_w(w, t, mw, mt, mtab, s[DRIVE_FACTOR_MAP] > 0.5)
        m_loss = p_el - w * t
        feasible = machine_feasible(w, t, limit, s[DRIVE_MAX_SPEED])
    out[DRIVE_OUT_WHEEL_POWER] = p_wheel
    out[DRIVE_OUT_SPEED] = w
    out[DRIVE_OUT_TORQUE] = t
    out[DRIVE_OUT_TRANSMISSION_LOSS] = loss
    out[DRIVE_OUT_ROTOR] = s[DRIVE_INERTIA] * dw * w
    out[DRIVE_OUT_FRICTION] = (t - t_req) * w
    out[DRIVE_OUT_MACHINE_LOSS] = m_loss
    out[DRIVE_OUT_UNTRANSMITTED] = p_wheel if gear == 0 else 0.0
    out[DRIVE_OUT_ELECTRICAL_POWER] = p_el
    out[DRIVE_OUT_TORQUE_REQUEST] = t_req
    out[DRIVE_OUT_FEASIBLE] = 1.0 if feasible else 0.0
    out[DRIVE_OUT_LIMIT] = limit
    out[DRIVE_OUT_FORCE] = force
    out[DRIVE_OUT_FUEL] = fuel


@njit(cache=True, error_model="numpy")
def drivetrain_point(v_mean, a, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt, out):
    """Wheel -> transmission -> motor (or engine) at one point; fills ``out``.

    Parameters
    ----------
    v_mean : float
        Mean vehicle speed over the step [m/s].
    a : float
        Acceleration over the step [m/s^2].
    grade : float
        Road grade [rad].
    gear : int
        Gear (1-based, 0 neutral).
    s, ratios, mw, mt, mtab, mlw, mlt : ndarray
        :func:`pack_drivetrain`.
    out : ndarray (N_DRIVE_OUT,)
        The row ``DRIVE_OUT`` of :mod:`ems.layout`.
    """
    force, w_wheel, dw_wheel, t_wheel, p_wheel = wheel_point(v_mean, a, grade, s)
    shaft_point(v_mean, force, w_wheel, dw_wheel, t_wheel, p_wheel, gear, s, ratios, mw, mt,
                mtab, mlw, mlt, out)


@njit(cache=True, error_model="numpy")
def drivetrain_points(v_mean, a, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt, out):
    """:func:`drivetrain_point` at every step k in ``gear[k]``: ``out[:, k]`` its row."""
    row = np.empty(N_DRIVE_OUT)
    for k in range(v_mean.size):
        drivetrain_point(v_mean[k], a[k], grade[k], gear[k], s, ratios, mw, mt, mtab, mlw, mlt,
                         row)
        for j in range(N_DRIVE_OUT):
            out[j, k] = row[j]


@njit(cache=True, error_model="numpy")
def drivetrain_every_gear(v_mean, a, grade, s, ratios, mw, mt, mtab, mlw, mlt, out):
    """The chain at every step in every gear (0: neutral): ``out[g, :, k]``; the wheel
    side once per step."""
    row = np.empty(N_DRIVE_OUT)
    for k in range(v_mean.size):
        force, w_wheel, dw_wheel, t_wheel, p_wheel = wheel_point(v_mean[k], a[k], grade[k], s)
        for g in range(ratios.size):
            shaft_point(v_mean[k], force, w_wheel, dw_wheel, t_wheel, p_wheel, g, s, ratios,
                        mw, mt, mtab, mlw, mlt, row)
            for j in range(N_DRIVE_OUT):
                out[g, j, k] = row[j]


def _steps(v_mean, a, grade):
    v_mean = np.ascontiguousarray(v_mean, dtype=float)
    grade = np.ascontiguousarray(np.broadcast_to(np.asarray(grade, float), v_mean.shape))
    return v_mean, np.ascontiguousarray(a, dtype=float), grade


def drivetrain_over_steps(packed, v_mean, a, grade, gear):
    """:func:`drivetrain_points` on arrays of n steps; returns the (N_DRIVE_OUT, n) rows
    (each output a contiguous row, ``out[DRIVE_OUT_SPEED]``)."""
    v_mean, a, grade = _steps(v_mean, a, grade)
    gear = np.ascontiguousarray(np.broadcast_to(np.asarray(gear, np.int64), v_mean.shape))
    out = np.empty((N_DRIVE_OUT, v_mean.size))
    drivetrain_points(v_mean, a, grade, gear, *packed, out)
    return out


def drivetrain_in_every_gear(packed, v_mean, a, grade):
    """:func:`drivetrain_every_gear` on arrays of n steps: (gears + 1, N_DRIVE_OUT, n),
    index 0 neutral."""
    v_mean, a, grade = _steps(v_mean, a, grade)
    out = np.empty((packed[1].size, N_DRIVE_OUT, v_mean.size))
    drivetrain_every_gear(v_mean, a, grade, *packed, out)
    return out
