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
