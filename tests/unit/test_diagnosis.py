"""Diagnosis pieces: replay, knobs, small dynamics, metrics, fitting, extended TOML, CLI."""

import json

import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main
from ems.cycles import load as load_cycle
from ems.diagnosis import ReplayModel, diagnose, read_measured, synthesize
from ems.diagnosis.candidates import CANDIDATES
from ems.diagnosis.extend import extended_vehicle_data, write_vehicle_toml
from ems.diagnosis.metrics import signal_metrics, steady_window
from ems.diagnosis.replay import (Knobs, engine_warmth, first_order_lag, grade_from_elevation,
                                  modified_vehicle)
from ems.diagnosis.synth import parse_effects
from ems.errors import EmsInputError
from ems.presets import load_vehicle, preset_data


@pytest.fixture(scope="module")
def bev():
    return load_vehicle("bev")


def _model(tmp_path, vehicle, effects, cycle=("UDDS", 0, 500), noise="default", seed=1,
           **kwargs):
    cyc = load_cycle(cycle[0]).slice(cycle[1], cycle[2])
    run = synthesize(vehicle, cyc, effects, noise=noise, seed=seed, initial_soc=0.8, **kwargs)
    path = run.write(tmp_path / f"run{seed}.csv")
    return ReplayModel(vehicle, read_measured(path))


def test_replay_reproduces_the_noise_free_generator(tmp_path, bev):
    """No effect, no noise: only the generator's finer step (0.1 s, a smoothed trace)
    separates it from the 1 s replay; on UDDS that leaves about 9 % NRMSE in voltage and
    current (the acceleration changes inside a step), so 15 % is the bound."""
    model = _model(tmp_path, bev, {}, noise="none")
    out = model.outputs()
    for name in ("battery_voltage_v", "battery_current_a"):
        err = (out[name] - model.targets[name])[model.masks[name]]
        assert np.sqrt(np.mean(err ** 2)) < 0.15 * np.std(model.targets[name]), name
    soc_err = (out["soc"] - model.targets["soc"])[model.masks["soc"]]
    assert np.max(np.abs(soc_err)) < 1e-4
    # Energy balance of the imposed-input replay: battery energy matches to 1 %.
    p = out["battery_voltage_v"] * out["battery_current_a"]
    pm = model.targets["battery_voltage_v"] * model.targets["battery_current_a"]
    assert abs(np.sum(p) - np.sum(pm)) < 0.01 * np.sum(np.abs(pm))


def test_knobs_change_the_components(bev):
    k = Knobs(r0_scale=2.0, capacity_scale=0.8, ocv_offset_v=1.5, r1_ohm=0.01, tau_s=100.0,
              mass_scale=1.1, crr_scale=1.5, cd_scale=0.9, aux_constant_w=200.0,
              regen_fraction=0.3)
    v = modified_vehicle(bev, k)
    b0, b = bev.battery, v.battery
    assert np.allclose(b.r_discharge_ohm, 2 * b0.r_discharge_ohm)
    assert b.capacity_ah == pytest.approx(0.8 * b0.capacity_ah)
    assert np.allclose(b.ocv_v, b0.ocv_v + 1.5)
    assert b.level == "thevenin" and b.r1_ohm * b.c1_f == pytest.approx(100.0)
    assert v.body.mass_kg == pytest.approx(1.1 * bev.body.mass_kg)
    assert v.auxiliary.constant_power_w == pytest.approx(bev.auxiliary.constant_power_w + 200)
    assert v.regen.fraction == 0.3
    assert modified_vehicle(bev, Knobs()) is bev


def test_first_order_lag_step_response():
    dt = np.full(200, 0.5)
    on = np.ones(200)
    out = first_order_lag(np.full(200, 1000.0), on, dt, 10.0)
    t = 0.5 * np.arange(1, 201)
    assert np.allclose(out, 1000.0 * (1 - np.exp(-t / 10.0)))
    on[100:] = 0
    assert np.all(first_order_lag(np.full(200, 1000.0), on, dt, 10.0)[100:] == 0)


