"""Combustion engine (QSS block logic, Willans line) and the engine-generator set."""

import math

import numpy as np
import pytest

from ems.components.engine import (EngineMap, engine_fuel_power_array, engine_fuel_power_w,
                                   genset_point, optimal_operating_line, willans_engine)
from ems.presets import load_vehicle

LHV = 42.7e6
IDLE_W, IDLE_P, CUTOFF, AUX = 105.0, 2600.0, 5.0, 300.0   # seed 003 Table 1 / sec. 3.8


def _plane_engine():
    """Engine whose fuel flow is a plane a + b w + c T, so bilinear lookup is exact."""
    w = np.array([50.0, 300.0, 600.0])
    t = np.array([0.0, 60.0, 150.0])
    W, T = np.meshgrid(w, t, indexing="ij")
    fuel = 1e-4 + 2e-6 * W + 5e-6 * T + 1e-8 * W * T
    return EngineMap(w, t, fuel, w, np.array([140.0, 150.0, 120.0]), IDLE_W, IDLE_P, CUTOFF,
                     fuel_lhv_j_per_kg=LHV, auxiliary_power_w=AUX)


def _plane_fuel_w(w, t):
    return LHV * (1e-4 + 2e-6 * w + 5e-6 * t + 1e-8 * w * t)


def _fuel(engine, w, t):
    s, wg, tg, fuel, _, _ = engine.packed()
    return engine_fuel_power_w(w, t, s, wg, tg, fuel)


def test_fuel_power_on_the_map_plus_auxiliary():
    """Above idle and cut-off: P = H_u V(w, T) + P_aux."""
    e = _plane_engine()
    assert _fuel(e, 250.0, 80.0) == pytest.approx(_plane_fuel_w(250.0, 80.0) + AUX, rel=1e-12)


def test_cutoff_below_threshold_has_priority():
    """T_sat = max(T, T_cutoff) < T_cutoff + 0.01: only the auxiliary power (P_cutoff = 0)."""
    e = _plane_engine()
    assert _fuel(e, 300.0, CUTOFF + 0.005) == pytest.approx(AUX)
    assert _fuel(e, 300.0, -40.0) == pytest.approx(AUX)
    # At idle speed with a small torque both idle and cut-off hold: cut-off wins.
    assert _fuel(e, 80.0, 0.0) == pytest.approx(AUX)
    # Just above the threshold the map is used again.
    assert _fuel(e, 300.0, CUTOFF + 0.02) == pytest.approx(
        _plane_fuel_w(300.0, CUTOFF + 0.02) + AUX)


def test_idle_power_at_low_speed_and_torque():
    """w_sat <= w_idle and T_sat <= P_idle / w_idle: P = P_idle + P_aux."""
    e = _plane_engine()
    t_idle = IDLE_P / IDLE_W   # 24.8 N m
    assert _fuel(e, 60.0, 0.9 * t_idle) == pytest.approx(IDLE_P + AUX)
    assert _fuel(e, IDLE_W, t_idle) == pytest.approx(IDLE_P + AUX)


def test_below_idle_speed_with_high_torque_uses_idle_speed():
    """w < w_idle but T above the idle torque: the map at w_sat = w_idle."""
    e = _plane_engine()
    assert _fuel(e, 60.0, 100.0) == pytest.approx(_plane_fuel_w(IDLE_W, 100.0) + AUX)


def test_fuel_array_feasibility_from_full_load_curve():
    """engine_fuel_power_array flags torques above T_max(w) and speeds above w_max."""
    e = _plane_engine()
    power, ok = engine_fuel_power_array(e, [300.0, 300.0, 700.0], [149.0, 151.0, 50.0])
    np.testing.assert_array_equal(ok, [True, False, False])
    assert power[0] == pytest.approx(_plane_fuel_w(300.0, 149.0) + AUX)


