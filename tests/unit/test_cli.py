import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main


def test_cycles_list_table_and_json(capsys):
    assert main(["cycles"]) == 0
    table = capsys.readouterr().out
    assert "distance [km]" in table and "NEDC" in table
    assert main(["cycles", "--json"]) == 0
    rows = cli_results(capsys.readouterr().out)
    nedc = next(r for r in rows if r["name"] == "NEDC")
    assert nedc["duration_s"] == 1180.0 and "distance_km" in nedc


def test_cycles_show_plot_and_user_csv(tmp_path, capsys, monkeypatch):
    figures = captured_figures(monkeypatch)
    png = tmp_path / "nedc.png"
    assert main(["cycles", "show", "NEDC", "--plot", str(png), "--json"]) == 0
    info = cli_results(capsys.readouterr().out)
    assert png.is_file() and info["plot"] == str(png)
    # NEDC has a gear signal: speed and gear panels; the speed trace is the cycle's, in km/h.
    (fig,) = figures
    axes = _axes(fig)
    assert set(axes) == {"speed [km/h]", "gear [-]"}
    # One trace; the other lines are the phase markers (two points each).
    (line,) = [ln for ln in axes["speed [km/h]"].get_lines() if len(ln.get_xdata()) > 2]
    nedc = __import__("ems").cycles.load("NEDC")
    assert line.get_ydata().max() == pytest.approx(120.0) and line.get_xdata().size == 1181
    assert fig.axes[-1].get_xlabel() == "time [s]" and "NEDC" in fig.axes[0].get_title()
    assert nedc.n_samples == 1181
    csv = tmp_path / "mine.csv"
    csv.write_text("time_s,speed_kmh\n0,0\n1,3.6\n2,7.2\n3,3.6\n4,0\n")
    assert main(["cycles", "show", str(csv), "--json"]) == 0
    assert cli_results(capsys.readouterr().out)["duration_s"] == 4.0


def test_user_mistakes_give_one_line_and_status_2(tmp_path, capsys):
    assert main(["cycles", "show", "NEDX"]) == 2
    err = capsys.readouterr().err
    assert "unknown drive cycle 'NEDX'" in err and "Traceback" not in err
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_mps\n0,0\n1,x\n")
    assert main(["cycles", "show", str(bad)]) == 2
    assert "line 3, column 'speed_mps'" in capsys.readouterr().err


def _commands():
    """Every subcommand of the parser, with its description (or one-line help) and options."""
    import argparse
    from ems.cli import build_parser
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in action._choices_actions}
    return {name: (sub.description or helps[name], [o for a in sub._actions for o in a.option_strings
                                 if o.startswith("--") and o != "--help"])
            for name, sub in action.choices.items()}


COMMANDS = _commands()


def test_every_documented_command_is_registered():
    assert {"cycles", "simulate", "dp", "bench", "sweep", "vehicles", "compare-forward",
            "diagnose", "synth"} <= set(COMMANDS)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_on_every_command(command, capsys):
    """``ems COMMAND --help`` exits 0 and prints its usage, its description and every option."""
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: ems {command}") or f"ems {command}" in out.splitlines()[0]
    summary, options = COMMANDS[command]
    assert summary and " ".join(summary.split()[:3]) in " ".join(out.split())
    missing = [o for o in options if o not in out]
    assert not missing, missing


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert all(command in out for command in COMMANDS)


