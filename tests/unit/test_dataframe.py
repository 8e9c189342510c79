"""DataFrames of results and rows, Parquet, and the short reprs."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ems.simulate import simulate

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def result():
    return simulate("series_phev", "ECE15", "thermostatic")


def test_interval_end_table_has_one_row_per_step_and_equal_columns(result):
    df = result.to_dataframe()
    n = result.time_s.size
    assert len(df) == n - 1 and df.index.name == "time_s"
    np.testing.assert_array_equal(df.index.to_numpy(), result.time_s[1:])
    for name, values in result.signals.items():
        np.testing.assert_array_equal(df[name].to_numpy(), values)
    # States after each step: SOC at the end of the interval.
    np.testing.assert_array_equal(df["soc"].to_numpy(), result.soc[1:])
    assert df.attrs["initial_state"]["soc"] == result.soc[0]
    assert df.attrs["kpis"]["fuel_l_per_100km"] == result.kpis["fuel_l_per_100km"]
    assert df["feasible"].all() and (df["code"] == 0).all()


def test_samples_table_puts_interval_values_at_their_end_time(result):
    df = result.to_dataframe(time_base="samples")
    assert len(df) == result.time_s.size
    np.testing.assert_array_equal(df["soc"].to_numpy(), result.soc)
    assert np.isnan(df["battery_power_w"].iloc[0])
    np.testing.assert_array_equal(df["battery_power_w"].to_numpy()[1:],
                                  result.signals["battery_power_w"])
    assert df["code"].isna().iloc[0] and (df["code"].iloc[1:] == 0).all()


def test_unknown_time_base_is_refused(result):
    from ems.errors import EmsInputError
    with pytest.raises(EmsInputError, match="time_base"):
        result.to_dataframe("middle")


def test_parquet_round_trip_keeps_columns_and_kpis(tmp_path, result):
    pq = pytest.importorskip("pyarrow.parquet")
    path = result.to_parquet(tmp_path / "run.parquet")
    back = pd.read_parquet(path)
    pd.testing.assert_frame_equal(back, result.to_dataframe(), check_freq=False)
    meta = json.loads(pq.read_schema(path).metadata[b"ems"])
    assert meta["vehicle"] == "series_phev" and meta["time_base"] == "interval_end"
    assert meta["kpis"]["final_soc"] == pytest.approx(result.kpis["final_soc"])


def test_rows_as_dataframe_are_tidy_numbers():
    from ems.dataframes import rows_to_dataframe
    rows = [{"vehicle": "series_phev", "cycle": "NEDC", "strategy": "ecms", "consumption": 4.6,
             "unit": "L/100km", "apu_starts": 3, "gap_percent": 0.1, "_soc": [0.5, 0.4]},
            {"vehicle": "series_phev", "cycle": "NEDC", "strategy": "thermostatic",
             "consumption": 3.3, "unit": "L/100km", "apu_starts": "-", "gap_percent": None}]
    df = rows_to_dataframe(rows)
    assert list(df["strategy"]) == ["ecms", "thermostatic"]
    assert "fuel_l_per_100km" in df and "unit" not in df and "_soc" not in df
    assert df["apu_starts"].dtype.kind == "f" and np.isnan(df["apu_starts"].iloc[1])
    assert df["gap_percent"].dtype.kind == "f"
    raw = rows_to_dataframe(rows, unit_names=False)
    assert list(raw["unit"]) == ["L/100km", "L/100km"]


def test_sweep_rows_as_dataframe():
    from ems.dataframes import to_dataframe
    from ems.sweep import run_sweep
    rows = run_sweep("series_phev", "soc_band", {"soc_on": [0.40, 0.44]}, ["ECE15"],
                     progress=False)
    df = to_dataframe(rows)
    assert len(df) == 2 and list(df["soc_on"]) == [0.40, 0.44]
    assert df["fuel_corrected_l_per_100km"].dtype.kind == "f"


def test_pandas_is_imported_only_when_called():
    code = ("import sys\nimport ems.simulate, ems.dataframes, ems.plotting, ems.interop.fastsim\n"
            # (numba itself imports yaml when present, so yaml is not checked here.)
            "bad = [m for m in ('pandas', 'pyarrow', 'matplotlib') if m in sys.modules]\n"
            "assert not bad, bad\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("name", ["series_phev", "ice_baseline", "microcab_h2ev", "han_agv", "bev"])
def test_vehicle_repr_is_short_and_names_the_parts(name):
    from ems.presets import load_vehicle
    v = load_vehicle(name)
    text = repr(v)
    assert text.startswith(f"Vehicle('{name}', kind='{v.kind}'") and len(text) < 200
    assert "kg" in text


def test_result_and_strategy_reprs(result):
    from ems.strategies import REGISTRY, get_strategy
    text = repr(result)
    assert text.startswith("Result(series_phev on ECE15, strategy='thermostatic'")
    assert "L/100km" in text and "feasible" in text and len(text) < 200
    assert repr(get_strategy("ecms", equivalence_factor=3.2)) == "ECMS(equivalence_factor=3.2)"
    assert repr(get_strategy("aecms")) == "AdaptiveECMS()"
    for name in REGISTRY:
        assert "object at" not in repr(get_strategy(name)), name
