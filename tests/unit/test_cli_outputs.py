"""Issue 16, the command line as users meet it: one JSON envelope for every command, a
fast start, --set, the vehicle's own cycle, --dpi and formats, tidy bench files, pipe
tables, progress lines on stderr."""

import io
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from cli_json import ENVELOPE_KEYS, cli_json, cli_results

from ems.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[2]


def test_every_command_is_listed_once_with_its_modules_own_help():
    """The lazily built parser lists every command with the help its module gives."""
    import argparse

    from ems.diagnosis import cli as diagnosis_cli
    from ems.forward import cli as forward_cli
    full = build_parser()
    action = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    assert list(action.choices) == list(COMMANDS)
    assert COMMANDS["compare-forward"][0] == forward_cli.HELP
    assert COMMANDS["diagnose"][0] == diagnosis_cli.HELP_DIAGNOSE
    assert COMMANDS["synth"][0] == diagnosis_cli.HELP_SYNTH
    # Only the named command gets options: "simulate" has --vehicle, "cycles" none yet.
    lazy = build_parser(["simulate", "--json"])
    action = next(a for a in lazy._actions if isinstance(a, argparse._SubParsersAction))
    options = {name: [o for a in p._actions for o in a.option_strings]
               for name, p in action.choices.items()}
    assert "--vehicle" in options["simulate"] and "--plot" not in options["cycles"]


@pytest.mark.parametrize("argv", [["--version"], ["--help"], []], ids=["version", "help", "bare"])
def test_version_and_help_import_no_command(argv):
    """What makes them fast (benchmarks/bench_startup.py times it): no numpy, no command."""
    heavy = ("numpy", "scipy", "numba", "matplotlib", "ems.strategies", "ems.diagnosis",
             "ems.forward", "ems.kpis")
    code = ("import sys\nfrom ems.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n"
            "    pass\nprint('LOADED', [m for m in %r if m in sys.modules])" % (argv, heavy))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout
    assert out.strip().splitlines()[-1] == "LOADED []", out


def _bench_args(tmp_path):
    return ["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--strategies",
            "thermostatic", "--nx", "101", "--nu", "11", "--out", str(tmp_path / "b")]


# (argv, command in the envelope, type of results). diagnose: tests/unit/test_diagnosis.py
# and test_conventional_diagnosis.py read its --json through the same checks (cli_json).
CASES = [
    (["cycles"], "cycles list", list),
    (["cycles", "show", "ECE15"], "cycles show", dict),
    (["vehicles"], "vehicles list", list),
    (["vehicles", "show", "han_agv"], "vehicles show", dict),
    (["strategies"], "strategies list", list),
    (["strategies", "show", "ecms"], "strategies show", dict),
    (["simulate", "--cycle", "ECE15"], "simulate", dict),
    (["dp", "--cycle", "ECE15", "--nx", "101", "--nu", "11"], "dp", dict),
    (["sweep", "--strategy", "soc_band", "--param", "soc_on=0.40,0.42", "--cycles", "ECE15",
      "--out", "{tmp}/s"], "sweep", dict),
    (["compare-forward", "--cycle", "ECE15", "--dt", "0.5", "--no-decompose", "--set",
      "body.mass_kg=1600"], "compare-forward", dict),
    (["synth", "--vehicle", "bev", "--cycle", "ECE15", "-o", "{tmp}/m.csv"], "synth", dict),
    ("bench", "bench", list),
]


@pytest.mark.parametrize("argv, command, kind", CASES,
                         ids=[c[1].replace(" ", "-") for c in CASES])
def test_every_command_prints_one_envelope(argv, command, kind, tmp_path, capsys):
    argv = _bench_args(tmp_path) if argv == "bench" else [a.replace("{tmp}", str(tmp_path))
                                                          for a in argv]
    assert main([*argv, "--json"]) == 0
    captured = capsys.readouterr()
    data = cli_json(captured.out)          # nothing else on stdout: progress is on stderr
    assert set(data) == ENVELOPE_KEYS and data["command"] == command
    from ems import __version__
    assert data["ems_version"] == __version__
    assert isinstance(data["results"], kind)
    # Every option of the command is an input, named as the option (no machinery keys).
    inputs = data["inputs"]
    assert not {"func", "json", "command", "debug"} & set(inputs)
    if "--cycle" in argv or command in ("simulate", "dp"):
        assert inputs["cycle"] == "ECE15"
    if "--set" in argv:
        assert inputs["set"] == {"body.mass_kg": 1600}


