"""Road load: tractive force (QSS vehicle block, seed 002 eq. 16-20) and kinematics."""

import math

import numpy as np
import pytest

from ems.components.road_load import VehicleBody, interval_kinematics, tractive_force_n

G = 9.81  # QSS-Toolbox value (shared/qss/README.md)


def _body(**changes):
    params = dict(mass_kg=1500.0, drag_coefficient=0.3, frontal_area_m2=2.0,
                  rolling_resistance_coefficient=0.01, wheel_radius_m=0.3,
                  rotating_mass_fraction=0.05, wheel_inertia_kg_m2=1.2, air_density_kg_m3=1.18)
    params.update(changes)
    return VehicleBody(**params)


def test_equivalent_mass_adds_rotating_fraction_and_four_wheels():
    """m_eq = m (1 + f_rot) + 4 J / r^2 (seed 003 eq. 3)."""
    body = _body()
    assert body.equivalent_mass_kg == pytest.approx(1500 * 1.05 + 4 * 1.2 / 0.3 ** 2)


def test_tractive_force_on_flat_road_matches_hand_formula():
    """F = m_eq a + 1/2 rho c_d A v^2 + m g c_r on level ground."""
    body = _body()
    v, a = 20.0, 0.8
    m_eq = 1500 * 1.05 + 4 * 1.2 / 0.09
    expected = m_eq * a + 0.5 * 1.18 * 0.3 * 2.0 * v ** 2 + 1500 * G * 0.01
    assert tractive_force_n(body, v, a) == pytest.approx(expected, rel=1e-12)


def test_rolling_resistance_only_while_moving():
    """At standstill only inertia acts (QSS: rolling resistance only while moving)."""
    body = _body(wheel_inertia_kg_m2=0.0)
    force = tractive_force_n(body, [0.0, 0.0], [0.0, 1.0])
    np.testing.assert_allclose(force, [0.0, 1500 * 1.05 * 1.0])


def test_moving_mask_overrides_speed_test():
    """An explicit ``moving`` mask switches the rolling term on and off."""
    body = _body(drag_coefficient=0.0)
    force = tractive_force_n(body, [5.0, 5.0], [0.0, 0.0], moving=[True, False])
    np.testing.assert_allclose(force, [1500 * G * 0.01, 0.0])


def test_grade_terms_use_sin_and_cos():
    """Grade: m g c_r cos(alpha) + m g sin(alpha), inertia and aero unchanged."""
    body = _body()
    v, a, alpha = 10.0, -0.3, math.atan(0.08)  # 8 % grade
    m_eq = 1500 * 1.05 + 4 * 1.2 / 0.09
    expected = (m_eq * a + 0.5 * 1.18 * 0.3 * 2.0 * v ** 2
                + 1500 * G * 0.01 * math.cos(alpha) + 1500 * G * math.sin(alpha))
    assert tractive_force_n(body, v, a, grade_rad=alpha) == pytest.approx(expected, rel=1e-12)


def test_downhill_coasting_force_is_negative():
    """On a steep descent at constant low speed the wheels must brake (F < 0)."""
    body = _body()
    assert tractive_force_n(body, 5.0, 0.0, grade_rad=-0.1) < 0


def test_interval_kinematics_is_a_backward_difference():
    """dv = v[k] - v[k-1], v_mean = (v[k] + v[k-1]) / 2, over dt = t[k] - t[k-1]."""
    t = np.array([0.0, 1.0, 3.0, 3.5])
    v = np.array([0.0, 2.0, 6.0, 5.0])
    dt, vm, acc = interval_kinematics(t, v)
    np.testing.assert_allclose(dt, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(vm, [1.0, 4.0, 5.5])
    np.testing.assert_allclose(acc, [2.0, 2.0, -2.0])


def test_kinematics_integrate_back_to_distance_and_speed():
    """Sum of v_mean dt is the trapezoidal distance; sum of a dt the speed change."""
    t = np.linspace(0.0, 10.0, 21)
    v = 0.3 * t ** 2
    dt, vm, acc = interval_kinematics(t, v)
    assert np.sum(vm * dt) == pytest.approx(np.trapezoid(v, t))
    assert np.sum(acc * dt) == pytest.approx(v[-1] - v[0])