def test_engine_warmth_rises_while_on_and_cools_slowly():
    dt = np.ones(300)
    on = np.r_[np.ones(100), np.zeros(200)]
    w = engine_warmth(on, dt, 50.0)
    assert w[99] == pytest.approx(1 - np.exp(-2.0))
    assert w[299] == pytest.approx(w[99] * np.exp(-200 / 500.0))


def test_grade_from_a_constant_slope():
    t = np.arange(0, 600.0)
    v = np.full(t.size, 10.0)
    dist = 10.0 * t
    grade = grade_from_elevation(t, v, 100 + 0.02 * dist, np.ones(t.size, bool))
    assert np.allclose(grade[30:-30], np.arctan(0.02), atol=1e-6)


def test_metrics_of_a_known_error():
    dt = np.ones(100)
    meas = np.r_[np.linspace(0, 1000, 50), np.full(50, 1000.0)]
    model = meas + 10.0
    m = signal_metrics("battery_power_w", meas, model, np.ones(100, bool), dt)
    assert m["rmse"] == pytest.approx(10.0) and m["bias"] == pytest.approx(10.0)
    assert m["end_of_cycle_error_percent"] == pytest.approx(100 * 1000 / meas.sum())
    assert m["steady_window_steps"][0] >= 49 and m["steady_state_error_percent"] == \
        pytest.approx(1.0)
    assert steady_window(np.full(30, 5.0), np.ones(30, bool)) is None


def test_parse_effects_converts_the_capacitance():
    e = parse_effects(["battery_rc:r1=0.016,c1=25000", "aux_constant:aux_power_w=300"])
    assert e["battery_rc"] == {"r1_ohm": 0.016, "tau_s": pytest.approx(400.0)}
    with pytest.raises(EmsInputError, match="Did you mean 'battery_rc'"):
        parse_effects(["battery_rx:r1=1"])


def test_hidden_resistance_found_with_its_value(tmp_path, bev):
    model = _model(tmp_path, bev, {"battery_resistance": {"r0_scale": 1.7}})
    diag = diagnose(model, max_effects=1)
    assert diag.named == ("battery_resistance",)
    value = diag.final.values_dict()["r0_scale"]
    assert value == pytest.approx(1.7, rel=0.05)
    std = diag.final.std[0]
    assert 0 < std < 0.05 * value


@pytest.mark.xfail(strict=True, reason="the Jacobian standard deviation (about 0.0046) treats "
                   "the 1 s residuals as independent; they are autocorrelated (the generator's "
                   "0.1 s step, a smoothing driver), and the fit is biased by as much: 1.673 "
                   "against the true 1.7, about 6 deviations (seeds 1-3 alike)")
def test_hidden_resistance_truth_within_three_standard_deviations(tmp_path, bev):
    """The reported uncertainty covers the truth: |fit - 1.7| <= 3 std."""
    model = _model(tmp_path, bev, {"battery_resistance": {"r0_scale": 1.7}})
    diag = diagnose(model, max_effects=1)
    value, std = diag.final.values_dict()["r0_scale"], diag.final.std[0]
    assert abs(value - 1.7) <= 3 * std


def test_clean_data_no_significant_cause(tmp_path, bev):
    diag = diagnose(_model(tmp_path, bev, {}, seed=3), max_effects=1)
    assert not diag.significant and diag.outcome == "agrees" and "within noise" in diag.verdict


def test_two_effects_found_by_greedy_selection(tmp_path, bev):
    model = _model(tmp_path, bev, {"battery_resistance": {"r0_scale": 1.8},
                                   "aux_constant": {"aux_power_w": 900.0}}, seed=4)
    diag = diagnose(model, max_effects=2)
    assert set(diag.named) == {"battery_resistance", "aux_constant"}
    values = diag.final.values_dict()
    assert values["r0_scale"] == pytest.approx(1.8, rel=0.1)
    assert values["aux_power_w"] == pytest.approx(900.0, rel=0.1)


