"""Transmission: QSS manual gearbox torque formulas and least-loss gear choice."""

import numpy as np
import pytest

from ems.components.transmission import (Transmission, input_side, select_gear_least_loss,
                                         total_ratio)

GEARBOX = Transmission(gear_ratios=(9.0, 7.0, 5.0, 4.0, 3.0), final_drive_ratio=1.2,
                       efficiency=0.98, idle_loss_w=300.0, min_output_speed_rad_s=0.5)


def test_total_ratio_includes_final_drive_and_neutral():
    """gamma = gear ratio x final drive; gear 0 (neutral) gives 0."""
    np.testing.assert_allclose(total_ratio(GEARBOX, [0, 1, 5]), [0.0, 9.0 * 1.2, 3.0 * 1.2])


def test_traction_torque_formula():
    """Traction: T_in = (T_out + P0 / w_out) / (e gamma), w_in = gamma w_out."""
    w, t = 40.0, 500.0
    speed, accel, torque, _ = input_side(GEARBOX, w, 2.0, t, gear=2)
    gamma = 7.0 * 1.2
    assert torque == pytest.approx((t + 300.0 / w) / (0.98 * gamma))
    assert speed == pytest.approx(gamma * w)
    assert accel == pytest.approx(gamma * 2.0)


def test_braking_torque_formula():
    """Braking: T_in = (e T_out + P0 / w_out) / gamma."""
    w, t = 40.0, -500.0
    _, _, torque, _ = input_side(GEARBOX, w, 0.0, t, gear=3)
    gamma = 5.0 * 1.2
    assert torque == pytest.approx((0.98 * t + 300.0 / w) / gamma)


def test_idle_losses_only_above_min_speed():
    """Below the minimum output speed P0 does not enter the torque."""
    w, t = 0.4, 100.0  # below min_output_speed_rad_s = 0.5
    _, _, torque, _ = input_side(GEARBOX, w, 0.0, t, gear=1)
    assert torque == pytest.approx(t / (0.98 * 9.0 * 1.2))


def test_neutral_transmits_no_torque_and_has_no_loss():
    """Gear 0: zero input torque and speed, no loss counted."""
    speed, _, torque, loss = input_side(GEARBOX, [10.0, 10.0], [0.0, 0.0], [200.0, -200.0],
                                        gear=[0, 0])
    np.testing.assert_array_equal(torque, [0.0, 0.0])
    np.testing.assert_array_equal(speed, [0.0, 0.0])
    np.testing.assert_array_equal(loss, [0.0, 0.0])


def test_loss_is_input_minus_output_power_and_positive():
    """loss = T_in w_in - T_out w_out; with e < 1 and P0 > 0 it is positive."""
    w = np.array([5.0, 20.0, 60.0, 60.0])
    t = np.array([300.0, -150.0, 80.0, -20.0])
    gear = np.array([1, 2, 4, 5])
    speed, _, torque, loss = input_side(GEARBOX, w, np.zeros(4), t, gear=gear)
    np.testing.assert_allclose(loss, torque * speed - t * w)
    # Hand value for the traction case: (1/e - 1) T w + P0 / e.
    assert loss[0] == pytest.approx((1 / 0.98 - 1) * 300.0 * 5.0 + 300.0 / 0.98)
    # Braking case: (e - 1) T w + P0, T < 0.
    assert loss[1] == pytest.approx((0.98 - 1) * -150.0 * 20.0 + 300.0)
    assert np.all(loss > 0)


def test_select_gear_picks_cheapest_feasible_gear():
    """Least input power among feasible gears; infeasible gears are skipped."""
    power = np.array([[10.0, 5.0, 7.0, 1.0],
                      [8.0, 6.0, 3.0, 2.0],
                      [9.0, 4.0, 2.0, 3.0]])
    feasible = np.array([[True, True, True, False],
                         [True, True, True, False],
                         [False, True, False, False]])
    moving = np.array([True, True, True, True])
    gear = select_gear_least_loss(power, feasible, moving)
    # Brute force: argmin over the feasible gears of each column.
    expected = []
    for k in range(power.shape[1]):
        options = [(power[g, k], g + 1) for g in range(3) if feasible[g, k]]
        expected.append(min(options)[1] if options else 1)
    np.testing.assert_array_equal(gear, expected)
    np.testing.assert_array_equal(gear, [2, 3, 2, 1])


def test_select_gear_is_neutral_at_standstill():
    """Standing steps get gear 0 whatever the costs."""
    power = np.array([[1.0, 1.0], [2.0, 0.5]])
    feasible = np.ones((2, 2), bool)
    gear = select_gear_least_loss(power, feasible, np.array([False, True]))
    np.testing.assert_array_equal(gear, [0, 2])
