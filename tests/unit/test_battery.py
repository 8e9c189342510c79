"""Battery: rint / Thevenin / thermal step kernel, QSS battery, cell-to-pack scaling."""

import math

import numpy as np
import pytest

from ems.components.battery import (CURRENT_LIMIT, OK, POWER_BEYOND_MAXIMUM, SOC_WINDOW,
                                    BatteryParams, battery_step, pack_from_cells, qss_battery)
from ems.errors import EmsInputError

E_V, R_OHM, CAP_AH = 300.0, 0.1, 50.0


def _params(level="rint", **changes):
    kw = dict(level=level, capacity_ah=CAP_AH, soc_grid=[0.0, 1.0], ocv_v=[E_V, E_V],
              r_discharge_ohm=[R_OHM, R_OHM], r_charge_ohm=[R_OHM, R_OHM])
    kw.update(changes)
    return BatteryParams(**kw)


def _step(params, power_w, soc=0.5, v_rc=0.0, temp_k=298.15, dt_s=1.0):
    out = np.zeros(8)
    code = battery_step(power_w, soc, v_rc, temp_k, dt_s, *params.packed(), out)
    return code, out


def _current_from_quadratic(e, r, p):
    """Root of R I^2 - E I + P = 0 with the smaller |I| (the physical branch)."""
    return (e - math.sqrt(e * e - 4 * r * p)) / (2 * r)


@pytest.mark.parametrize("power_w", [40e3, -25e3, 1.0])
def test_rint_current_solves_power_equation(power_w):
    """I solves P = (E - R I) I; U = E - R I."""
    code, out = _step(_params(), power_w)
    i = _current_from_quadratic(E_V, R_OHM, power_w)
    assert code == OK
    assert out[3] == pytest.approx(i, rel=1e-12)
    assert out[4] == pytest.approx(E_V - R_OHM * i, rel=1e-12)
    assert out[3] * out[4] == pytest.approx(power_w, rel=1e-9)


def test_rint_uses_charge_resistance_when_charging():
    """Charging (P < 0) uses the charge resistance."""
    params = _params(r_charge_ohm=[0.2, 0.2])
    _, out = _step(params, -20e3)
    assert out[3] == pytest.approx(_current_from_quadratic(E_V, 0.2, -20e3))


def test_power_beyond_maximum_gives_code_1():
    """P > E^2 / (4 R) has no real current: code 1."""
    p_max = E_V ** 2 / (4 * R_OHM)
    assert _step(_params(), 0.999 * p_max)[0] == OK
    assert _step(_params(), 1.001 * p_max)[0] == POWER_BEYOND_MAXIMUM


def test_current_limit_gives_code_2():
    """Discharge and charge current limits are checked: code 2."""
    params = _params(max_discharge_current_a=100.0, max_charge_current_a=50.0)
    p_dis = (E_V - R_OHM * 100.0) * 100.0   # exactly 100 A
    p_chg = (E_V + R_OHM * 50.0) * -50.0    # exactly -50 A
    assert _step(params, 0.99 * p_dis)[0] == OK
    assert _step(params, 1.01 * p_dis)[0] == CURRENT_LIMIT
    assert _step(params, 0.99 * p_chg)[0] == OK
    assert _step(params, 1.01 * p_chg)[0] == CURRENT_LIMIT


def test_soc_update_and_window():
    """SOC(k+1) = SOC - I dt / (3600 Ah); leaving [soc_min, soc_max] gives code 3."""
    params = _params(soc_min=0.2, soc_max=0.9)
    code, out = _step(params, 30e3, soc=0.5, dt_s=10.0)
    i = _current_from_quadratic(E_V, R_OHM, 30e3)
    assert code == OK
    assert out[0] == pytest.approx(0.5 - i * 10.0 / (3600 * CAP_AH), rel=1e-12)
    # 100 A for 60 s from SOC 0.2 + 0.02 uses 6000 C = 0.0333 of 180000 C: below 0.2.
    p = (E_V - R_OHM * 100.0) * 100.0
    assert _step(params, p, soc=0.22, dt_s=60.0)[0] == SOC_WINDOW
    assert _step(params, -p, soc=0.88, dt_s=60.0)[0] == SOC_WINDOW
    assert _step(params, p, soc=0.3, dt_s=60.0)[0] == OK


