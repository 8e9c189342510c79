"""Electric machines: constant efficiency, QSS scaling, limits, loss model, QSS map CSV."""

import numpy as np
import pytest

from ems.components.electric_machine import (constant_efficiency_machine, electrical_power_w,
                                             loss_model_machine, machine_from_qss_csv)
from ems.errors import EmsInputError

ETA = 0.9
MOTOR = constant_efficiency_machine(ETA, max_power_w=50e3, max_torque_nm=200.0,
                                    max_speed_rad_s=600.0)


def test_constant_efficiency_at_the_torque_limit():
    """At |T| = T_max: P = w T / eta motoring, w T eta generating."""
    w = 100.0
    p, ok = electrical_power_w(MOTOR, [w, w], [200.0, -200.0])
    np.testing.assert_allclose(p, [w * 200.0 / ETA, -w * 200.0 * ETA])
    assert ok.all()


def test_constant_efficiency_at_part_load():
    """The efficiency is the same at every torque: P = w T / eta, w T eta.

    (Fails on a table with factor 1 at T = 0: linear interpolation to 1/eta
    at T_max bends the part-load efficiency towards 1.)
    """
    w = 100.0
    torques = np.array([20.0, 100.0, -100.0, -20.0])
    p, _ = electrical_power_w(MOTOR, w, torques)
    expected = np.where(torques > 0, w * torques / ETA, w * torques * ETA)
    np.testing.assert_allclose(p, expected, rtol=1e-9)


def test_no_power_at_zero_speed_or_torque():
    """w T = 0 gives P = 0 (QSS P = w T k)."""
    p, _ = electrical_power_w(MOTOR, [0.0, 300.0], [150.0, 0.0])
    np.testing.assert_array_equal(p, [0.0, 0.0])


def test_torque_limit_feasibility_flag():
    """|T| <= min(T_max, P_max / w) and w <= w_max are feasible, beyond is not."""
    w = 450.0  # a point of the limit table; P_max / w = 111.1 N m < T_max
    _, ok = electrical_power_w(MOTOR, [w, w, w, w, 100.0, 650.0],
                               [111.0, 111.2, -111.0, -111.2, 199.0, 10.0])
    np.testing.assert_array_equal(ok, [True, False, True, False, True, False])
    assert MOTOR.max_torque_nm(w) == pytest.approx(50e3 / w)


def test_bad_efficiency_rejected():
    """Efficiency outside (0, 1] is an input error naming the parameter."""
    with pytest.raises(EmsInputError) as err:
        constant_efficiency_machine(1.2, 1e3, 10.0, 100.0)
    assert err.value.parameter == "efficiency"


def test_scaling_scales_torque_axis_limit_and_power():
    """QSS scaling by k: P_k(w, k T) = k P(w, T), T_max,k = k T_max, same efficiency."""
    k = 2.5
    base = loss_model_machine([200.0, 0.5, 1e-3, 0.02, 1e-5], 30e3, 150.0, 500.0)
    scaled = base.scaled(k)
    w, t = 237.0, np.array([-61.0, 13.0, 88.0])
    p_base, _ = electrical_power_w(base, w, t)
    p_scaled, _ = electrical_power_w(scaled, w, k * t)
    np.testing.assert_allclose(p_scaled, k * p_base, rtol=1e-12)
    assert scaled.max_torque_nm(w) == pytest.approx(k * base.max_torque_nm(w))
    assert scaled.max_power_w == pytest.approx(k * base.max_power_w)


def test_scaling_keeps_factor_map_efficiency():
    """For a QSS factor map the efficiency at (w, k T) equals the original at (w, T)."""
    k = 3.0
    base = constant_efficiency_machine(0.8, 20e3, 100.0, 400.0)
    scaled = base.scaled(k)
    p_base, _ = electrical_power_w(base, 150.0, 100.0)
    p_scaled, _ = electrical_power_w(scaled, 150.0, 300.0)
    assert p_scaled / (150.0 * 300.0) == pytest.approx(p_base / (150.0 * 100.0))
    assert p_scaled == pytest.approx(150.0 * 300.0 / 0.8)


