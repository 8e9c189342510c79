"""PEM fuel cell: polarisation equation (seed 002 eq. 1-5), hydrogen (eq. 9-10), system table."""

import math

import numpy as np
import pytest

from ems.components.fuel_cell import (FuelCellSystem, PolarisationParams, cell_voltage_v,
                                      fuel_cell_from_equation)
from ems.errors import EmsInputError

F = 96485.33212        # C/mol (CODATA 2018)
R = 8.314462618        # J/(mol K) (CODATA 2018)
M_H2 = 2.01588e-3      # kg/mol (seed 002 eq. 10 rounds it to 2 g/mol)
LHV_H2 = 119.96e6      # J/kg


def test_cell_voltage_against_seed002_equations_by_hand():
    """Seed 002 eq. 1-5 at i = 0.5 A/cm2, losses as positive drops.

    The paper prints the terms with mixed signs (eq. 2 with -E0, eq. 5
    positive); physically V = E_rev - V_act - V_ohm - V_conc with
    E_rev = E0 + RT/2F ln(p_H2 p_O2^0.5 / p_H2O),
    V_act = RT/(2 alpha F) ln((i + i_loss) / i0), V_ohm = i ASR,
    V_conc = -m i^k ln(1 - i / i_L).
    """
    p = PolarisationParams(e0_v=1.229, temperature_k=343.15, p_h2_atm=1.5, p_o2_atm=0.3,
                           p_h2o_atm=1.0, alpha=0.6, i0_a_m2=0.2, i_loss_a_m2=25.0,
                           asr_ohm_m2=4e-5, m_v=2e-5, k=1.1, i_limit_a_m2=11000.0)
    i = 5000.0
    rt = R * 343.15
    e_rev = 1.229 + rt / (2 * F) * math.log(1.5 * 0.3 ** 0.5 / 1.0)
    v_act = rt / (2 * 0.6 * F) * math.log((i + 25.0) / 0.2)
    v_ohm = i * 4e-5
    v_conc = -2e-5 * i ** 1.1 * math.log(1 - i / 11000.0)
    expected = e_rev - v_act - v_ohm - v_conc
    assert cell_voltage_v(p, i) == pytest.approx(expected, rel=1e-9)
    assert 0.5 < expected < 0.9   # a plausible PEM cell voltage at 0.5 A/cm2


def test_cell_voltage_falls_with_current_density():
    """Every loss term grows with i, so V(i) decreases."""
    v = cell_voltage_v(PolarisationParams(), np.linspace(0.0, 11000.0, 50))
    assert np.all(np.diff(v) < 0)
    assert v[0] < 1.229   # below the standard EMF even at zero load (crossover current)


def test_cell_voltage_rejects_density_beyond_limit():
    """i >= i_L (log of a non-positive number) or i < 0 is an input error."""
    for i in (12000.0, -1.0):
        with pytest.raises(EmsInputError) as err:
            cell_voltage_v(PolarisationParams(), i)
        assert err.value.parameter == "fuel_cell.current_density"


def _system(**kwargs):
    return fuel_cell_from_equation(PolarisationParams(), n_cells=72, cell_area_m2=0.014, **kwargs)


def test_hydrogen_rate_faraday():
    """m_H2 = M_H2 I N / (2 F) (seed 002 eq. 9-10)."""
    fc = _system()
    current = 70.0
    assert fc.hydrogen_rate_kg_s(current) == pytest.approx(M_H2 * current * 72 / (2 * F),
                                                           rel=1e-9)
    # With the paper's rounded M = 2 g/mol the rate is within 1 %.
    assert fc.hydrogen_rate_kg_s(current) == pytest.approx(2e-3 * current * 72 / (2 * F),
                                                           rel=0.01)


def test_stack_current_and_power():
    """I = i A (eq. 6) and net power = N V I - (P_bop0 + k I) (eq. 7 less balance of plant)."""
    fc = _system(bop_constant_w=30.0, bop_per_ampere_w=1.0)
    i = 3000.0
    v = cell_voltage_v(PolarisationParams(), i)
    current = i * 0.014
    assert fc.stack_current_a(i) == pytest.approx(current)
    assert fc.net_power_w(i) == pytest.approx(72 * v * current - 30.0 - current, rel=1e-4)


def test_operating_table_increasing_and_consistent():
    """Net power and hydrogen rise together; each row satisfies P = N V I - P_bop."""
    fc = _system(bop_constant_w=30.0, bop_per_ampere_w=1.0, max_net_power_w=3000.0)
    tab = fc.operating_table(n_points=51)
    assert np.all(np.diff(tab["net_power_w"]) > 0)
    assert np.all(np.diff(tab["hydrogen_kg_s"]) >= 0)
    assert np.all(np.diff(tab["hydrogen_kg_s"][1:]) > 0)
    assert tab["net_power_w"][-1] == pytest.approx(3000.0)
    rebuilt = tab["stack_voltage_v"] * tab["stack_current_a"] - tab["bop_power_w"]
    np.testing.assert_allclose(rebuilt[1:], tab["net_power_w"][1:], rtol=2e-3)
    np.testing.assert_allclose(tab["hydrogen_kg_s"],
                               M_H2 * tab["stack_current_a"] * 72 / (2 * F), rtol=1e-9)


def test_system_efficiency_without_bop_is_voltage_ratio():
    """No balance of plant: eta = N V I / (m_H2 LHV) = V 2F / (M_H2 LHV) = V / 1.253 V.

    (Seed 002 eq. 8 uses the HHV voltage 1.482 V instead.)
    """
    fc = _system()
    tab = fc.operating_table(n_points=21)
    k = 10
    v_cell = tab["stack_voltage_v"][k] / 72
    eta = fc.system_efficiency(tab["net_power_w"][k])
    assert eta == pytest.approx(v_cell * 2 * F / (M_H2 * LHV_H2), rel=1e-3)


def test_rising_polarisation_curve_rejected():
    """A voltage that rises with current density is not a polarisation curve."""
    with pytest.raises(EmsInputError) as err:
        FuelCellSystem(10, 0.01, np.array([0.0, 1000.0, 2000.0]), np.array([0.9, 0.8, 0.85]))
    assert err.value.parameter == "fuel_cell.polarisation"


def test_non_increasing_current_density_rejected():
    """Current densities must increase."""
    with pytest.raises(EmsInputError) as err:
        FuelCellSystem(10, 0.01, np.array([0.0, 2000.0, 1000.0]), np.array([0.9, 0.8, 0.7]))
    assert err.value.parameter == "fuel_cell.polarisation"


def test_bop_exceeding_stack_power_rejected():
    """A system that never delivers net power cannot be tabulated."""
    fc = _system(bop_constant_w=1e6)
    with pytest.raises(EmsInputError) as err:
        fc.operating_table()
    assert err.value.parameter == "fuel_cell"