def test_energy_identity_e_i_equals_u_i_plus_loss():
    """E I = U I + loss at every level (loss = resistive + polarisation)."""
    for level, v_rc in (("rint", 0.0), ("thevenin", 3.0), ("thermal", 3.0)):
        params = _params(level, r1_ohm=0.05, c1_f=1000.0, resistance_temp_coefficient_per_k=0.02)
        for power in (35e3, -15e3):
            _, out = _step(params, power, v_rc=v_rc, temp_k=280.0)
            i, u, e, loss = out[3], out[4], out[5], out[6]
            assert e * i == pytest.approx(u * i + loss, rel=1e-12)
            if level == "rint":
                assert loss == pytest.approx(R_OHM * i * i, rel=1e-12)   # Joule heat


def test_thevenin_rc_voltage_exact_exponential():
    """Constant I: U1(t+dt) = U1 e^(-dt/tau) + R1 I (1 - e^(-dt/tau)), tau = R1 C1."""
    r1, c1, dt, v0 = 0.05, 400.0, 7.0, 2.0
    params = _params("thevenin", r1_ohm=r1, c1_f=c1)
    code, out = _step(params, 20e3, v_rc=v0, dt_s=dt)
    # Terminal power with the RC drop: U = (E - U1) - R0 I.
    i = _current_from_quadratic(E_V - v0, R_OHM, 20e3)
    decay = math.exp(-dt / (r1 * c1))
    assert code == OK
    assert out[3] == pytest.approx(i, rel=1e-12)
    assert out[1] == pytest.approx(v0 * decay + r1 * i * (1 - decay), rel=1e-12)


def test_thevenin_rc_voltage_converges_to_r1_i():
    """Many time constants at constant power drive U1 to R1 I."""
    params = _params("thevenin", r1_ohm=0.05, c1_f=10.0)   # tau = 0.5 s
    _, out = _step(params, 20e3, v_rc=0.0, dt_s=50.0)
    assert out[1] == pytest.approx(0.05 * out[3], rel=1e-12)


def test_thermal_resistance_rises_when_cold():
    """beta > 0: R(T) = R_ref exp(beta (T_ref - T)), so a colder pack draws more current."""
    beta, t_ref = 0.03, 298.15
    params = _params("thermal", resistance_temp_coefficient_per_k=beta, reference_temp_k=t_ref)
    _, warm = _step(params, 40e3, temp_k=t_ref)
    _, cold = _step(params, 40e3, temp_k=263.15)
    r_cold = R_OHM * math.exp(beta * (t_ref - 263.15))
    assert cold[3] == pytest.approx(_current_from_quadratic(E_V, r_cold, 40e3), rel=1e-12)
    assert cold[6] > warm[6]


def test_thermal_temperature_rises_with_heat():
    """T(k+1) = T + dt (R0 I^2 + U1 I - G (T - T_amb)) / C; at ambient it rises."""
    c_th, g_th, t_amb = 2.0e4, 5.0, 298.15
    params = _params("thermal", heat_capacity_j_per_k=c_th, thermal_conductance_w_per_k=g_th,
                     ambient_temp_k=t_amb, r1_ohm=0.02, c1_f=1000.0)
    _, out = _step(params, 40e3, v_rc=1.0, temp_k=t_amb, dt_s=2.0)
    i = out[3]
    heat = R_OHM * i * i + 1.0 * i
    assert out[2] == pytest.approx(t_amb + 2.0 * heat / c_th, rel=1e-12)
    assert out[2] > t_amb
    # Idle and hot: it cools towards ambient.
    _, idle = _step(params, 0.0, v_rc=0.0, temp_k=t_amb + 10.0, dt_s=2.0)
    assert idle[2] == pytest.approx(t_amb + 10.0 - 2.0 * g_th * 10.0 / c_th)


