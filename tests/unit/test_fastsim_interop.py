"""FASTSim 3 interop: cycle files round-trip, a BEV file becomes an ems vehicle with a report."""

import json

import numpy as np
import pytest

from ems import cycles
from ems.errors import EmsInputError
from ems.interop import fastsim

# A FASTSim 3 cycle as its CSV writer lays it out (time, speed, grade as rise/run),
# with a column ems does not use.
FASTSIM_CSV = """time_seconds,speed_meters_per_second,grade,temp_amb_air_kelvin
0,0,0,295.15
1,0.5,0.01,295.15
2,1.25,0.02,295.15
3,2.5,0.02,295.15
4,2.0,-0.01,295.15
5,0,0,295.15
"""


def test_fastsim_cycle_round_trips_through_ems(tmp_path):
    src = tmp_path / "trip.csv"
    src.write_text(FASTSIM_CSV)
    cyc = fastsim.read_cycle(src)
    assert cyc.name == "trip"
    np.testing.assert_array_equal(cyc.time_s, [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(cyc.speed_mps, [0, 0.5, 1.25, 2.5, 2.0, 0])
    # FASTSim's grade is rise over run; ems keeps the angle.
    np.testing.assert_allclose(np.tan(cyc.grade_rad), [0, 0.01, 0.02, 0.02, -0.01, 0], atol=1e-15)
    assert "temp_amb_air_kelvin" in cyc.provenance["ignored"]
    out = fastsim.write_cycle(cyc, tmp_path / "back.csv")
    header = out.read_text().splitlines()[0]
    assert header == "time_seconds,speed_meters_per_second,grade"
    again = fastsim.read_cycle(out)
    np.testing.assert_array_equal(again.time_s, cyc.time_s)
    np.testing.assert_array_equal(again.speed_mps, cyc.speed_mps)
    np.testing.assert_allclose(again.grade_rad, cyc.grade_rad, rtol=1e-15, atol=1e-18)


@pytest.mark.parametrize("suffix", [".csv", ".json", ".yaml"])
def test_bundled_cycle_written_for_fastsim_reads_back_equal(tmp_path, suffix):
    if suffix == ".yaml":
        pytest.importorskip("yaml")
    udds = cycles.load("UDDS")
    path = fastsim.write_cycle(udds, tmp_path / f"udds{suffix}")
    back = fastsim.read_cycle(path)
    np.testing.assert_array_equal(back.time_s, udds.time_s)
    np.testing.assert_array_equal(back.speed_mps, udds.speed_mps)
    assert back.distance_m == pytest.approx(udds.distance_m, rel=1e-12)
    if suffix == ".json":
        data = json.loads(path.read_text())
        assert set(data) == {"name", "time_seconds", "speed_meters_per_second"}


def test_cycle_without_speed_column_names_it(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_seconds,speed_mph\n0,0\n1,1\n")
    with pytest.raises(EmsInputError, match="speed_meters_per_second"):
        fastsim.read_cycle(bad)


def _interp(xs, ys):
    return {"data": {"grid": [{"v": 1, "dim": [len(xs)], "data": xs}],
                     "values": {"v": 1, "dim": [len(ys)], "data": ys}},
            "strategy": "Linear", "extrapolate": "Error"}


#: A FASTSim 3 BEV in its schema (values of a compact BEV, hand-written for the test).
BEV = {
    "name": "Test BEV", "min_fastsim_version": "3.1.0",
    "pt_type": {"BEV": {
        "res": {"thrml": "None", "pwr_out_max_watts": 1.0e6, "energy_capacity_joules": 1.8e8,
                "eff_interp": {"Constant": 0.985}, "min_soc": 0.03, "max_soc": 0.98,
                "state": {"soc": 0.9}},
        "em": {"eff_interp_achieved": _interp([0, 0.02, 0.1, 0.4, 1.0], [0.84, 0.86, 0.92, 0.95, 0.93]),
               "pwr_out_max_watts": 100000.0},
        "transmission": {"eff_interp": 0.92}}},
    "chassis": {"drag_coef": 0.33, "frontal_area_square_meters": 2.5, "wheel_rr_coef": 0.009,
                "wheel_inertia_kilogram_square_meters": 0.8, "num_wheels": 4,
                "wheel_radius_meters": 0.31, "drive_type": "FWD", "drive_axle_weight_frac": 0.61,
                "glider_mass_kilograms": 1500.0, "cargo_mass_kilograms": 136.0},
    "cabin": "None", "hvac": "None", "mass_kilograms": 1600.0, "pwr_aux_base_watts": 250.0,
}


def test_fastsim_bev_becomes_an_ems_vehicle_with_a_report(tmp_path):
    path = tmp_path / "bev.json"
    path.write_text(json.dumps(BEV))
    imported = fastsim.read_vehicle(path)
    v, report = imported.vehicle, imported.report
    assert imported.fastsim_kind == "BEV" and v.kind == "bev" and v.name == "Test_BEV"
    assert v.body.mass_kg == 1600.0 and v.body.drag_coefficient == 0.33
    assert v.body.air_density_kg_m3 == fastsim.FASTSIM_AIR_DENSITY_KG_M3
    assert v.battery.nominal_energy_j == pytest.approx(1.8e8, rel=1e-9)
    assert (v.battery.soc_min, v.battery.soc_max) == (0.03, 0.98)
    assert v.transmission.efficiency == 0.92 and v.auxiliary.constant_power_w == 250.0
    # The limit curve is interpolated between speed nodes: its power peaks a little above rated.
    assert v.motor.max_power_w == pytest.approx(1e5, rel=3e-3)
    # The motor follows FASTSim's efficiency against the fraction of rated power.
    from ems.components.electric_machine import electrical_power_w
    w = np.array([300.0])
    for frac, eff in ((0.4, 0.95), (1.0, 0.93), (0.1, 0.92)):
        t = frac * 1e5 / w
        p_el, ok = electrical_power_w(v.motor, w, t)
        assert ok[0] and w[0] * t[0] / p_el[0] == pytest.approx(eff, rel=2e-3)
    # Regenerating, FASTSim clamps the negative power fraction to its grid's first point.
    t = -0.4 * 1e5 / w
    p_el, ok = electrical_power_w(v.motor, w, t)
    assert ok[0] and p_el[0] / (w[0] * t[0]) == pytest.approx(0.84, rel=1e-9)
    assert "chassis.drive_axle_weight_frac" in report.not_mapped
    assert "battery.ocv_v" in report.assumed and "body.mass_kg" in report.mapped
    assert "not mapped" in str(report)


def test_translated_bev_runs_and_writes_back(tmp_path):
    from ems.simulate import simulate
    path = tmp_path / "bev.json"
    path.write_text(json.dumps(BEV))
    v = fastsim.read_vehicle(path).vehicle
    r = simulate(v, "UDDS", "battery_only")
    assert r.feasible and 80 < r.kpis["battery_wh_per_km"] < 200
    out, report = fastsim.write_vehicle(v, tmp_path / "back.json")
    data = json.loads(out.read_text())
    assert data["pt_type"]["BEV"]["res"]["energy_capacity_joules"] == pytest.approx(1.8e8, rel=1e-9)
    assert data["chassis"]["drag_coef"] == 0.33 and data["mass_kilograms"] == 1600.0
    again = fastsim.read_vehicle(out).vehicle
    r2 = simulate(again, "UDDS", "battery_only")
    assert r2.kpis["battery_wh_per_km"] == pytest.approx(r.kpis["battery_wh_per_km"], rel=0.02)


def test_conventional_fastsim_vehicle_reports_what_does_not_map(tmp_path):
    conv = {**BEV, "pt_type": {"Conv": {"fs": {}, "fc": {"pwr_out_max_watts": 1e5},
                                        "transmission": {"eff_interp": 0.875}}}}
    path = tmp_path / "conv.json"
    path.write_text(json.dumps(conv))
    imported = fastsim.read_vehicle(path)
    assert imported.vehicle is None and imported.fastsim_kind == "Conv"
    assert "pt_type.Conv.fc" in imported.report.not_mapped


def test_yaml_vehicle_file(tmp_path):
    yaml = pytest.importorskip("yaml")
    path = tmp_path / "bev.yaml"
    path.write_text("---\n" + yaml.safe_dump(BEV))
    assert fastsim.read_vehicle(path).vehicle.kind == "bev"
