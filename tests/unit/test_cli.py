import json

import pytest

from ems.cli import main


def test_cycles_list_table_and_json(capsys):
    assert main(["cycles"]) == 0
    table = capsys.readouterr().out
    assert "distance [km]" in table and "NEDC" in table
    assert main(["cycles", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    nedc = next(r for r in rows if r["name"] == "NEDC")
    assert nedc["duration_s"] == 1180.0 and "distance_km" in nedc


def test_cycles_show_plot_and_user_csv(tmp_path, capsys):
    png = tmp_path / "nedc.png"
    assert main(["cycles", "show", "NEDC", "--plot", str(png), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000 and info["plot"] == str(png)
    csv = tmp_path / "mine.csv"
    csv.write_text("time_s,speed_kmh\n0,0\n1,3.6\n2,7.2\n3,3.6\n4,0\n")
    assert main(["cycles", "show", str(csv), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["duration_s"] == 4.0


def test_user_mistakes_give_one_line_and_status_2(tmp_path, capsys):
    assert main(["cycles", "show", "NEDX"]) == 2
    err = capsys.readouterr().err
    assert "unknown drive cycle 'NEDX'" in err and "Traceback" not in err
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_mps\n0,0\n1,x\n")
    assert main(["cycles", "show", str(bad)]) == 2
    assert "line 3, column 'speed_mps'" in capsys.readouterr().err


def test_help_on_every_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["cycles", "--help"])
    assert info.value.code == 0
    assert "bundled drive cycles" in capsys.readouterr().out


def test_simulate_table_json_csv_and_plot(tmp_path, capsys):
    csv_path, png = tmp_path / "run.csv", tmp_path / "run.png"
    assert main(["simulate", "--vehicle", "series_phev", "--cycle", "NEDC", "--strategy",
                 "thermostatic", "--csv", str(csv_path), "--plot", str(png)]) == 0
    table = capsys.readouterr().out
    assert "fuel [L/100km]" in table and "final SOC [-]" in table
    assert main(["simulate", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert {"fuel_l_per_100km", "final_soc", "apu_on_time_s", "wall_time_s"} <= set(row)
    lines = csv_path.read_text().splitlines()
    header = next(line for line in lines if not line.startswith("#")).split(",")
    assert header[:2] == ["time_s", "soc"] and "battery_power_w" in header
    assert len(lines) == 3 + 1 + 1180
    assert png.stat().st_size > 20_000


def test_simulate_strategy_parameters_and_errors(capsys):
    assert main(["simulate", "--vehicle", "han_agv", "--cycle", "AGV", "--param",
                 "power_w=2500", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["strategy"] == "fixed_power"
    assert main(["simulate", "--vehicle", "han_agv", "--param", "power_w"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err
    assert main(["simulate", "--vehicle", "series_phevv"]) == 2
    assert "Did you mean 'series_phev'" in capsys.readouterr().err


def test_vehicles_list_and_show_with_sources(capsys):
    assert main(["vehicles", "--json"]) == 0
    names = {r["name"] for r in json.loads(capsys.readouterr().out)}
    assert {"series_phev", "ice_baseline", "microcab_h2ev", "han_agv", "bev"} <= names
    assert main(["vehicles", "show", "series_phev", "--json"]) == 0
    params = json.loads(capsys.readouterr().out)["parameters"]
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
    light = json.loads(capsys.readouterr().out)
    assert main(["simulate", "--vehicle", "series_phev", "--strategy", "battery_only",
                 "--json"]) == 0
    base = json.loads(capsys.readouterr().out)
    assert light["battery_wh_per_km"] < base["battery_wh_per_km"]
    assert main(["vehicles", "show", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "series_phev"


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
