"""Property: the readers return a valid object or raise EmsInputError, nothing else.

Generated inputs: near-valid measured-data CSVs with cells replaced by
junk, QSS ``.mat`` cycles with arbitrary arrays, vehicle TOML files with
one value of a preset replaced by an arbitrary TOML value. (The CSV cycle
reader has its own property test in test_cycle_io.py; reader fuzzing of
byte-level corruption belongs to the reliability suite.)
"""

from __future__ import annotations

import copy
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.io import savemat

from ems import presets
from ems.cycles import read_qss_mat
from ems.diagnosis.measured import parse_measured_text
from ems.errors import EmsInputError

SETTINGS = settings(max_examples=100, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

junk_cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                      st.integers(-10**6, 10**6).map(str),
                      st.text(alphabet=string.printable, max_size=5), st.just(""))
header = st.lists(st.sampled_from(["time_s", "speed_mps", "speed_kmh", "battery_voltage_v",
                                   "battery_current_a", "soc", "fc_power_w", "x_y", "", "time_s"]),
                  min_size=0, max_size=5)
meta_line = st.sampled_from(["", "# vehicle = bev\n", "# sample_time_s = 1\n",
                             "# sample_time_s = -3\n", "# vehicel = bev\n", "# = \n"])


@SETTINGS
@given(meta=meta_line, head=header,
       rows=st.lists(st.lists(junk_cell, min_size=0, max_size=6), max_size=12))
def test_measured_text_never_raises_anything_else(meta, head, rows):
    text = meta + ",".join(head) + "\n" + "\n".join(",".join(r) for r in rows)
    try:
        data = parse_measured_text(text, source="gen.csv")
    except EmsInputError as exc:
        assert "gen.csv" in str(exc)
        return
    assert data.n_samples >= 2 and np.all(np.diff(data.time_s) > 0)


@settings(SETTINGS, max_examples=60)
@given(n=st.integers(2, 40), speed=st.floats(-30, 300), scale=st.floats(-1, 40),
       noise=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3),
       drop=st.sampled_from([None, "T_z", "V_z"]), shape=st.sampled_from(["col", "row", "2d"]))
def test_mat_cycles_never_raise_anything_else(tmp_path_factory, n, speed, scale, noise, drop,
                                              shape):
    t = np.arange(float(n))
    v = np.abs(np.sin(t / 5.0)) * speed * (scale if scale else 1.0)
    v[:len(noise)] = noise[:n]
    data = {"T_z": t, "V_z": v}
    if shape == "col":
        data = {k: a[:, None] for k, a in data.items()}
    elif shape == "2d":
        data["V_z"] = np.tile(v, (2, 1))
    if drop:
        data.pop(drop)
    path = tmp_path_factory.mktemp("mat") / "gen.mat"
    savemat(path, data)
    try:
        cycle = read_qss_mat(path)
    except EmsInputError as exc:
        assert "gen.mat" in str(exc)
        return
    assert np.all(cycle.speed_mps >= 0) and np.all(np.isfinite(cycle.speed_mps))
    assert np.all(np.diff(cycle.time_s) > 0)


def test_mat_negative_speed_is_named_with_the_file(tmp_path):
    """The reader rejects it itself, with the file and the variable (not a later check)."""
    path = tmp_path / "neg.mat"
    savemat(path, {"T_z": np.arange(5.0), "V_z": np.array([0.0, 1.0, -1.0, 1.0, 0.0])})
    with pytest.raises(EmsInputError) as info:
        read_qss_mat(path)
    assert "neg.mat" in str(info.value) and "V_z" in str(info.value)


toml_value = st.one_of(st.booleans(), st.integers(-10**6, 10**6),
                       st.floats(allow_nan=True, allow_infinity=True),
                       st.text(max_size=8), st.lists(st.floats(-1e3, 1e3), max_size=3))
PRESET = presets.preset_data("series_phev")
KEYS = [(section, key) for section, table in PRESET.items() if isinstance(table, dict)
        and section != "sources" for key in table]


@SETTINGS
@given(where=st.sampled_from(KEYS), value=toml_value)
def test_vehicle_toml_never_raises_anything_else(where, value):
    data = copy.deepcopy(PRESET)
    data[where[0]][where[1]] = value
    try:
        presets.vehicle_from_dict(data, source="gen.toml")
    except EmsInputError as exc:
        assert "gen.toml" in str(exc) or exc.parameter
