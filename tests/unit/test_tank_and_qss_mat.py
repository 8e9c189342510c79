import numpy as np
import pytest
from scipy.io import savemat

from ems.components.electric_machine import (electrical_power_w, machine_from_qss_csv,
                                             machine_from_qss_mat)
from ems.components.tank import Tank, fuel_range_km, tank_level
from ems.errors import EmsInputError
from ems.simulate import simulate


def test_tank_level_and_range():
    tank = Tank(capacity_kg=1.8)
    assert tank_level(tank, 0.45) == pytest.approx(0.75)
    # Seed 002 Table 3: 6.82 g/km from a 1.8 kg tank gives FR = 265 km.
    assert fuel_range_km(tank, 6.82e-3 * 100, 100.0) == pytest.approx(265, rel=0.005)
    assert fuel_range_km(tank, 0.0, 10.0) == float("inf")


def test_tank_kpis_in_a_run():
    r = simulate("microcab_h2ev", "4xUDC", "fixed_power", power_w=1500)
    used_kg = r.kpis["h2_g"] / 1000
    assert r.kpis["tank_level_final"] == pytest.approx(1 - used_kg / 1.8)
    assert r.kpis["fuel_range_km"] == pytest.approx(1.8 / used_kg * r.kpis["distance_km"])


def test_qss_mat_map_equals_the_csv_export(tmp_path, qss_dir):
    """The .mat reader and the CSV reader give the same machine."""
    csv_machine = machine_from_qss_csv(qss_dir / "em_eta_map_qss_original.csv",
                                       qss_dir / "em_limits_qss_original.csv")
    savemat(tmp_path / "eta_EM_map.mat", {"eta_EM_map": csv_machine.table})
    savemat(tmp_path / "axes.mat", {"w_EM_row": csv_machine.speed_grid_rad_s,
                                    "T_EM_col": csv_machine.torque_grid_nm,
                                    "w_EM_max": csv_machine.limit_speed_rad_s,
                                    "T_EM_max": csv_machine.limit_torque_nm})
    mat_machine = machine_from_qss_mat(tmp_path / "eta_EM_map.mat", tmp_path / "axes.mat",
                                       scaling_factor=5.0)
    w, t = np.array([100.0, 300.0]), np.array([150.0, -90.0])
    p_mat, _ = electrical_power_w(mat_machine, w, t)
    p_csv, _ = electrical_power_w(csv_machine.scaled(5.0), w, t)
    np.testing.assert_allclose(p_mat, p_csv)


def test_qss_mat_missing_variables_are_named(tmp_path):
    savemat(tmp_path / "x.mat", {"eta_EM_map": np.ones((2, 2))})
    with pytest.raises(EmsInputError, match="w_EM_row"):
        machine_from_qss_mat(tmp_path / "x.mat")
