"""Vehicle road load: aerodynamic drag, rolling resistance, grade and inertia.

References
----------
L. Guzzella, A. Sciarretta, *Vehicle Propulsion Systems*, 3rd ed., Springer
2013, ch. 2 (eq. 2.1-2.10); QSS-Toolbox "Vehicle" block (backward difference,
mean speed per interval, rolling only while moving; see ``ems/data/qss/README.md``);
seed 003 eq. (1)-(4) (equivalent mass with wheel inertias); seed 002 eq.
(16)-(20) (grade terms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ems.layout import (BODY_A, BODY_AERO, BODY_B, BODY_C, BODY_COASTDOWN, BODY_EQUIVALENT_MASS,
                        BODY_EXTRA_A, BODY_EXTRA_C, BODY_MASS, BODY_RADIUS, BODY_ROLLING,
                        BODY_WEIGHT, N_BODY_SCALARS)

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class VehicleBody:
    """Glider parameters.

    Attributes
    ----------
    mass_kg : float
        Vehicle test mass [kg].
    drag_coefficient : float
        Aerodynamic drag coefficient c_d [-].
    frontal_area_m2 : float
        Frontal area A_f [m^2].
    rolling_resistance_coefficient : float
        Rolling resistance coefficient c_r [-].
    wheel_radius_m : float
        Dynamic wheel radius [m].
    rotating_mass_fraction : float
        Rotating masses as a fraction of the mass (QSS ``f_rot``) [-].
    wheel_inertia_kg_m2 : float
        Inertia of one wheel [kg m^2]; four wheels add 4 J / r^2 to the
        equivalent mass (seed 003 eq. 3). Use either this or the fraction.
    air_density_kg_m3 : float
        Air density [kg/m^3]; 1.18 as in the QSS-Toolbox.
    road_load_a_n, road_load_b_n_per_mps, road_load_c_n_per_mps2 : float or None
        Coast-down (dynamometer target) coefficients of the road-load force
        F = A + B v + C v^2 [N], [N s/m], [N s^2/m^2]. When A is given they
        replace the rolling-resistance and drag terms (c_r, c_d and A_f are
        then not used by the force); mass, inertia and grade still apply.
        Files in lbf, lbf/mph and lbf/mph^2 are converted at the edge
        (:func:`coastdown_si`).
    extra_force_n, extra_force_per_mps2 : float
        Road-load force added to either form while moving, A' + C' v^2
        [N], [N s^2/m^2] (what ``ems diagnose`` fits as ``road_load_abc``;
        0 for the model as given).
    """

    mass_kg: float
    drag_coefficient: float
    frontal_area_m2: float
    rolling_resistance_coefficient: float
    wheel_radius_m: float
    rotating_mass_fraction: float = 0.0
    wheel_inertia_kg_m2: float = 0.0
    air_density_kg_m3: float = 1.18
    road_load_a_n: float | None = None
    road_load_b_n_per_mps: float | None = None
    road_load_c_n_per_mps2: float | None = None
    extra_force_n: float = 0.0
    extra_force_per_mps2: float = 0.0

    @property
    def has_coastdown(self) -> bool:
        """True when the road load is given as coast-down coefficients A, B, C."""
        return self.road_load_a_n is not None

    @property
    def equivalent_mass_kg(self) -> float:
        """Mass plus rotating inertias [kg]: m (1 + f_rot) + 4 J_wheel / r^2."""
        return (self.mass_kg * (1.0 + self.rotating_mass_fraction)
                + 4.0 * self.wheel_inertia_kg_m2 / self.wheel_radius_m ** 2)


LBF_N = 4.4482216152605
MPH_MPS = 0.44704


def coastdown_si(a_lbf, b_lbf_per_mph, c_lbf_per_mph2):
    """EPA coast-down coefficients (lbf, lbf/mph, lbf/mph^2) in SI (N, N s/m, N s^2/m^2).

    References
    ----------
    US EPA, "Data on Cars used for Testing Fuel Economy" (test-car list): target
    coefficients A, B, C of F = A + B v + C v^2 with v in mph and F in lbf.
    """
    return (float(a_lbf) * LBF_N, float(b_lbf_per_mph) * LBF_N / MPH_MPS,
            float(c_lbf_per_mph2) * LBF_N / MPH_MPS ** 2)


def pack_body(body: VehicleBody) -> np.ndarray:
    """The glider's scalars for the point kernels (slots ``BODY_*`` of :mod:`ems.layout`).

    The constants are formed as the equations form them (1/2 rho c_d A_f
    before the speed term, m g c_r before the grade term), so the kernels
    give the same numbers wherever they are called.
    """
    s = np.zeros(N_BODY_SCALARS)
    weight = body.mass_kg * GRAVITY_MPS2
    s[BODY_EQUIVALENT_MASS] = body.equivalent_mass_kg
    s[BODY_AERO] = 0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2
    s[BODY_ROLLING] = weight * body.rolling_resistance_coefficient
    s[BODY_WEIGHT] = weight
    if body.has_coastdown:
        s[BODY_COASTDOWN] = 1.0
        s[BODY_A] = body.road_load_a_n
        s[BODY_B] = body.road_load_b_n_per_mps or 0.0
        s[BODY_C] = body.road_load_c_n_per_mps2 or 0.0
    s[BODY_EXTRA_A] = body.extra_force_n
    s[BODY_EXTRA_C] = body.extra_force_per_mps2
    s[BODY_RADIUS] = body.wheel_radius_m
    s[BODY_MASS] = body.mass_kg
    return s


@njit(cache=True, error_model="numpy", inline="always")
def road_load_point_n(v_mean, grade, moving, body):
    """Resistance to motion without inertia and grade weight [N], one point (the one equation).

    Physical form: 1/2 rho c_d A_f v^2 + m g c_r cos(alpha) (rolling only
    while moving). Coast-down form (``body[BODY_COASTDOWN]``): A + B v + C v^2,
    A times cos(alpha) and A + B v only while moving. Both add A' + C' v^2
    while moving.

    Parameters
    ----------
    v_mean : float
        Mean speed over the step [m/s].
    grade : float
        Road grade angle [rad].
    moving : bool
        Whether rolling resistance acts.
    body : ndarray
        :func:`pack_body` (or drivetrain scalars, which begin with it).
    """
    if body[BODY_COASTDOWN] > 0.5:
        base = (body[BODY_A] * np.cos(grade) + body[BODY_B] * v_mean if moving else 0.0) \
            + body[BODY_C] * v_mean ** 2
    else:
        base = body[BODY_AERO] * v_mean ** 2 + (body[BODY_ROLLING] * np.cos(grade) if moving
                                                else 0.0)
    if body[BODY_EXTRA_A] != 0.0 or body[BODY_EXTRA_C] != 0.0:
        base = base + (body[BODY_EXTRA_A] + body[BODY_EXTRA_C] * v_mean ** 2 if moving else 0.0)
    return base


@njit(cache=True, error_model="numpy", inline="always")
def road_load_slope_point(v_mean, moving, body):
    """d F_road / d v of :func:`road_load_point_n` at one point [N s/m] (same forms).

    Physical form: 2 (1/2 rho c_d A_f) v; coast-down form: B + 2 C v (B only
    while moving); the added A' + C' v^2: 2 C' v while moving. The forward
    model's Newton step for the acceleration at a given force uses it.
    """
    if body[BODY_COASTDOWN] > 0.5:
        slope = (body[BODY_B] if moving else 0.0) + 2.0 * body[BODY_C] * v_mean
    else:
        slope = 2.0 * body[BODY_AERO] * v_mean
    if moving:
        slope = slope + 2.0 * body[BODY_EXTRA_C] * v_mean
    return slope


@njit(cache=True, error_model="numpy", inline="always")
def tractive_force_point_n(v_mean, a, grade, moving, body):
    """Force at the wheels [N] at one point: m_eq a + F_road + m g sin(alpha)."""
    return (body[BODY_EQUIVALENT_MASS] * a + road_load_point_n(v_mean, grade, moving, body)
            + body[BODY_WEIGHT] * np.sin(grade))


@njit(cache=True, error_model="numpy")
def _road_loads(v, a, grade, moving, body, out):
    for i in range(v.size):
        out[i] = road_load_point_n(v[i], grade[i], moving[i], body)


@njit(cache=True, error_model="numpy")
def _tractive_forces(v, a, grade, moving, body, out):
    for i in range(v.size):
        out[i] = tractive_force_point_n(v[i], a[i], grade[i], moving[i], body)


def _over_arrays(loop, body, mean_speed_mps, acceleration_mps2, grade_rad, moving):
    """A point kernel's loop over broadcast arrays (``moving`` defaults to v > 0)."""
    v = np.asarray(mean_speed_mps, float)
    a, grade = np.asarray(acceleration_mps2, float), np.asarray(grade_rad, float)
    moving = v > 0 if moving is None else np.asarray(moving, bool)
    v, a, grade, moving = np.broadcast_arrays(v, a, grade, moving)
    out = np.empty(v.size)
    loop(*(np.ascontiguousarray(x).ravel() for x in (v, a, grade, moving)), pack_body(body), out)
    return out.reshape(v.shape)


