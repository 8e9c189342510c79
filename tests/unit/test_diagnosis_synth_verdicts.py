"""ems synth for every preset, infeasible runs refused, the forward generator, the outcomes.

Issue 13, items 6 and 7.
"""

import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main
from ems.errors import EmsInputError


def test_synth_conventional_car(tmp_path, capsys):
    out = tmp_path / "ice.csv"
    assert main(["synth", "--vehicle", "ice_baseline", "--cycle", "UDDS", "--duration-s", "300",
                 "-o", str(out), "--json"]) == 0
    row = cli_results(capsys.readouterr().out)
    assert row["infeasible_steps"] == 0
    from ems.diagnosis.measured import read_measured
    data = read_measured(out)
    fuel = data.signals["fuel_rate_gps"]
    # A car driving UDDS burns fuel: about 0.3-1 g/s on average.
    assert 0.1 < np.nanmean(fuel) < 3.0


def test_synth_refuses_a_run_its_plant_calls_infeasible(tmp_path):
    out = tmp_path / "bad.csv"
    with pytest.raises(EmsInputError, match="infeasible"):
        main_args = ["synth", "--vehicle", "bev", "--cycle", "UDDS", "--initial-soc", "0.06",
                     "-o", str(out)]
        _run_raising(main_args)
    assert not out.exists()


def _run_raising(argv):
    """Parse with the real CLI and call the command itself, so the error is seen."""
    import argparse

    from ems.diagnosis.cli import add_commands
    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_synth_flags_an_infeasible_run_when_allowed(tmp_path, capsys):
    out = tmp_path / "bad.csv"
    assert main(["synth", "--vehicle", "bev", "--cycle", "UDDS", "--initial-soc", "0.06",
                 "--allow-infeasible", "-o", str(out), "--json"]) == 0
    row = cli_results(capsys.readouterr().out)
    assert row["infeasible_steps"] > 0 and "SOC" in row["infeasible_reason"]
    assert "INFEASIBLE" in out.read_text().splitlines()[7]


def test_forward_generator_drives_its_own_speed():
    from ems.cycles import load
    from ems.diagnosis.synth import forward_generator, synthesize
    from ems.presets import load_vehicle
    cycle = load("UDDS").slice(0, 200)
    run = synthesize(load_vehicle("bev"), cycle, {}, seed=1, noise="none",
                     generator=forward_generator)
    ref = np.interp(run.time_s, cycle.time_s - cycle.time_s[0], cycle.speed_mps)
    # A PI driver follows the trace within about 2 km/h, not exactly.
    err = np.abs(run.speed_mps - ref)
    assert 0.0 < err.max() < 2.0
    assert run.infeasible_steps == 0


def test_report_json_has_the_outcome_fields(tmp_path):
    from ems.cycles import load
    from ems.diagnosis.fitting import diagnose
    from ems.diagnosis.measured import read_measured
    from ems.diagnosis.outcome import OUTCOMES
    from ems.diagnosis.replay import ReplayModel
    from ems.diagnosis.report import summarise
    from ems.diagnosis.synth import synthesize
    from ems.presets import load_vehicle
    bev = load_vehicle("bev")
    run = synthesize(bev, load("UDDS").slice(0, 300), {"aux_constant": {"aux_power_w": 900}},
                     seed=2)
    path = tmp_path / "r.csv"
    run.write(path)
    diag = diagnose(ReplayModel(bev, read_measured(path)), max_effects=1,
                    candidates=["aux_constant", "vehicle_mass", "current_offset"])
    s = summarise(diag)
    assert s["outcome"] in OUTCOMES
    d = s["discrepancy"]
    assert d["held_out_cost_noise_units"] == pytest.approx(diag.nominal.test_cost)
    assert s["outcome"] == "explained" and s["named"] == ["aux_constant"], s["verdict"]
    assert {r["regime"] for r in d["regimes"]} >= {"standstill", "accelerating"}
    assert d["signals"][0]["held_out_cost_noise_units"] >= d["signals"][-1][
        "held_out_cost_noise_units"]
    # dBIC: one sign in the table and in the verdict (positive: lower BIC).
    top = s["ranking"][0]
    assert top["delta_bic"] > 0 and f"BIC lower by {top['delta_bic']:.1f}" in s["verdict"]
