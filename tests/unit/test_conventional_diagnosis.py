"""Diagnosis of an engine-only vehicle: replay, a hidden engine effect, calibration across runs."""

import json

import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main
from ems.cycles import DriveCycle
from ems.diagnosis.conventional import modified_conventional, replay_model
from ems.diagnosis.extend import extended_vehicle_data, write_vehicle_toml
from ems.diagnosis.fitting import diagnose
from ems.diagnosis.loggers import read_any
from ems.diagnosis.measured import parse_measured_text
from ems.diagnosis.replay import Knobs
from ems.errors import EmsInputError
from ems.powertrains.demand import cycle_demand
from ems.presets import bundled_data_path, load_vehicle, vehicle_data
from ems.simulate import simulate

UDDS = "measured/anl_d3_camry_2018/61811012 Test Data.txt"


@pytest.fixture(scope="module")
def camry():
    return load_vehicle("camry_2018")


@pytest.fixture(scope="module")
def udds(camry):
    return read_any(bundled_data_path(UDDS))


def _synthetic(camry, knobs, n=1400, seed=3, noise_gps=0.02):
    """The Camry's own model with ``knobs`` on the first n s of the real UDDS speed, noised."""
    speed = read_any(bundled_data_path(UDDS)).speed_mps[:n]
    t = np.arange(n, dtype=float)
    d = cycle_demand(modified_conventional(camry, knobs), DriveCycle("u", t, speed))
    rate = d.engine_fuel_power_w / camry.engine.fuel_lhv_j_per_kg * 1e3
    # The model's step k is (t[k], t[k+1]]; samples are the step means' neighbours.
    sample = np.concatenate(([rate[0]], 0.5 * (rate[1:] + rate[:-1]), [rate[-1]]))
    sample = sample + np.random.default_rng(seed).normal(0.0, noise_gps, n)
    text = "time_s,speed_mps,fuel_rate_gps\n" + "".join(
        f"{a:.1f},{b:.4f},{max(c, 0.0):.5f}\n" for a, b, c in zip(t, speed, sample))
    return parse_measured_text(text, source="synthetic")


def test_replay_warm_up_equals_the_vehicle_with_the_warm_up(camry, udds):
    m = replay_model(camry, udds)
    k = Knobs(cold_penalty=0.4, warmup_s=300.0, engine_efficiency_scale=1.1)
    d = cycle_demand(modified_conventional(camry, k), m.cycle)
    expected = d.engine_fuel_power_w / camry.engine.fuel_lhv_j_per_kg * 1e3
    np.testing.assert_allclose(m.outputs(k)["fuel_rate_gps"], expected, rtol=1e-12)


def test_a_hidden_idle_fuel_rate_is_named_and_recovered(camry):
    data = _synthetic(camry, Knobs(idle_fuel_scale=2.0))
    diag = diagnose(replay_model(camry, data), max_effects=1,
                    candidates=["idle_fuel", "engine_efficiency", "engine_accessory",
                                "engine_warmup", "vehicle_mass"])
    assert diag.named == ("idle_fuel",)
    # 5 %: 0.02 g/s noise on 1400 samples of which about 250 idle (the 1 s sampling of the
    # model's own steps adds a smoothing error of about 0.04 g/s in transients).
    assert diag.final.values_dict()["idle_fuel_scale"] == pytest.approx(2.0, rel=0.05)


def test_clean_synthetic_run_names_nothing(camry):
    diag = diagnose(replay_model(camry, _synthetic(camry, Knobs())), max_effects=1,
                    candidates=["idle_fuel", "engine_efficiency", "engine_warmup"])
    assert not diag.significant


