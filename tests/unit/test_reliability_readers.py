"""Issue 15: fuzzing the cycle, vehicle-TOML and measured-data readers.

Whatever the bytes, a reader either returns data without a NaN or an
infinity in it, or raises :class:`~ems.errors.EmsInputError` (naming the
file); never another exception.
"""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from ems.cycles import parse_csv_text, read_qss_mat
from ems.diagnosis.measured import read_measured
from ems.errors import EmsInputError
from ems.presets import preset_data, vehicle_from_dict

FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-5, 400).map(str),
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "abc", "0x10", "1,5", "#", '"',
                     "1e-320", "-0", "3.6e2"]))
HEADERS = st.lists(st.sampled_from(["time_s", "speed_mps", "speed_kmh", "speed_mph", "gear",
                                    "grade_percent", "grade_rad", "phase", "t_s", "v_mps",
                                    "bogus", ""]), min_size=1, max_size=4)


@st.composite
def csv_texts(draw):
    header = draw(HEADERS)
    rows = draw(st.lists(st.lists(CELLS, min_size=len(header) - 1, max_size=len(header) + 1),
                         max_size=12))
    comments = draw(st.lists(st.sampled_from(["# name: x", "#", "# source:", "#:::"]),
                             max_size=2))
    return "\n".join(comments + [",".join(header)] + [",".join(r) for r in rows])


@FUZZ
@given(text=csv_texts())
def test_cycle_reader_accepts_only_finite_cycles(text):
    try:
        c = parse_csv_text(text, source="fuzz.csv")
    except EmsInputError as exc:
        assert "fuzz.csv" in str(exc)
        return
    assert np.all(np.isfinite(c.time_s)) and np.all(np.isfinite(c.speed_mps))
    assert np.all(np.diff(c.time_s) > 0) and np.all(c.speed_mps >= 0) and c.max_speed_mps > 0
    if c.grade_rad is not None:
        assert np.all(np.isfinite(c.grade_rad))


@FUZZ
@given(t=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8),
       v=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8),
       g=st.one_of(st.none(), st.lists(st.one_of(st.floats(-2, 9), st.just(math.nan)), max_size=8)),
       as_text=st.booleans())
def test_mat_reader_accepts_only_finite_cycles(t, v, g, as_text):
    from scipy.io import savemat
    data = {"T_z": np.array(t, float)[:, None], "V_z": np.array(v, float)[:, None]}
    if as_text:
        data["V_z"] = "fast"
    if g is not None:
        data["G_z"] = np.array(g, float)[:, None]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.mat"
        savemat(path, data)
        try:
            c = read_qss_mat(path)
        except EmsInputError as exc:
            assert "fuzz.mat" in str(exc)
            return
    assert np.all(np.isfinite(c.time_s)) and np.all(np.isfinite(c.speed_mps))
    assert np.all(np.diff(c.time_s) > 0)
    if c.gear is not None:
        assert np.all(c.gear >= 0)


VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10 ** 6),
                   st.booleans(), st.text(max_size=5),
                   st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4))
BASE = preset_data("series_phev")
SECTION_KEYS = [(s, k) for s, body in BASE.items() if isinstance(body, dict) and s != "sources"
                for k in body]


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(SECTION_KEYS), VALUES), min_size=1,
                      max_size=3))
def test_vehicle_reader_raises_only_input_errors(edits):
    data = copy.deepcopy(BASE)
    for (section, key), value in edits:
        data[section][key] = value
    try:
        vehicle = vehicle_from_dict(data, source="fuzz.toml")
    except EmsInputError as exc:
        assert "fuzz.toml" in str(exc) or exc.parameter
        return
    assert math.isfinite(vehicle.body.mass_kg) and vehicle.body.mass_kg > 0
    assert all(r > 0 for r in vehicle.transmission.gear_ratios)


@FUZZ
@given(raw=st.binary(max_size=200))
def test_toml_bytes_raise_only_input_errors(raw):
    from ems.presets import load_vehicle
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.toml"
        path.write_bytes(raw)
        try:
            load_vehicle(path)
        except EmsInputError as exc:
            assert "fuzz.toml" in str(exc) or exc.parameter
            return
    raise AssertionError("random bytes made a vehicle")


MEASURED_COLUMNS = ["time_s", "speed_mps", "speed_kmh", "soc", "battery_voltage_v",
                    "battery_current_a", "fc_power_w", "bogus"]


@st.composite
def measured_texts(draw):
    header = draw(st.lists(st.sampled_from(MEASURED_COLUMNS), min_size=1, max_size=5))
    rows = draw(st.lists(st.lists(CELLS, min_size=len(header), max_size=len(header)),
                         max_size=12))
    meta = draw(st.lists(st.sampled_from(["# vehicle: han_agv", "# initial_soc: 2",
                                          "# initial_soc: nan", "# impose: none",
                                          "# sample_time_s: 0"]), max_size=2))
    return "\n".join(meta + [",".join(header)] + [",".join(r) for r in rows])


@FUZZ
@given(text=measured_texts())
def test_measured_reader_accepts_only_finite_time_and_speed(text):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz_measured.csv"
        path.write_text(text)
        try:
            data = read_measured(path)
        except EmsInputError as exc:
            assert "fuzz_measured.csv" in str(exc) or exc.parameter
            return
    assert np.all(np.isfinite(data.time_s)) and np.all(np.isfinite(data.speed_mps))
    for name, values in data.signals.items():
        assert np.all(np.isfinite(values[data.valid[name]])), name