def test_loss_model_power_at_grid_points():
    """P_el = w T + c0 + c1 w + c2 w^2 + c3 T^2 + c4 w T^2 at the table points."""
    c = [300.0, 1.5, 2e-3, 0.05, 3e-4]
    m = loss_model_machine(c, 40e3, 200.0, 600.0, n_speed=7, n_torque=9)
    w = np.linspace(0.0, 600.0, 7)[[1, 3, 6]]       # 100, 300, 600 rad/s
    t = np.linspace(-200.0, 200.0, 9)[[0, 3, 7]]     # -200, -50, 150 N m
    W, T = np.meshgrid(w, t, indexing="ij")
    p, _ = electrical_power_w(m, W, T)
    loss = c[0] + c[1] * W + c[2] * W ** 2 + c[3] * T ** 2 + c[4] * W * T ** 2
    np.testing.assert_allclose(p, W * T + loss, rtol=1e-12)


def test_loss_model_draws_nothing_at_rest():
    """At w = 0, T = 0 the loss model draws no power."""
    m = loss_model_machine([300.0, 1.0, 0.0, 0.05, 0.0], 40e3, 200.0, 600.0)
    p, _ = electrical_power_w(m, 0.0, 0.0)
    assert p == 0.0


def test_loss_model_generator_output():
    """Generator-only table: P_out = w T - P_loss at a grid point."""
    c = [100.0, 0.5, 0.0, 0.02, 0.0]
    g = loss_model_machine(c, 40e3, 200.0, 600.0, n_speed=7, n_torque=5, generator_only=True)
    w, t = 200.0, 100.0  # grid points: speeds 0,100,..; torques 0,50,..,200
    p, _ = electrical_power_w(g, w, t)
    assert p == pytest.approx(w * t - (100.0 + 0.5 * w + 0.02 * t ** 2))


def test_loss_model_rejects_negative_coefficients():
    """Negative loss coefficients are an input error naming the parameter."""
    with pytest.raises(EmsInputError) as err:
        loss_model_machine([1.0, -1.0, 0.0, 0.0, 0.0], 1e3, 10.0, 100.0)
    assert err.value.parameter == "loss_coefficients"


def test_qss_map_csv_reproduces_a_cell(qss_dir):
    """P = w T map(w, T) at a grid point; the motoring cell holds 1/eta.

    Cell (w = 225 rad/s, T = 40 N m) of em_eta_map_qss_original.csv is
    1.155802127 (shared/qss, ETH QSS-Toolbox map), i.e. eta = 0.8652.
    The generating cell (225, -40) is 0.8652.
    """
    m = machine_from_qss_csv(qss_dir / "em_eta_map_qss_original.csv",
                             qss_dir / "em_limits_qss_original.csv")
    p, ok = electrical_power_w(m, [225.0, 225.0], [40.0, -40.0])
    np.testing.assert_allclose(p, [225.0 * 40.0 * 1.155802127, -225.0 * 40.0 * 0.8652])
    assert ok.all()
    # Limit file: T_max(225) = 52 N m (shared/qss/README.md).
    assert m.max_torque_nm(225.0) == pytest.approx(52.0)


def test_qss_limit_peak_power(qss_dir):
    """Peak of w T_max(w) on the piecewise-linear limit curve.

    On the segment (225, 52)-(300, 38) of em_limits_qss_original.csv,
    P = w (52 + s (w - 225)), s = -14/75, peaks at w* = (s 225 - 52) / (2 s);
    that is above the 52 x 225 = 11.7 kW of the grid points (README).
    """
    m = machine_from_qss_csv(qss_dir / "em_eta_map_qss_original.csv",
                             qss_dir / "em_limits_qss_original.csv")
    s = -14.0 / 75.0
    w_star = (s * 225.0 - 52.0) / (2 * s)
    peak = w_star * (52.0 + s * (w_star - 225.0))
    assert 225.0 < w_star < 300.0
    assert peak > 11.7e3
    assert m.max_power_w == pytest.approx(peak, rel=1e-4)


def test_qss_map_csv_scaling_factor(qss_dir):
    """Scaling factor 5 moves the cell to T = 200 N m and multiplies its power by 5."""
    m = machine_from_qss_csv(qss_dir / "em_eta_map_qss_original.csv",
                             qss_dir / "em_limits_qss_original.csv", scaling_factor=5.0)
    p, _ = electrical_power_w(m, 225.0, 200.0)
    assert p == pytest.approx(225.0 * 200.0 * 1.155802127)
    assert m.max_torque_nm(225.0) == pytest.approx(5 * 52.0)


def test_qss_map_missing_file_is_input_error(tmp_path):
    """A missing map file is an EmsInputError naming the file."""
    with pytest.raises(EmsInputError) as err:
        machine_from_qss_csv(tmp_path / "nope.csv", tmp_path / "nope2.csv")
    assert "nope.csv" in str(err.value)