def test_extended_toml_reproduces_the_fitted_knobs(tmp_path, bev):
    knobs = Knobs(r0_scale=1.5, capacity_scale=0.9, ocv_offset_v=2.0, r1_ohm=0.02, tau_s=300.0,
                  mass_scale=1.2, aux_constant_w=250.0, motor_efficiency_scale=0.9,
                  regen_fraction=0.4)
    data, notes = extended_vehicle_data(preset_data("bev"), bev, knobs, name="bev_ext",
                                        evidence="test")
    path = write_vehicle_toml(data, tmp_path / "bev_ext.toml")
    ext = load_vehicle(path)
    ref = modified_vehicle(bev, knobs)
    for field in ("r_discharge_ohm", "r_charge_ohm", "ocv_v"):
        assert np.allclose(getattr(ext.battery, field), getattr(ref.battery, field))
    assert ext.battery.capacity_ah == pytest.approx(ref.battery.capacity_ah)
    assert ext.battery.r1_ohm == pytest.approx(0.02) and \
        ext.battery.r1_ohm * ext.battery.c1_f == pytest.approx(300.0)
    assert ext.body.mass_kg == pytest.approx(ref.body.mass_kg)
    assert ext.auxiliary.constant_power_w == pytest.approx(ref.auxiliary.constant_power_w)
    from ems.components.electric_machine import electrical_power_w
    for torque, factor in ((50.0, 1 / 0.9), (-50.0, 0.9)):   # motoring, generating
        p_ext = electrical_power_w(ext.motor, 300.0, torque)[0]
        p_ref = electrical_power_w(bev.motor, 300.0, torque)[0]
        assert p_ext == pytest.approx(p_ref * factor)
    assert ext.regen.fraction == 0.4 and notes == []
    from ems.simulate import simulate
    assert simulate(path, "NEDC").feasible


@pytest.mark.parametrize("name, cycle, rel", [
    ("series_phev", "NEDC", 1e-12), ("bev", "US06", 1e-12), ("microcab_h2ev", "ECE15", 1e-12),
    # A loss-model (power) map is scaled at its grid points; between them the
    # interpolation blends where the power changes sign (observed 0.22 %).
    ("series_phev@fit", "UDDS", 5e-3)])
def test_the_extended_vehicle_is_the_fitted_one(name, cycle, rel):
    """Knobs applied once: the written vehicle's bus demand is the replay's (which scales
    the motor's electrical power on the demand), its battery the replay's battery."""
    from ems.diagnosis.extend import extended_vehicle
    from ems.diagnosis.replay import bus_power_w
    from ems.powertrains.plant import build_plant
    vehicle = load_vehicle(name)
    knobs = Knobs(r0_scale=1.3, motor_efficiency_scale=0.95, mass_scale=1.05)
    cyc = load_cycle(cycle)
    replayed = bus_power_w(build_plant(modified_vehicle(vehicle, knobs), cyc).demand, knobs)
    ext = extended_vehicle(vehicle, knobs)
    written = build_plant(ext, cyc).demand.bus_power_w
    np.testing.assert_allclose(written, replayed, rtol=0, atol=rel * np.max(np.abs(replayed)))
    np.testing.assert_array_equal(ext.battery.r_discharge_ohm,
                                  modified_vehicle(vehicle, knobs).battery.r_discharge_ohm)


def test_every_candidate_has_bounds_around_its_realistic_range(bev):
    class M:
        vehicle = bev
    for name, cand in CANDIDATES.items():
        for p in cand.parameters(M):
            lo, hi = p.realistic
            assert p.lower <= lo <= hi <= p.upper, (name, p.name)