def test_willans_line_hand_computation():
    """p_mf = (p_me + p_me0(w)) / e(w), P_f = p_mf V_d w / (4 pi) (Guzzella & Sciarretta 3.2)."""
    vd_l, e_c, p_c = 1.6, (0.36, 1.8e-4, -1.5e-7), (1.5e5, -14.0, 0.4)
    engine = willans_engine(displacement_l=vd_l, efficiency_coefficients=e_c,
                            friction_pme_coefficients_pa=p_c,
                            max_bmep_speed_rad_s=[100.0, 300.0, 600.0],
                            max_bmep_pa=[8e5, 9e5, 8.5e5], idle_speed_rad_s=IDLE_W,
                            idle_power_w=IDLE_P, cutoff_torque_nm=CUTOFF)
    w, torque = 300.0, 73.0          # 300 rad/s is on the speed grid; fuel is linear in T
    vd = vd_l / 1000.0
    p_me = 4 * math.pi * torque / vd
    e = e_c[0] + e_c[1] * w + e_c[2] * w ** 2
    p_me0 = p_c[0] + p_c[1] * w + p_c[2] * w ** 2
    p_fuel = (p_me + p_me0) / e * vd * w / (4 * math.pi)
    assert _fuel(engine, w, torque) == pytest.approx(p_fuel, rel=1e-9)
    # Full-load curve: T_max = p_me,max V_d / (4 pi).
    assert engine.limit_torque_nm[1] == pytest.approx(9e5 * vd / (4 * math.pi))


@pytest.fixture(scope="module")
def genset():
    return load_vehicle("series_phev").genset


def test_genset_point_energy_flow(genset):
    """Electrical out <= generator shaft power <= engine shaft power <= fuel power."""
    packed = genset.packed()
    out = np.zeros(5)
    checked = 0
    for w in np.linspace(120.0, 550.0, 6):
        for t in np.linspace(20.0, 150.0, 6):
            if not genset_point(w, t, *packed, out):
                continue
            checked += 1
            p_el, p_fuel, w_eng, t_eng, p_mech = out
            assert p_mech == pytest.approx(w * t)
            assert p_el <= p_mech
            assert p_mech <= w_eng * t_eng
            assert w_eng * t_eng <= p_fuel
            assert p_el <= p_fuel
    assert checked > 10


def test_genset_coupling_torque_formula(genset):
    """Engine torque through the coupling: (T_g + P0 / w) / (e gamma) (seed 003 sec. 3.7)."""
    out = np.zeros(5)
    genset_point(300.0, 100.0, *genset.packed(), out)
    tr = genset.transmission
    gamma = tr.gear_ratios[0] * tr.final_drive_ratio
    assert out[3] == pytest.approx((100.0 + tr.idle_loss_w / 300.0) / (tr.efficiency * gamma))
    assert out[2] == pytest.approx(gamma * 300.0)


def test_genset_off_at_zero_speed(genset):
    """Speed 0: the set is off, no fuel and no output."""
    out = np.ones(5)
    assert genset_point(0.0, 50.0, *genset.packed(), out)
    np.testing.assert_array_equal(out, 0.0)


def test_optimal_operating_line_is_monotone_and_a_lower_bound(genset):
    """The line's fuel never exceeds the fuel of any grid point delivering at least that power.

    Brute force with genset_point over the documented search grid (idle speed
    to top speed, zero to the generator torque limit).
    """
    n = 13
    line = optimal_operating_line(genset, n_speed=n, n_torque=n, n_power=25)
    assert np.all(np.diff(line.power_w) > 0)
    assert np.all(np.diff(line.fuel_power_w) >= 0)
    ratio = genset.transmission.gear_ratios[0] * genset.transmission.final_drive_ratio
    speeds = np.linspace(genset.engine.idle_speed_rad_s / ratio,
                         min(genset.engine.max_speed_rad_s / ratio,
                             genset.generator.max_speed_rad_s), n)
    torques = np.linspace(0.0, genset.generator.limit_torque_nm.max(), n)
    packed, out = genset.packed(), np.zeros(5)
    points = []
    for w in speeds:
        for t in torques:
            if genset_point(w, t, *packed, out) and out[0] > 0:
                points.append((out[0], out[1]))
    points = np.array(points)
    assert line.max_power_w == pytest.approx(points[:, 0].max())
    for level, fuel in zip(line.power_w, line.fuel_power_w):
        candidates = points[points[:, 0] >= level - 1e-9, 1]
        assert fuel <= candidates.min() + 1e-9
        assert fuel == pytest.approx(candidates.min())


def test_operating_line_points_deliver_their_level(genset):
    """Each chosen (w, T) delivers at least its power level for the reported fuel."""
    line = optimal_operating_line(genset, n_speed=15, n_torque=15, n_power=10)
    out, packed = np.zeros(5), genset.packed()
    for level, fuel, w, t in zip(line.power_w, line.fuel_power_w, line.speed_rad_s,
                                 line.torque_nm):
        assert genset_point(w, t, *packed, out)
        assert out[0] >= level - 1e-6
        assert out[1] == pytest.approx(fuel)