def captured_figures(monkeypatch):
    """Figures saved by ems.plotting, kept for inspection instead of only written."""
    from matplotlib.figure import Figure
    saved = []
    original = Figure.savefig

    def keep(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def _axes(fig):
    return {ax.get_ylabel(): ax for ax in fig.axes}


def test_simulate_table_json_csv_and_plot(tmp_path, capsys, monkeypatch):
    figures = captured_figures(monkeypatch)
    csv_path, png = tmp_path / "run.csv", tmp_path / "run.png"
    assert main(["simulate", "--vehicle", "series_phev", "--cycle", "NEDC", "--strategy",
                 "thermostatic", "--csv", str(csv_path), "--plot", str(png)]) == 0
    table = capsys.readouterr().out
    assert "fuel [L/100km]" in table and "final SOC [-]" in table
    assert main(["simulate", "--json"]) == 0
    row = cli_results(capsys.readouterr().out)
    assert {"fuel_l_per_100km", "final_soc", "apu_on_time_s", "wall_time_s"} <= set(row)
    lines = csv_path.read_text().splitlines()
    header = next(line for line in lines if not line.startswith("#")).split(",")
    assert header[:2] == ["time_s", "soc"] and "battery_power_w" in header
    assert len(lines) == 3 + 1 + 1180
    # Four panels; the power panel has the three flows with a legend; the SOC
    # panel plots the run's SOC (from the CSV written by the same run).
    (fig,) = figures
    axes = _axes(fig)
    # a series hybrid's APU is named for what it is (a fuel cell would read "fuel cell")
    assert list(axes) == ["speed [km/h]", "SOC [-]", "power [kW]", "genset on [-]"]
    power = axes["power [kW]"]
    assert [t.get_text() for t in power.get_legend().get_texts()] == ["bus demand", "battery",
                                                                     "genset to bus"]
    assert len(power.get_lines()) == 3
    rows = [line.split(",") for line in lines if not line.startswith("#")][1:]
    soc_column = np.array([float(r[1]) for r in rows])
    (soc_line,) = axes["SOC [-]"].get_lines()
    np.testing.assert_allclose(soc_line.get_ydata()[1:], soc_column, rtol=1e-9)


def test_simulate_strategy_parameters_and_errors(capsys):
    assert main(["simulate", "--vehicle", "han_agv", "--cycle", "AGV", "--param",
                 "power_w=2500", "--json"]) == 0
    assert cli_results(capsys.readouterr().out)["strategy"] == "fixed_power"
    assert main(["simulate", "--vehicle", "han_agv", "--param", "power_w"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err
    assert main(["simulate", "--vehicle", "series_phevv"]) == 2
    assert "Did you mean 'series_phev'" in capsys.readouterr().err


def test_vehicles_list_and_show_with_sources(capsys):
    assert main(["vehicles", "--json"]) == 0
    names = {r["name"] for r in cli_results(capsys.readouterr().out)}
    assert {"series_phev", "ice_baseline", "microcab_h2ev", "han_agv", "bev"} <= names
    assert main(["vehicles", "show", "series_phev", "--json"]) == 0
    params = cli_results(capsys.readouterr().out)["parameters"]
    mass = next(p for p in params if p["parameter"] == "body.mass_kg")
    assert mass["value"] == 1500.0 and "seed 003 Table 1" in mass["source"]


def test_a_user_toml_works_wherever_a_preset_name_does(tmp_path, capsys):
    """A lighter copy of series_phev from a TOML file draws less from the battery in EV mode.

    (Under the latch the battery figure is not monotone in mass: a lighter car
    starts its genset later, so the battery supplies a larger share.)"""
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_presets import _dump_toml, _modified
    data = _modified("series_phev")
    data["body"]["mass_kg"] = 1200.0
    path = tmp_path / "light.toml"
    path.write_text(_dump_toml(data))
    assert main(["simulate", "--vehicle", str(path), "--strategy", "battery_only",
                 "--json"]) == 0
    light = cli_results(capsys.readouterr().out)
    assert main(["simulate", "--vehicle", "series_phev", "--strategy", "battery_only",
                 "--json"]) == 0
    base = cli_results(capsys.readouterr().out)
    assert light["battery_wh_per_km"] < base["battery_wh_per_km"]
    assert main(["vehicles", "show", str(path), "--json"]) == 0
    assert cli_results(capsys.readouterr().out)["name"] == "series_phev"


@pytest.mark.parametrize("argv, message", [
    (["sweep", "--cycles", "ECE15", "--param", "bogus=1:2:3"], "has no parameter 'bogus'"),
    (["dp", "--cycle", "ECE15", "--nx", "101", "--nu", "11", "--start-cost-g", "-5"], ">= 0"),
    (["dp", "--cycle", "ECE15", "--nx", "101", "--nu", "11", "--final-soc", "1.5"],
     "outside the battery's window"),
    (["dp", "--cycle", "ECE15", "--nx", "101", "--nu", "11", "--final-soc", "nan"],
     "outside the battery's window"),
])
def test_bad_options_are_errors_not_results(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_directory_is_not_a_vehicle(tmp_path, capsys):
    assert main(["simulate", "--vehicle", str(tmp_path), "--cycle", "ECE15"]) == 2
    assert "cannot read the file" in capsys.readouterr().err
