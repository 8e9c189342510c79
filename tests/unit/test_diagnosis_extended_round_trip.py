"""Fitted candidates written to the extended TOML and read back (issue 13, fourth step, item 2).

The OCV hysteresis is a battery parameter now (``battery.hysteresis_v``,
``battery.hysteresis_charge_ah``): the extended TOML carries it, the replay of
the file reproduces the fitted model with no knob set, and ``ems simulate``
runs the file. Every knob the replay applies to the vehicle is checked the
same way: the replay of the written file equals the replay of the model under
diagnosis with the fitted knobs.
"""

import json

import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main
from ems.cycles import load as load_cycle
from ems.diagnosis.extend import NOT_IN_TOML, extended_vehicle_data, write_vehicle_toml
from ems.diagnosis.measured import read_measured
from ems.diagnosis.replay import NOMINAL, Knobs, ReplayModel
from ems.diagnosis.synth import synthesize
from ems.errors import EmsInputError
from ems.presets import load_vehicle, preset_data, vehicle_from_dict


@pytest.fixture(scope="module")
def bev():
    return load_vehicle("bev")


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory, bev):
    run = synthesize(bev, load_cycle("UDDS").slice(0, 400), {}, noise="none", seed=5,
                     initial_soc=0.8)
    path = tmp_path_factory.mktemp("rt") / "run.csv"
    run.write(path)
    return path


def _written(bev, knobs, tmp_path, name):
    data, notes = extended_vehicle_data(preset_data("bev"), bev, knobs, name=name,
                                        evidence="test")
    return load_vehicle(write_vehicle_toml(data, tmp_path / f"{name}.toml")), notes


# Every knob that is a vehicle parameter of a BEV, at a value the fit could give.
VEHICLE_KNOBS = {
    "hysteresis": Knobs(hysteresis_v=1.4, hysteresis_charge_ah=3.6),
    "resistance_and_charging": Knobs(r0_scale=1.6, charge_resistance_scale=1.8),
    "capacity": Knobs(capacity_scale=0.82),
    "ocv_offset": Knobs(ocv_offset_v=2.0),
    "rc_branch": Knobs(r1_ohm=0.04, tau_s=300.0),
    "body": Knobs(mass_scale=1.2, crr_scale=1.3, cd_scale=1.1),
    "road_force": Knobs(road_force_n=60.0, road_force_per_mps2=0.03),
    "aux": Knobs(aux_constant_w=700.0),
    "regen": Knobs(regen_fraction=0.5),
    "motor": Knobs(motor_efficiency_scale=0.9),
}


@pytest.mark.parametrize("label", sorted(VEHICLE_KNOBS))
def test_the_replay_of_the_written_file_is_the_fitted_model(tmp_path, bev, run_csv, label):
    knobs = VEHICLE_KNOBS[label]
    ext, _ = _written(bev, knobs, tmp_path, f"bev_{label}")
    data = read_measured(run_csv)
    fitted = ReplayModel(bev, data).outputs(knobs)
    again = ReplayModel(ext, data).outputs(NOMINAL)
    for name in fitted:
        if label == "capacity" and name == "soc":
            # The logged SOC is the BMS count at the rated capacity (the model's), and the
            # written file's rated capacity is the faded one: the same charge, another SOC.
            continue
        # The motor map is rescaled at its grid points (exact for the BEV's factor map);
        # everything else is the same vehicle.
        np.testing.assert_allclose(again[name], fitted[name], rtol=1e-6, atol=1e-6,
                                   err_msg=f"{label}: {name}")


def test_the_hysteresis_is_in_the_battery_section_and_changes_the_voltage(tmp_path, bev,
                                                                         run_csv):
    knobs = VEHICLE_KNOBS["hysteresis"]
    ext, notes = _written(bev, knobs, tmp_path, "bev_hyst")
    assert ext.battery.hysteresis_v == pytest.approx(1.4)
    assert ext.battery.hysteresis_charge_ah == pytest.approx(3.6)
    # The note says what ems simulate does with it (the plant has no hysteresis state).
    assert any("hysteresis" in n and "ems simulate" in n for n in notes)
    data = read_measured(run_csv)
    v_nominal = ReplayModel(bev, data).outputs(NOMINAL)["battery_voltage_v"]
    v_ext = ReplayModel(ext, data).outputs(NOMINAL)["battery_voltage_v"]
    # The UDDS start mostly discharges: the OCV falls below the curve, towards M = 1.4 V
    # (part of the way: 400 s move less charge than Q_h), never beyond M.
    shift = v_nominal - v_ext
    assert 0.3 < float(np.max(shift)) <= 1.4 + 1e-9


def test_ems_simulate_runs_the_extended_toml_with_a_hysteresis(tmp_path, capsys, bev):
    _written(bev, VEHICLE_KNOBS["hysteresis"], tmp_path, "bev_hyst_sim")
    path = tmp_path / "bev_hyst_sim.toml"
    assert main(["simulate", "--vehicle", str(path), "--cycle", "UDDS", "--json"]) == 0
    res = cli_results(capsys.readouterr().out)
    assert main(["simulate", "--vehicle", "bev", "--cycle", "UDDS", "--json"]) == 0
    ref = cli_results(capsys.readouterr().out)
    # The quasi-static plant runs the pack without the hysteresis state: the same run as
    # the preset's (in the replay the hysteresis shifts the current by about M / U).
    assert res["final_soc"] == pytest.approx(ref["final_soc"], rel=1e-12)


def test_a_negative_hysteresis_in_a_vehicle_file_is_refused():
    data = json.loads(json.dumps(preset_data("bev")))
    data["battery"]["hysteresis_v"] = -1.0
    with pytest.raises(EmsInputError, match="hysteresis_v"):
        vehicle_from_dict(data)


def test_what_stays_out_of_the_toml_is_not_a_vehicle_parameter():
    # Route, supervisor and sensor effects, and the genset's warm-up (the series
    # plant has no warm-up state): reported as notes, never silently dropped.
    assert set(NOT_IN_TOML) == {"grade_scale", "apu_tau_s", "current_offset_a", "current_gain",
                                "hysteresis_v", "cold_penalty"}