def test_set_changes_the_vehicle_as_a_file_would(capsys):
    argv = ["simulate", "--cycle", "ECE15", "--strategy", "battery_only", "--json"]
    assert main(argv) == 0
    base = cli_results(capsys.readouterr().out)
    assert main([*argv, "--set", "body.mass_kg=2000"]) == 0
    heavy = cli_json(capsys.readouterr().out)
    # 500 kg more to accelerate and roll: more battery energy per km (regen recovers part).
    assert heavy["results"]["battery_wh_per_km"] > base["battery_wh_per_km"]
    assert heavy["inputs"]["set"] == {"body.mass_kg": 2000}
    # An unknown field lists the valid ones; a value out of range is refused as in a TOML.
    assert main(["simulate", "--set", "battery.capacty_ah=160"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'capacity_ah'" in err and "soc_min" in err
    assert main(["simulate", "--set", "battery.capacity_ah=-5"]) == 2
    assert "must be > 0" in capsys.readouterr().err
    assert main(["dp", "--set", "bodyy.mass_kg=1"]) == 2
    assert "sections: body" in capsys.readouterr().err


def test_the_default_cycle_follows_the_vehicle(capsys):
    from ems.arguments import FALLBACK_CYCLE, default_cycle
    assert main(["simulate", "--vehicle", "han_agv", "--json"]) == 0
    data = cli_json(capsys.readouterr().out)
    assert data["inputs"]["cycle"] == "AGV" and data["results"]["cycle"] == "AGV"
    assert data["results"]["feasible"] is True
    assert default_cycle("microcab_h2ev") == "8xUDC"
    assert default_cycle("bev") == FALLBACK_CYCLE  # no key in its file


def _png_width(path):
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">I", head[16:20])[0]


def test_dpi_and_formats(tmp_path, capsys):
    for dpi in (60, 120):
        assert main(["cycles", "show", "ECE15", "--plot", str(tmp_path / f"c{dpi}.png"),
                     "--dpi", str(dpi)]) == 0
    # Same figure, twice the dots per inch: twice the pixels (bbox "tight": +-2 px).
    assert abs(_png_width(tmp_path / "c120.png") - 2 * _png_width(tmp_path / "c60.png")) <= 4
    assert main(["cycles", "show", "ECE15", "--plot", str(tmp_path / "c.svg")]) == 0
    assert "<svg" in (tmp_path / "c.svg").read_text()
    capsys.readouterr()
    assert main(["cycles", "show", "ECE15", "--plot", str(tmp_path / "c.png"), "--dpi",
                 "0"]) == 2
    assert "--dpi" in capsys.readouterr().err


def test_every_plot_suffix_is_a_matplotlib_format():
    from matplotlib.figure import Figure

    from ems.io_safety import PLOT_SUFFIXES
    formats = Figure().canvas.get_supported_filetypes()
    assert all(s.lstrip(".") in formats for s in PLOT_SUFFIXES)


def test_markdown_table_is_a_pipe_table():
    from ems.tables import format_markdown_table
    text = format_markdown_table(
        [{"a": 1.5, "b": "x|y"}, {"a": None, "b": "z"}],
        (("a", "mass [kg]", "{:.2f}"), ("b", "name", "{}")))
    lines = text.splitlines()
    assert lines[0] == "| mass [kg] | name |"
    assert lines[1] == "|---:|---|"             # numbers right-aligned
    assert lines[2] == "| 1.50 | x\\|y |"        # a pipe in a cell is escaped
    assert lines[3] == "|  | z |"                 # missing: empty, never "-"


def test_one_number_of_decimals_per_column():
    from ems.tables import decimals_for
    assert decimals_for([0.35, 0.4, 0.45]) == 2
    assert decimals_for([1.0, 2.0]) == 0
    assert decimals_for([0.35, 0.5066666666]) == 4  # capped: not 0.506667 beside 0.35


def test_progress_lines_are_whole_with_an_eta():
    from ems.progress import Progress
    buf = io.StringIO()
    p = Progress(3, "runs", stream=buf)
    p.start("first")
    p.advance()
    p.advance("second")
    p.advance("third")
    lines = buf.getvalue().split("\n")
    assert lines[-1] == ""                       # ends with a newline: nothing glued on
    lines = lines[:-1]
    assert lines[0].startswith("[1/3] first ...")
    assert lines[1].startswith("[1/3 runs] first done") and "ETA" in lines[1]
    assert lines[-1].startswith("[3/3 runs] third done") and "ETA 0:00" in lines[-1]
    # A minimum interval skips lines in between, never the last one.
    buf = io.StringIO()
    p = Progress(100, "runs", stream=buf, min_interval_s=3600)
    for _ in range(100):
        p.advance()
    assert len(buf.getvalue().splitlines()) == 2  # the first and the last
    quiet = io.StringIO()
    p = Progress(2, stream=quiet, enabled=False)
    p.advance()
    assert quiet.getvalue() == ""


def test_bench_progress_and_sweep_best_line(tmp_path, capsys):
    assert main(_bench_args(tmp_path)) == 0
    err = capsys.readouterr().err
    assert "[1/1] series_phev on ECE15 ..." in err
    assert "[1/1 pairs] series_phev on ECE15 done" in err
    assert main(["sweep", "--strategy", "soc_band", "--param", "soc_on=0.35:0.45:3",
                 "--param", "battery.capacity_ah=120,160", "--cycles", "ECE15", "--out",
                 str(tmp_path / "s")]) == 0
    captured = capsys.readouterr()
    assert "[6/6 runs] done" in captured.err
    best = next(line for line in captured.out.splitlines() if line.startswith("best"))
    # The best set with units, the objective's value with its unit; not a raw dict.
    assert "battery.capacity_ah = 1" in best and " Ah" in best and "L/100km" in best
    assert "{" not in best
    header = captured.out.splitlines()[0]
    assert "battery.capacity_ah [Ah]" in header and "soc_on [-]" in header


def _kmh_trace():
    """HWFET speeds [km/h] and times [s]: read as m/s, its 96 km/h peak is beyond any car."""
    from ems import cycles
    c = cycles.load("HWFET")
    return c.time_s, c.speed_mps * 3.6, c.distance_m


def test_speed_unit_reads_a_kmh_mat_and_overrides_a_csv_column(tmp_path, capsys):
    from scipy.io import savemat
    t, kmh, distance_m = _kmh_trace()
    mat = tmp_path / "hwfet_kmh.mat"
    savemat(mat, {"T_z": t.reshape(-1, 1), "V_z": kmh.reshape(-1, 1)})
    # Without the unit: refused, and the message says what works for a .mat (no column).
    assert main(["cycles", "show", str(mat)]) == 2
    err = capsys.readouterr().err
    assert "--speed-unit kmh" in err and "Name the column" not in err
    assert main(["cycles", "show", str(mat), "--speed-unit", "kmh", "--json"]) == 0
    info = cli_results(capsys.readouterr().out)
    assert info["distance_km"] == pytest.approx(distance_m / 1000, rel=1e-12)
    # A CSV whose column says m/s but holds km/h: --speed-unit replaces the column's unit.
    csv = tmp_path / "hwfet.csv"
    csv.write_text("time_s,speed_mps\n" + "".join(f"{a:g},{b:.10g}\n" for a, b in zip(t, kmh)))
    assert main(["simulate", "--cycle", str(csv)]) == 2
    assert "look like km/h" in capsys.readouterr().err
    assert main(["simulate", "--cycle", str(csv), "--speed-unit", "kmh", "--json"]) == 0
    run = cli_results(capsys.readouterr().out)
    assert run["distance_km"] == pytest.approx(distance_m / 1000, rel=1e-9)
    # A wrong unit is still caught by the plausibility check, in the unit given.
    assert main(["cycles", "show", str(mat), "--speed-unit", "mps"]) == 2
    assert main(["cycles", "show", "NEDC", "--speed-unit", "kmh"]) == 2
    assert "bundled cycles carry their unit" in capsys.readouterr().err


def test_compare_forward_says_each_run_as_it_starts(capsys):
    assert main(["compare-forward", "--cycle", "ECE15", "--dt", "0.5", "--no-decompose"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("[1/2] quasi-static run ...")
    assert any(line.startswith("[2/2] forward run ...") for line in err)
    assert err[-1].startswith("[2/2 runs] forward run done")


def test_simulate_writes_the_time_series_as_parquet_like_the_csv(tmp_path, capsys):
    pq = pytest.importorskip("pyarrow.parquet")
    import csv
    assert main(["simulate", "--cycle", "ECE15", "--csv", str(tmp_path / "ts.csv"),
                 "--parquet", str(tmp_path / "ts")]) == 0
    assert f"time series written to {tmp_path / 'ts.parquet'}" in capsys.readouterr().out
    table = pq.read_table(tmp_path / "ts.parquet").to_pydict()
    with (tmp_path / "ts.csv").open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    assert len(table["time_s"]) == len(rows)
    assert table["time_s"] == pytest.approx([float(r["time_s"]) for r in rows], rel=1e-9)
    assert table["soc"] == pytest.approx([float(r["soc"]) for r in rows], rel=1e-9)
    assert table["battery_power_w"] == pytest.approx(
        [float(r["battery_power_w"]) for r in rows], rel=1e-9, abs=1e-6)


def test_weighted_eta_counts_the_work_left():
    """Items of unequal cost (DP grids): the ETA scales by the weight left, not the count."""
    from ems.progress import Progress
    p = Progress(3, weights=[1.0, 1.0, 8.0], stream=io.StringIO())
    p.t0 -= 2.0                      # two seconds spent on ...
    p.done = 2                       # ... the first two items (weight 2)
    assert p.eta_s() == pytest.approx(8.0, rel=0.01)    # 8 units left at 1 s per unit
    plain = Progress(3, stream=io.StringIO())
    plain.t0 -= 2.0
    plain.done = 2
    assert plain.eta_s() == pytest.approx(1.0, rel=0.01)