def test_cli_synth_and_diagnose(tmp_path, capsys):
    csv = tmp_path / "run.csv"
    assert main(["synth", "--vehicle", "bev", "--cycle", "UDDS", "--effect",
                 "aux_constant:aux_power_w=800", "-o", str(csv), "--json"]) == 0
    assert cli_results(capsys.readouterr().out)["truth"]["aux_constant"]["aux_power_w"] == 800
    out = tmp_path / "rep"
    assert main(["diagnose", "--measured", str(csv), "--report", str(out),
                 "--max-effects", "1"]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "aux_constant explains the discrepancy" in text and "held-out gain [%]" in text
    # Progress on stderr, a line per candidate fit (issue 16), never on stdout.
    assert "] fitting aux_constant ..." in captured.err and " candidates] " in captured.err
    assert "fitting" not in text
    report = json.loads((out / "report.json").read_text())
    assert report["named"] == ["aux_constant"]
    assert {"report_md", "signals_png", "extended_vehicle_toml"} <= set(report["files"])
    ext = load_vehicle(out / "bev_extended.toml")
    assert ext.auxiliary.constant_power_w == pytest.approx(300 + 800, rel=0.05)


@pytest.mark.parametrize("argv, message", [
    (["diagnose", "--measured", "nope.csv"], "file not found"),
    (["synth", "--effect", "nothing:x=1", "-o", "x.csv"], "unknown effect 'nothing'"),
    (["synth", "--effect", "aux_constant:watts=1", "-o", "x.csv"], "has no parameter 'watts'"),
])
def test_cli_user_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_imposed_output_and_closed_loop_replay(tmp_path):
    """The measured fuel-cell output can drive the plant instead of the command; without an
    imposed column the header's supervisor closes the loop."""
    agv = load_vehicle("han_agv")
    run = synthesize(agv, load_cycle("AGV").slice(0, 300), {}, seed=5, initial_soc=0.6,
                     apu_power_w=6000.0)
    path = run.write(tmp_path / "agv.csv")
    data = read_measured(path)
    data.meta["impose"] = "fc_power_w"
    model = ReplayModel(agv, data)
    assert model.impose == "fc_power_w" and "fc_power_w" not in model.compared
    assert CANDIDATES["apu_ramp"].applies(model)          # a measured output hides the ramp
    err = model.outputs()["battery_current_a"] - model.targets["battery_current_a"]
    assert np.sqrt(np.mean(err[model.masks["battery_current_a"]] ** 2)) < 3.0
    phev = load_vehicle("series_phev")
    run = synthesize(phev, load_cycle("NEDC").slice(0, 400), {}, seed=6, initial_soc=0.45)
    data = read_measured(run.write(tmp_path / "phev.csv"))
    data.meta.update(impose="none", strategy="thermostatic")
    closed = ReplayModel(phev, data)
    out = closed.outputs()
    assert closed.impose is None and np.all(np.isfinite(out["battery_voltage_v"]))


def _fit(test_cost, bic):
    from ems.diagnosis.fitting import Fit
    from ems.diagnosis.replay import NOMINAL
    return Fit(("x",), (), np.zeros(0), test_cost, test_cost, bic, bic, NOMINAL)


@pytest.mark.parametrize("gain, delta_bic, expected", [
    (0.2001, 10.0, True),   # at the thresholds (1 - 0.8 is 0.19999999999999996 in floats)
    (0.25, 40.0, True),
    (0.1999, 40.0, False),  # held-out gain just short of 20 %
    (0.06, 40.0, False),    # a 5 % threshold would accept this
    (0.50, 9.99, False),    # BIC change just short of 10
    (0.50, 2.5, False),     # a BIC threshold of 2 would accept this
])
def test_significance_thresholds(gain, delta_bic, expected):
    """docs/diagnosis.md: significant when the held-out cost falls by at least 20 % and the
    BIC by at least 10 (Kass & Raftery's "very strong" evidence)."""
    from ems.diagnosis.fitting import is_significant
    reference = _fit(1.0, 500.0)
    candidate = _fit(1.0 - gain, 500.0 - delta_bic)
    assert is_significant(reference, candidate) is expected
