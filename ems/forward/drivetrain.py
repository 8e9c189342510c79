"""The forward model's solvers on the one drivetrain chain: acceleration at a force or a limit.

The chain itself (road load -> transmission -> motor at one point) is
:func:`ems.powertrains.drivetrain.drivetrain_point`, the same compiled
function the quasi-static demand loops over; the forward model calls it at
every fine step from the actual speed and acceleration. What only the
forward model needs is here: the acceleration at which the tractive force
takes a given value (a brake-force limit, coasting in neutral) and the
largest acceleration within the motor's torque limit.

References
----------
See :mod:`ems.powertrains.drivetrain` and :mod:`ems.components.road_load`.
"""

from __future__ import annotations

from numba import njit

from ems.components.road_load import road_load_slope_point
from ems.layout import (BODY_EQUIVALENT_MASS, BODY_RADIUS, DRIVE_EFFICIENCY, DRIVE_INERTIA,
                        DRIVE_OUT_LIMIT, DRIVE_OUT_TORQUE_REQUEST)
from ems.powertrains.drivetrain import drivetrain_point, wheel_force_n


@njit(cache=True, error_model="numpy")
def accel_at_force(v, force_n, grade, dt, s):
    """Acceleration [m/s^2] at which the tractive force over a step from speed ``v`` is ``force_n``.

    The step's mean speed is v + a dt / 2, so the speed terms of the road
    load (drag, or B v + C v^2 of the coast-down form) make this nonlinear
    in a; Newton from the explicit guess, with the road load's own slope
    (:func:`ems.components.road_load.road_load_slope_point`), converges in a
    few iterations.
    """
    a = (force_n - wheel_force_n(v, 0.0, grade, s)) / s[BODY_EQUIVALENT_MASS]
    for _ in range(4):
        vm = v + 0.5 * a * dt
        g = wheel_force_n(vm, a, grade, s) - force_n
        a -= g / (s[BODY_EQUIVALENT_MASS] + road_load_slope_point(vm, vm > 0, s) * 0.5 * dt)
    return a


@njit(cache=True, error_model="numpy")
def accel_at_torque_limit(v, a_high, grade, gear, dt, s, ratios, mw, mt, mtab, mlw, mlt, out):
    """Largest acceleration [m/s^2] whose shaft torque stays within the motor's limit.

    ``a_high`` must ask for more than the limit. Secant iterations on
    t_req(a) - T_max(w(a)), then a step back so that the result never
    exceeds the limit.
    """
    r = s[BODY_RADIUS]
    gamma = ratios[gear]
    slope = (s[BODY_EQUIVALENT_MASS] * r / (s[DRIVE_EFFICIENCY] * gamma)
             + s[DRIVE_INERTIA] * gamma / r)
    a0 = a_high
    drivetrain_point(v + 0.5 * a0 * dt, a0, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt, out)
    g0 = out[DRIVE_OUT_TORQUE_REQUEST] - out[DRIVE_OUT_LIMIT]
    a1 = a0 - g0 / slope
    for _ in range(30):
        drivetrain_point(v + 0.5 * a1 * dt, a1, grade, gear, s, ratios, mw, mt, mtab, mlw, mlt,
                         out)
        g1 = out[DRIVE_OUT_TORQUE_REQUEST] - out[DRIVE_OUT_LIMIT]
        if abs(g1) <= 1e-10 * max(out[DRIVE_OUT_LIMIT], 1.0) and g1 <= 0:
            return a1
        if g1 == g0:
            break
        a2 = a1 - g1 * (a1 - a0) / (g1 - g0)
        a0, g0, a1 = a1, g1, a2
    if g1 > 0:
        a1 -= g1 / slope * (1 + 1e-6) + 1e-12
    return a1
