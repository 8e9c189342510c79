"""The cycle-only part of the plant: road load -> transmission -> motor -> DC-bus demand.

Everything here depends on the drive cycle alone, not on the state of
charge or the supervisor's decision, so it is computed once per cycle for
all steps (DynaProg's ``sysfun_ext``): for a motor-driven vehicle the one
compiled chain of :mod:`ems.powertrains.drivetrain` at every step (and every
gear, where the gearbox chooses); for an engine on the wheels the components'
array forms (the engine's on-vehicle behaviour and the torque converter
are per cycle). The step function of
:mod:`ems.powertrains.plant` then only handles battery and APU.

Step k (1..n-1) is the interval (t[k-1], t[k]], driven at the mean speed of
its ends with the backward-difference acceleration (QSS-Toolbox convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.components.auxiliaries import auxiliary_power_w
from ems.components.engine import vehicle_engine_fuel_power_w
from ems.components.road_load import interval_kinematics, wheel_quantities
from ems.components.transmission import input_side, select_gear_least_loss
from ems.cycles import DriveCycle
from ems.errors import EmsInputError
from ems.layout import (DRIVE_OUT_ELECTRICAL_POWER, DRIVE_OUT_FEASIBLE, DRIVE_OUT_FRICTION,
                        DRIVE_OUT_MACHINE_LOSS, DRIVE_OUT_ROTOR, DRIVE_OUT_SPEED,
                        DRIVE_OUT_TORQUE, DRIVE_OUT_TRANSMISSION_LOSS, DRIVE_OUT_UNTRANSMITTED,
                        DRIVE_OUT_WHEEL_POWER)
from ems.powertrains.drivetrain import (drivetrain_in_every_gear, drivetrain_over_steps,
                                        pack_drivetrain)


@dataclass(frozen=True, eq=False)
class Demand:
    """Per-step quantities of a vehicle on a cycle (arrays of n-1 steps).

    Attributes
    ----------
    time_s : ndarray
        End time of each step [s].
    dt_s, speed_mps, acceleration_mps2 : ndarray
        Step length [s], mean speed [m/s], acceleration [m/s^2].
    gear : ndarray of int
        Gear used (0 neutral).
    wheel_power_w : ndarray
        Mechanical power at the wheels [W].
    shaft_speed_rad_s, shaft_torque_nm : ndarray
        Motor (or engine) shaft speed and delivered torque [rad/s], [N m].
    transmission_loss_w, rotor_kinetic_w, friction_brake_w, motor_loss_w : ndarray
        Power into transmission losses, rotor inertia, friction brakes
        (dissipated, >= 0) and motor losses [W].
    untransmitted_wheel_w : ndarray
        Wheel power in neutral (gear 0 while moving), which no source or
        brake supplies: the cycle's gear signal declutches, the trace is
        followed anyway (QSS convention) [W].
    motor_power_w : ndarray
        Motor electrical power, positive when drawn [W].
    auxiliary_power_w : ndarray
        Electrical auxiliaries [W].
    bus_power_w : ndarray
        Power the DC bus must supply: motor plus auxiliaries [W].
    engine_fuel_power_w : ndarray
        Conventional vehicles: engine fuel power [W] (zeros otherwise).
    infeasible : ndarray of bool
        Steps the drivetrain cannot follow.
    reason : list of str
        Why, per infeasible step ('' elsewhere).
    distance_m : float
        Distance of the cycle [m].
    """

    cycle_name: str
    time_s: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    gear: np.ndarray
    wheel_power_w: np.ndarray
    shaft_speed_rad_s: np.ndarray
    shaft_torque_nm: np.ndarray
    transmission_loss_w: np.ndarray
    rotor_kinetic_w: np.ndarray
    friction_brake_w: np.ndarray
    motor_loss_w: np.ndarray
    untransmitted_wheel_w: np.ndarray
    motor_power_w: np.ndarray
    auxiliary_power_w: np.ndarray
    bus_power_w: np.ndarray
    engine_fuel_power_w: np.ndarray
    infeasible: np.ndarray
    reason: list
    distance_m: float

    @property
    def n_steps(self) -> int:
        """Number of steps (samples - 1)."""
        return int(self.dt_s.size)

    def first_infeasible(self) -> str | None:
        """A message for the first step the vehicle cannot follow, or None."""
        bad = np.flatnonzero(self.infeasible)
        if not bad.size:
            return None
        k = bad[0]
        return (f"step {k + 1} (t = {self.time_s[k]:g} s, {self.speed_mps[k] * 3.6:.1f} km/h, "
                f"{self.acceleration_mps2[k]:+.2f} m/s2): {self.reason[k]}; "
                f"{bad.size} infeasible steps in all")


def _gears(vehicle, cycle, moving):
    tr = vehicle.transmission
    n = moving.size
    if not tr.is_manual:
        return np.ones(n, dtype=np.int64), False
    if cycle.gear is not None and tr.gear_rule in ("cycle", "auto"):
        gear = cycle.gear[1:].astype(np.int64)
        above = np.flatnonzero(gear > len(tr.gear_ratios))
        if above.size:  # clipping it would drive in another gear without a word
            k = int(above[0])
            raise EmsInputError(f"cycle {cycle.name} asks for gear {gear[k]} at "
                                f"t = {cycle.time_s[k + 1]:g} s, but the gearbox of "
                                f"{vehicle.name} has {len(tr.gear_ratios)} gears",
                                column="gear", parameter="transmission.gear_ratios")
        from ems.cycles.io import check_neutral
        check_neutral(cycle.speed_mps, cycle.gear, source=f"cycle {cycle.name}",
                      fix=f"the gearbox of {vehicle.name} follows the cycle's gears; set "
                          "transmission.gear_rule = 'least_loss' to let it choose them")
        return gear, False
    if tr.gear_rule == "cycle":
        raise EmsInputError(f"the transmission follows the cycle's gear signal, but cycle "
                            f"{cycle.name} has none; set transmission.gear_rule = "
                            f"'auto' or 'least_loss'", parameter="transmission.gear_rule")
    return None, True


def cycle_demand(vehicle, cycle: DriveCycle) -> Demand:
    """The cycle-only quantities of ``vehicle`` on ``cycle`` (see :class:`Demand`)."""
    dt, v, a = interval_kinematics(cycle.time_s, cycle.speed_mps)
    grade = 0.0 if cycle.grade_rad is None else 0.5 * (cycle.grade_rad[1:] + cycle.grade_rad[:-1])
    moving = v > 0
    n = dt.size
    gear, choose = _gears(vehicle, cycle, moving)
    if vehicle.kind == "conventional":
        w_wheel, dw_wheel, t_wheel, p_wheel = wheel_quantities(vehicle.body, v, a, grade)
        return _conventional(vehicle, cycle, dt, v, a, gear, choose, w_wheel, dw_wheel, t_wheel,
                             p_wheel, moving)

    motor = vehicle.motor
    packed = pack_drivetrain(vehicle)
    # The one wheel -> transmission -> motor chain, at every step (ems.powertrains.drivetrain).
    if choose:
        every = drivetrain_in_every_gear(packed, v, a, grade)
        power = every[1:, DRIVE_OUT_ELECTRICAL_POWER]
        ok = every[1:, DRIVE_OUT_FEASIBLE] > 0.5
        gear = select_gear_least_loss(power, ok, moving)
        out = np.take_along_axis(every, gear[None, None, :], axis=0)[0]
    else:
        out = drivetrain_over_steps(packed, v, a, grade, gear)
    w, t_act = out[DRIVE_OUT_SPEED], out[DRIVE_OUT_TORQUE]
    p_el = out[DRIVE_OUT_ELECTRICAL_POWER]
    feasible = out[DRIVE_OUT_FEASIBLE] > 0.5
    reason = ["" if f else _motor_reason(motor, w[k], t_act[k])
              for k, f in enumerate(feasible)]
    aux = auxiliary_power_w(vehicle.auxiliary, cycle.time_s[1:])
    return Demand(cycle.name, cycle.time_s[1:], dt, v, a, gear, out[DRIVE_OUT_WHEEL_POWER], w,
                  t_act, out[DRIVE_OUT_TRANSMISSION_LOSS], out[DRIVE_OUT_ROTOR],
                  out[DRIVE_OUT_FRICTION], out[DRIVE_OUT_MACHINE_LOSS],
                  out[DRIVE_OUT_UNTRANSMITTED], p_el, aux, p_el + aux, np.zeros(n), ~feasible,
                  reason, cycle.distance_m)


def _motor_reason(motor, w, t):
    if w > motor.max_speed_rad_s:
        return f"motor speed {w:.0f} rad/s above its maximum {motor.max_speed_rad_s:.0f} rad/s"
    return (f"motor torque {t:.1f} N m beyond its limit {float(motor.max_torque_nm(w)):.1f} N m "
            f"at {w:.0f} rad/s")


def _conventional(vehicle, cycle, dt, v, a, gear, choose, w_wheel, dw_wheel, t_wheel, p_wheel,
                  moving):
    engine = vehicle.engine
    tr = vehicle.transmission
    n = dt.size

    def evaluate(g):
        w, dw, t_in, loss_tr = input_side(tr, w_wheel, dw_wheel, t_wheel, g)
        t_eng = t_in + engine.inertia_kg_m2 * dw
        if tr.converter_slip_speed_rad_s > 0:
            # Torque converter slipping (coupling phase): the engine turns faster with
            # the same torque; the slip power is lost in the transmission.
            slipping = (t_eng > 0) & (w < tr.converter_slip_speed_rad_s) & (g == 1)
            w_engine = np.where(slipping, tr.converter_slip_speed_rad_s, w)
            loss_tr = loss_tr + np.where(slipping, t_eng * (w_engine - w), 0.0)
            w = w_engine
        # Braking torque goes to the friction brakes; the engine is in cut-off.
        t_act = np.maximum(t_eng, 0.0)
        fuel, feasible = vehicle_engine_fuel_power_w(engine, w, t_eng, dt, no_cutoff=open_lockup)
        return w, dw, t_eng, t_act, loss_tr, fuel, feasible

    open_lockup = (v < tr.lockup_min_speed_mps) if tr.lockup_min_speed_mps > 0 else None

    if choose:
        options = [evaluate(np.full(n, g)) for g in range(1, len(tr.gear_ratios) + 1)]
        ok = np.array([o[6] for o in options])
        ov = engine.on_vehicle
        if ov is not None and ov.min_speed_in_gear_rad_s > 0:
            # Shift behaviour: no gear that lugs the engine below the minimum,
            # unless no other gear is feasible (then the lowest feasible one).
            fast = np.array([o[0] >= ov.min_speed_in_gear_rad_s for o in options]) & ok
            ok = np.where(fast.any(axis=0), fast, ok)
        # Braking or coasting, the fuel is cut-off or idle in every gear: the gear is
        # then the one turning the engine slowest (an automatic coasts in a high gear,
        # it does not downshift to keep a fuel cut-off), not the first.
        fuel = np.array([o[5] for o in options])
        speed = np.array([o[0] for o in options])
        gear = select_gear_least_loss(np.where(t_wheel > 0, fuel, speed), ok, moving)
    w, dw, t_eng, t_act, loss_tr, fuel, feasible = evaluate(gear)
    reason = ["" if f else f"engine torque {t_act[k]:.1f} N m beyond full load at "
              f"{w[k]:.0f} rad/s" for k, f in enumerate(feasible)]
    zeros = np.zeros(n)
    rotor = engine.inertia_kg_m2 * dw * w
    friction = (t_act - t_eng) * w
    neutral = np.where(gear == 0, p_wheel, 0.0)
    return Demand(cycle.name, cycle.time_s[1:], dt, v, a, gear, p_wheel, w, t_act, loss_tr, rotor,
                  friction, zeros, neutral, zeros, zeros, zeros, fuel, ~feasible, reason,
                  cycle.distance_m)
