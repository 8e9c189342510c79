"""Issue 15, second pass: bad input through the Python API gets an EmsInputError.

The CLI cases are in test_reliability_cli.py; these are the library entry
points a notebook user calls directly (DriveCycle, cycles.load,
presets.with_changes, the plot functions and save_figure), each of which
once ended in a numpy/matplotlib traceback or silently changed a value.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ems.cycles import DriveCycle, load, parse_csv_text
from ems.errors import EmsInputError
from ems.presets import load_vehicle, with_changes

T3 = np.array([0.0, 1.0, 2.0])
V3 = np.array([0.0, 1.0, 0.0])


@pytest.mark.parametrize("kwargs, words", [
    ({"speed_mps": np.array(["a", "b", "c"])}, ["speed_mps", "not numbers"]),
    ({"time_s": np.zeros((3, 2)), "speed_mps": np.zeros((3, 2))}, ["time_s", "1-D"]),
    # A fractional gear was truncated (2.5 -> 2) while the file readers refuse it.
    ({"gear": np.array([0, 2.5, 0])}, ["gear 2.5", "whole number"]),
    ({"gear": np.array([0, np.nan, 0])}, ["gear", "whole number"]),
])
def test_drive_cycle_refuses_bad_arrays(kwargs, words):
    args = {"name": "x", "time_s": T3, "speed_mps": V3, **kwargs}
    with pytest.raises(EmsInputError) as info:
        DriveCycle(**args)
    for word in words:
        assert word in str(info.value)


def test_drive_cycle_keeps_whole_gears():
    cycle = DriveCycle(name="x", time_s=T3, speed_mps=V3, gear=np.array([0.0, 2.0, 0.0]))
    assert cycle.gear.tolist() == [0, 2, 0] and cycle.gear.dtype == np.int64


@pytest.mark.parametrize("value", [None, 5, 2.5, ["NEDC"]])
def test_load_names_the_wrong_type(value):
    with pytest.raises(EmsInputError, match="expected a cycle name or file path, got "
                                            + type(value).__name__):
        load(value)


def test_coarse_time_steps_get_a_note():
    text = "time_s,speed_mps\n0,0\n1000,10\n2000,0\n"
    with pytest.warns(UserWarning, match="time steps up to 1000 s"):
        parse_csv_text(text, source="coarse.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_csv_text("time_s,speed_mps\n0,0\n1,1\n2,0\n", source="fine.csv")


def test_absurd_speed_is_named_without_overflow_noise():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "overflow encountered" RuntimeWarning
        with pytest.raises(EmsInputError, match="1e\\+300 m/s, beyond any vehicle"):
            parse_csv_text("time_s,speed_mps\n0,0\n1,1e300\n2,0\n", source="x.csv")


@pytest.fixture(scope="module")
def phev():
    return load_vehicle("series_phev")


@pytest.mark.parametrize("changes, words", [
    # Fields below a section were not checked at all: NaN and negative values ran.
    ({"genset.engine.idle_power_w": float("nan")}, ["idle_power_w", "finite"]),
    ({"genset.engine.idle_power_w": -5.0}, ["idle_power_w", ">= 0"]),
    # String choices of the schema were never applied.
    ({"transmission.gear_rule": "sideways"}, ["gear_rule", "auto, cycle or least_loss"]),
    # A component replaced by something else failed deep in the vehicle (AttributeError).
    ({"battery": 5}, ["battery", "expected a BatteryParams"]),
    ({"nope": 5}, ["'nope' is not a field of the vehicle", "fields: name"]),
    ({"body.": 5}, ["empty name part"]),
    # A field the schema does not name still keeps its kind: a number stays a finite number.
    ({"initial_soc": float("nan")}, ["initial_soc", "not a finite number"]),
    ({"motor.kind": 5}, ["motor.kind", "expected text"]),
    ({"genset.transmission.efficiency": 7}, ["(0, 1]"]),
    ({"battery.soc_min": 0.9, "battery.soc_max": 0.1}, ["soc_min < soc_max"]),
])
def test_with_changes_refuses(phev, changes, words):
    with pytest.raises(EmsInputError) as info:
        with_changes(phev, **changes)
    text = str(info.value)
    for word in words:
        assert word in text, text
    assert "is refused: parameter" not in text  # one reason, not a nested message


def test_with_changes_takes_numpy_scalars(phev):
    # A value from a numpy array (a sweep grid) is the number it holds.
    changed = with_changes(phev, **{"body.mass_kg": np.int64(1600),
                                    "battery.capacity_ah": np.float64(150.0)})
    assert changed.body.mass_kg == 1600 and changed.battery.capacity_ah == 150.0


def _result():
    from ems.simulate import simulate
    return simulate(load_vehicle("series_phev"), load("ECE15"))


@pytest.mark.parametrize("call, words", [
    (lambda r, p: p.plot_cycle(load("ECE15"), ax="x"), ["ax", "expected a matplotlib Axes"]),
    (lambda r, p: p.plot_soc_traces([("a", r.time_s, r.soc)], ax=np.zeros(2)),
     ["ax", "matplotlib Axes"]),
    (lambda r, p: p.plot_result(r, axes=[1, 2, 3, 4]), ["axes", "4 matplotlib Axes"]),
    (lambda r, p: p.plot_result(r, axes="abcd"), ["4 matplotlib Axes"]),
    (lambda r, p: p.plot_dp_comparison(r, r, axes=[None]), ["2 matplotlib Axes"]),
])
def test_plot_functions_refuse_a_bad_ax(call, words):
    pytest.importorskip("matplotlib")
    from ems import plotting
    with pytest.raises(EmsInputError) as info:
        call(_result(), plotting)
    for word in words:
        assert word in str(info.value)


def test_save_figure_checks_its_arguments(tmp_path):
    pytest.importorskip("matplotlib")
    from ems import plotting
    fig = plotting.plot_cycle(load("ECE15"))
    with pytest.raises(EmsInputError, match="expected a matplotlib Figure"):
        plotting.save_figure("fig", tmp_path / "x.png")
    with pytest.raises(EmsInputError, match="does not exist; create it first"):
        plotting.save_figure(fig, tmp_path / "nodir" / "x.png")
    with pytest.raises(EmsInputError, match="is a folder"):
        plotting.save_figure(fig, tmp_path)
    # A raster image past ems.limits.PLOT_PIXELS is refused before drawing; a vector one
    # at the same dpi is not (its cost does not grow with the dpi).
    with pytest.raises(EmsInputError, match="million pixels.*vector format"):
        plotting.save_figure(fig, tmp_path / "huge.png", dpi=2400)
    assert plotting.save_figure(fig, tmp_path / "x.svg", dpi=2400).stat().st_size > 1000
    (tmp_path / "x.svg").unlink()
    assert plotting.save_figure(fig, tmp_path / "x.png").stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"]


def test_atomic_write_errors_name_the_target(tmp_path):
    from ems import io_safety
    target = tmp_path / "missing" / "out.csv"
    with pytest.raises(OSError) as info:
        io_safety.atomic_write_text(target, "x")
    assert info.value.filename == str(target)


def test_set_values_read_as_toml():
    from ems.arguments import parse_set_value
    assert np.isnan(parse_set_value("nan")) and parse_set_value("-inf") == -np.inf
    assert parse_set_value("160") == 160 and parse_set_value("1.5e3") == 1500.0
    assert parse_set_value("[9, 7.5]") == [9, 7.5] and parse_set_value("true") is True
    assert parse_set_value('"auto"') == "auto" and parse_set_value("auto") == "auto"