def road_load_force_n(body: VehicleBody, mean_speed_mps, grade_rad=0.0, moving=None):
    """Resistance to motion without inertia and grade weight [N], over arrays.

    :func:`road_load_point_n` at every point; ``moving`` defaults to
    ``mean_speed_mps > 0``.
    """
    return _over_arrays(_road_loads, body, mean_speed_mps, 0.0, grade_rad, moving)


def interval_kinematics(time_s, speed_mps):
    """Mean speed and acceleration of each interval (t[k-1], t[k]].

    Returns
    -------
    dt_s, mean_speed_mps, acceleration_mps2 : ndarray
        ``n - 1`` values: the QSS-Toolbox backward difference
        dv = v[k] - v[k-1] over dt and v_mean = (v[k] + v[k-1]) / 2.
    """
    t = np.asarray(time_s, float)
    v = np.asarray(speed_mps, float)
    dt = np.diff(t)
    return dt, 0.5 * (v[1:] + v[:-1]), np.diff(v) / dt


def tractive_force_n(body: VehicleBody, mean_speed_mps, acceleration_mps2, grade_rad=0.0,
                     moving=None):
    """Force at the wheels needed to follow the trace [N].

    F = m_eq a + F_road(v, alpha) + m g sin(alpha): :func:`tractive_force_point_n`
    at every point (F_road physical or coast-down form). Rolling
    resistance acts only while the vehicle moves (QSS convention).

    Parameters
    ----------
    body : VehicleBody
    mean_speed_mps : array_like
        Mean speed over the interval [m/s].
    acceleration_mps2 : array_like
        Acceleration over the interval [m/s^2].
    grade_rad : array_like
        Road grade angle [rad].
    moving : array_like of bool, optional
        Where rolling resistance applies; default ``mean_speed_mps > 0``.
    """
    return _over_arrays(_tractive_forces, body, mean_speed_mps, acceleration_mps2,
                        grade_rad, moving)


def wheel_quantities(body: VehicleBody, mean_speed_mps, acceleration_mps2, grade_rad=0.0):
    """Wheel speed [rad/s], angular acceleration [rad/s^2], torque [N m] and power [W]."""
    force = tractive_force_n(body, mean_speed_mps, acceleration_mps2, grade_rad)
    r = body.wheel_radius_m
    speed = np.asarray(mean_speed_mps, float) / r
    return speed, np.asarray(acceleration_mps2, float) / r, force * r, force * np.asarray(
        mean_speed_mps, float)