def test_extended_toml_reproduces_the_calibrated_replay_in_ems_simulate(camry, udds, tmp_path):
    k = Knobs(engine_efficiency_scale=1.15, engine_friction_nm=-5.0, idle_fuel_scale=1.3,
              cutoff_min_speed_rad_s=150.0, accessory_load_w=100.0, cold_penalty=0.2,
              warmup_s=200.0, transmission_efficiency_scale=0.98, road_force_n=20.0,
              shift_min_speed_rad_s=110.0, cd_scale=1.1)
    m = replay_model(camry, udds)
    data, _ = extended_vehicle_data(vehicle_data("camry_2018"), camry, k, name="camry_ext",
                                    evidence="test")
    path = write_vehicle_toml(data, tmp_path / "camry_ext.toml")
    result = simulate(load_vehicle(path), m.cycle)
    replayed = np.sum(m.outputs(k)["fuel_rate_gps"] * np.diff(m.cycle.time_s)) / 1e3
    assert result.kpis["fuel_kg"] == pytest.approx(replayed, rel=1e-9)


def test_conventional_refuses_an_imposed_column(camry, udds):
    udds.meta["impose"] = "apu_power_w"
    try:
        with pytest.raises(EmsInputError, match="no APU input"):
            replay_model(camry, udds)
    finally:
        del udds.meta["impose"]


def _d3_slice(src, dst, seconds):
    lines = open(src).read().splitlines()
    dst.write_text("\n".join(lines[:seconds + 1]) + "\n")
    dst.with_suffix(".toml").write_text('vehicle = "camry_2018"\nfuel_density_g_per_cc = 0.745\n')
    return dst


def test_cli_calibrates_on_two_runs_and_validates_on_a_third(tmp_path, capsys):
    src = bundled_data_path(UDDS)
    hw = bundled_data_path("measured/anl_d3_camry_2018/61811013 Test Data.txt")
    a = _d3_slice(src, tmp_path / "a Test Data.txt", 300)
    b = _d3_slice(hw, tmp_path / "b Test Data.txt", 300)
    c = _d3_slice(src, tmp_path / "c Test Data.txt", 500)
    out = tmp_path / "rep"
    assert main(["diagnose", "--measured", str(a), str(b), "--validate", str(c), "--report",
                 str(out), "--candidates", "engine_efficiency,idle_fuel", "--max-effects", "1",
                 "--json"]) == 0
    summary = cli_results(capsys.readouterr().out)
    roles = [(r["run"], r["role"]) for r in summary["runs"]]
    assert roles == [("a Test Data.txt", "fitted"), ("b Test Data.txt", "fitted"),
                     ("c Test Data.txt", "validation")]
    assert {"fuel_measured_g", "fuel_error_calibrated_percent",
            "fuel_rate_rmse_as_given_gps"} <= set(summary["runs"][2])
    assert json.loads((out / "report.json").read_text())["runs"] == summary["runs"]
    md = (out / "report.md").read_text()
    assert "validation" in md and "```" not in md.split("## Runs:")[1]
    # The runs table is a pipe table: a header, the rule, one line per run.
    runs = [line for line in md.split("## Runs:")[1].splitlines() if line.startswith("|")]
    assert runs[0].startswith("| run | role |") and runs[1].startswith("|---") and len(runs) == 5


def test_a_hot_start_header_removes_the_warm_up_penalty(camry):
    data = _synthetic(camry, Knobs(), n=300)
    k = Knobs(cold_penalty=0.5, warmup_s=200.0)
    cold = replay_model(camry, data).outputs(k)["fuel_rate_gps"]
    data.meta["initial_warmth"] = "1"
    hot = replay_model(camry, data).outputs(k)["fuel_rate_gps"]
    nominal = replay_model(camry, data).outputs(Knobs())["fuel_rate_gps"]
    np.testing.assert_allclose(hot, nominal, rtol=1e-12)
    assert cold[0] == pytest.approx(1.5 * nominal[0], rel=0.01)  # 0.5 extra, barely warmed
    data.meta["initial_warmth"] = "2"
    with pytest.raises(EmsInputError, match="initial_warmth"):
        replay_model(camry, data)