def test_qss_battery_ocv_and_resistance():
    """U_oc = c3 q + c1, R = (c4 q + c2) / I0 (QSS battery, shared/qss/README.md).

    Coefficients: shared/qss/bt_parameters_qss.csv, set qss_2019b (QSS
    init_BT.m): E = (115, 11.75, 15, 4.06), L = (115, 18.75, 15, 0).
    """
    c_e, c_l, i0 = (115.0, 11.75, 15.0, 4.06), (115.0, 18.75, 15.0, 0.0), 141.0
    b = qss_battery(i0, c_e, c_l)
    q = 0.6
    assert b.ocv(q) == pytest.approx(15.0 * q + 115.0)
    assert b.ocv(1.0) == pytest.approx(130.0)   # seed 003 Table 1: 130 V full
    _, out = _step(b, 20e3, soc=q)
    r_e = (4.06 * q + 11.75) / i0
    u_qss = (15.0 * q + 115.0 + math.sqrt((15.0 * q + 115.0) ** 2 - 4 * r_e * 20e3)) / 2
    assert out[4] == pytest.approx(u_qss, rel=1e-12)   # QSS Fcn block voltage
    _, out = _step(b, -20e3, soc=q)
    r_l = 18.75 / i0
    assert out[3] == pytest.approx(_current_from_quadratic(15.0 * q + 115.0, r_l, -20e3))


def test_qss_battery_rejects_two_ocvs():
    """c1, c3 must agree for charge and discharge."""
    with pytest.raises(EmsInputError) as err:
        qss_battery(10.0, (115, 1, 15, 0), (116, 1, 15, 0))
    assert err.value.parameter == "battery.qss_coefficients"


def test_pack_from_cells_seed002_table2():
    """22s4p of 15 A h cells: 60 A h, voltage x22, resistance x22/4 (seed 002 Table 2)."""
    cell_ocv = [3.0, 3.3, 3.5]
    pack = pack_from_cells(cells_series=22, cells_parallel=4, cell_capacity_ah=15.0,
                           cell_soc_grid=[0.0, 0.5, 1.0], cell_ocv_v=cell_ocv,
                           cell_r_discharge_ohm=[0.003, 0.003, 0.003],
                           cell_r1_ohm=0.002, cell_c1_f=8000.0, level="thevenin")
    assert pack.capacity_ah == pytest.approx(60.0)
    np.testing.assert_allclose(pack.ocv_v, np.array(cell_ocv) * 22)
    assert pack.ocv(0.5) == pytest.approx(72.6)       # 72 V main drive voltage class
    np.testing.assert_allclose(pack.r_discharge_ohm, 0.003 * 22 / 4)   # 16.5 mOhm
    np.testing.assert_allclose(pack.r_charge_ohm, 0.003 * 22 / 4)
    assert pack.r1_ohm == pytest.approx(0.002 * 22 / 4)
    # The RC time constant of the cell is kept: R1 C1 (pack) = R1 C1 (cell).
    assert pack.r1_ohm * pack.c1_f == pytest.approx(0.002 * 8000.0)


@pytest.mark.parametrize("changes, parameter", [
    (dict(level="fancy"), "battery.level"),
    (dict(capacity_ah=-1.0), "battery.capacity_ah"),
    (dict(soc_grid=[0.0, 0.5, 0.4], ocv_v=[1, 2, 3], r_discharge_ohm=[1, 1, 1],
          r_charge_ohm=[1, 1, 1]), "battery.soc_grid"),
    (dict(ocv_v=[300.0, 310.0, 320.0]), "battery.ocv_v"),
    (dict(soc_min=0.8, soc_max=0.2), "battery.soc_min"),
])
def test_bad_parameters_name_the_parameter(changes, parameter):
    """Impossible battery parameters raise EmsInputError naming the parameter."""
    with pytest.raises(EmsInputError) as err:
        _params(**changes)
    assert err.value.parameter == parameter


def test_bad_cell_counts_rejected():
    """Zero cells in series is an input error naming cells_series."""
    with pytest.raises(EmsInputError) as err:
        pack_from_cells(cells_series=0, cells_parallel=1, cell_capacity_ah=1.0,
                        cell_soc_grid=[0, 1], cell_ocv_v=[3, 4], cell_r_discharge_ohm=[0.01, 0.01],
                        level="rint")
    assert err.value.parameter == "battery.cells_series"


def test_negative_resistance_rejected():
    """A non-positive resistance is an input error."""
    with pytest.raises(EmsInputError):
        _params(r_discharge_ohm=[-0.1, 0.1])



def test_negative_resistance_names_the_key():
    """The error for a bad resistance names the resistance key that is wrong."""
    with pytest.raises(EmsInputError) as err:
        _params(r_discharge_ohm=[-0.1, 0.1])
    assert err.value.parameter == "battery.r_discharge_ohm"
