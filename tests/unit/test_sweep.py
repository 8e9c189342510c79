"""Sweeps: grid parsing, component variants, and identical tables locally and on Dask."""


import pytest

from cli_json import cli_results
from ems.cli import main
from ems.errors import EmsInputError
from ems.sweep import parse_values, run_sweep


def test_parse_values():
    assert parse_values("0.3:0.6:4", "x") == pytest.approx([0.3, 0.4, 0.5, 0.6])
    assert parse_values("1,2,5", "x") == [1.0, 2.0, 5.0]
    with pytest.raises(EmsInputError, match="lo:hi:n"):
        parse_values("0.3:0.6", "x")


def test_component_sizes_are_sweepable_and_checked():
    rows = run_sweep("series_phev", "battery_only", {"battery.capacity_ah": [100.0, 200.0]},
                     ["ECE15"], progress=False)
    assert [r["battery.capacity_ah"] for r in rows] == [100.0, 200.0]
    # Same charge drawn from a bigger battery: a smaller SOC drop.
    assert rows[1]["final_soc"] > rows[0]["final_soc"]
    with pytest.raises(EmsInputError, match="did you mean 'battery.capacity_ah'"):
        run_sweep("series_phev", "soc_band", {"battery.capacity_a": [1.0]}, ["ECE15"],
                  progress=False)


def test_local_parallel_and_dask_runs_give_identical_tables():
    params = {"soc_on": [0.40, 0.44], "soc_off": [0.46, 0.5]}
    serial = run_sweep("series_phev", "soc_band", params, ["ECE15", "EUDC"], progress=False)
    local = run_sweep("series_phev", "soc_band", params, ["ECE15", "EUDC"], jobs=2,
                      progress=False)
    pytest.importorskip("distributed")
    dask = run_sweep("series_phev", "soc_band", params, ["ECE15", "EUDC"], dask_workers=2,
                     progress=False)
    assert serial == local == dask
    assert len(serial) == 8


def test_sweep_cli_writes_table_and_heatmap(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "--strategy", "soc_band", "--param", "soc_on=0.40:0.44:2",
                 "--param", "soc_off=0.46,0.5", "--cycles", "ECE15", "--out", str(out),
                 "--json"]) == 0
    data = cli_results(capsys.readouterr().out)
    assert len(data["rows"]) == 4 and set(data["best"]) >= {"soc_on", "soc_off"}
    assert {"fuel_l_per_100km", "fuel_corrected_l_per_100km"} <= set(data["rows"][0])
    assert (out / "sweep.csv").exists() and (out / "heatmap.png").stat().st_size > 5000


def test_parquet_table_equals_the_csv_rows(tmp_path):
    """The Parquet file (pyarrow, in the test extra) holds the same tidy rows as the CSV."""
    pq = pytest.importorskip("pyarrow.parquet")
    from ems.sweep import write_sweep
    params = {"soc_on": [0.40, 0.44]}
    rows = run_sweep("series_phev", "soc_band", params, ["ECE15"], progress=False)
    written = write_sweep(rows, tmp_path, params)
    assert tmp_path / "sweep.parquet" in written
    table = pq.read_table(tmp_path / "sweep.parquet").to_pylist()
    assert [r["soc_on"] for r in table] == [0.40, 0.44]
    # Unit-named consumption fields, as in the CSV and --json.
    assert [r["fuel_l_per_100km"] for r in table] == [r["consumption"] for r in rows]
    assert "unit" not in table[0] and "consumption" not in table[0]
