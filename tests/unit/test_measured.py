"""The measured-data reader: format, errors, and every data-quality rule."""

import numpy as np
import pytest

from ems.diagnosis.measured import parse_measured_text, read_measured, write_measured
from ems.errors import EmsInputError


def _csv(rows, header="time_s,speed_mps,battery_voltage_v", meta=""):
    return meta + header + "\n" + "\n".join(",".join(str(c) for c in r) for r in rows) + "\n"


def _ramp(n=200, dt=1.0):
    return [(k * dt, 1.0 + 0.01 * k, 80.0 + 0.01 * k) for k in range(n)]


def _kinds(data):
    return {i.kind for i in data.issues}


def test_clean_file_units_and_meta():
    text = _csv([(0, 0, 80), (1, 3.6, 80.5), (2, 7.2, 81)], "time_s,speed_kmh,battery_voltage_v",
                "# vehicle: han_agv\n# initial_soc: 0.7\n")
    data = parse_measured_text(text)
    assert np.allclose(data.speed_mps, [0, 1, 2])
    assert data.meta == {"vehicle": "han_agv", "initial_soc": "0.7"}
    assert data.compared == ["battery_voltage_v"] and data.issues == []


@pytest.mark.parametrize("text, where", [
    ("speed_mps,soc\n0,0.5\n1,0.5\n2,0.5\n", "missing column 'time_s'"),
    ("time_s,soc\n0,0.5\n1,0.5\n2,0.5\n", "exactly one speed column"),
    ("time_s,speed_mps\n0,0\nx,1\n2,1\n", "line 3, column 'time_s'"),
    ("time_s,speed_mps\n0,0\n1,-2\n2,1\n", "line 3, column 'speed_mps': negative speed"),
    ("time_s,speed_mps\n0,0\n1,1\n", "needs at least three"),
    ("# vehicel: han_agv\ntime_s,speed_mps\n0,0\n1,1\n2,1\n", "did you mean 'vehicle'"),
    ("# impose: fc_power_w\ntime_s,speed_mps\n0,0\n1,1\n2,1\n", "impose names column"),
])
def test_errors_name_where(text, where):
    with pytest.raises(EmsInputError) as info:
        parse_measured_text(text, source="run.csv")
    assert where in str(info.value) and "run.csv" in str(info.value)


def test_unsorted_and_duplicates_reported_not_averaged():
    rows = [(0, 1, 80), (2, 1, 82), (1, 1, 81), (3, 1, 83), (3, 1, 83), (4, 1, 84), (4, 1, 99),
            (5, 1, 85)]
    data = parse_measured_text(_csv(rows))
    assert {"unsorted", "duplicate"} <= _kinds(data)
    dup = next(i for i in data.issues if i.kind == "duplicate")
    assert "first row kept" in dup.message and "not averaged" in dup.message
    assert np.allclose(data.signals["battery_voltage_v"], [80, 81, 82, 83, 84, 85])


def test_gap_is_masked_and_speed_interpolated():
    rows = [r for r in _ramp(100) if not 40 < r[0] < 60]
    data = parse_measured_text(_csv(rows))
    gap = next(i for i in data.issues if i.kind == "gap")
    assert gap.count == 19 and "masked" in gap.message
    inside = (data.time_s > 40) & (data.time_s < 60)
    assert not data.valid["battery_voltage_v"][inside].any()
    assert data.valid["battery_voltage_v"][~inside].all()
    assert np.allclose(data.speed_mps[inside], 1.0 + 0.01 * data.time_s[inside])


def test_jitter_is_resampled_onto_the_nominal_grid():
    rng = np.random.default_rng(0)
    times = [k + rng.uniform(-0.1, 0.1) if k else 0.0 for k in range(100)]
    rows = [(t, 1.0, 80.0 + 0.5 * t) for t in times]
    data = parse_measured_text(_csv(rows))
    assert "irregular" in _kinds(data) and data.sample_time_s == 1.0
    assert np.allclose(np.diff(data.time_s), 1.0)
    # A linear signal survives linear resampling.
    assert np.allclose(data.signals["battery_voltage_v"], 80 + 0.5 * data.time_s, atol=1e-9)


def test_broken_stuck_out_of_range_and_non_numeric_sensors():
    n = 300
    rows = []
    for k in range(n):
        volt = 80 + np.sin(k / 7.0) if not 100 <= k < 180 else 81.234   # stuck for 80 s
        soc = 0.5 - 1e-4 * k if k != 50 else 1.7                         # out of range
        cur = "ERR" if k == 10 else f"{10 * np.cos(k / 5.0):.3f}"         # one text cell
        temp = "" if k % 3 else "25.0"                                    # 2/3 missing: broken
        rows.append((k, 1.0, volt, soc, cur, temp))
    data = parse_measured_text(_csv(rows, "time_s,speed_mps,battery_voltage_v,soc,"
                                          "battery_current_a,battery_temp_c"))
    kinds = _kinds(data)
    assert {"stuck", "out_of_range", "non_numeric", "broken_sensor", "missing"} <= kinds
    assert not data.valid["battery_voltage_v"][100:180].any()
    assert data.valid["battery_voltage_v"][:99].all()
    assert not data.valid["soc"][50] and data.valid["soc"][49]
    assert not data.valid["battery_current_a"][10]
    assert "battery_temp_c" not in data.compared


def test_spike_in_a_slow_signal_is_masked():
    rows = [(k, 1.0, 80.0, 0.6 - 1e-4 * k) for k in range(100)]
    rows[40] = (40, 1.0, 80.0, 0.2)
    data = parse_measured_text(_csv(rows, "time_s,speed_mps,battery_voltage_v,soc"))
    assert "spike" in _kinds(data) and not data.valid["soc"][40] and data.valid["soc"][39]


def test_unknown_column_ignored_with_a_suggestion():
    data = parse_measured_text(_csv([(0, 0, 80, 1), (1, 1, 80, 1), (2, 1, 80, 1)],
                                    "time_s,speed_mps,battery_voltage_v,battery_curent_a"))
    issue = next(i for i in data.issues if i.kind == "ignored_column")
    assert "battery_current_a" in issue.message


def test_write_read_round_trip_and_sidecar(tmp_path):
    t = np.arange(50.0)
    sig = {"battery_voltage_v": 80 + 0.1 * t, "soc": 0.5 - 1e-4 * t}
    path = write_measured(tmp_path / "run.csv", t, np.full(50, 2.0), sig,
                          {"initial_soc": "0.5"}, precision={"soc": 4})
    (tmp_path / "run.toml").write_text('vehicle = "bev.toml"\ninitial_soc = "0.9"\n')
    data = read_measured(path)
    assert np.allclose(data.signals["battery_voltage_v"], sig["battery_voltage_v"])
    assert np.allclose(data.signals["soc"], np.round(sig["soc"], 4))
    # Header lines win over the sidecar; a relative vehicle TOML is relative to the CSV.
    assert data.meta["initial_soc"] == "0.5"
    assert data.meta["vehicle"] == str((tmp_path / "bev.toml").resolve())


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(EmsInputError, match="file not found"):
        read_measured(tmp_path / "nope.csv")


def test_spike_rule_at_ten_robust_deviations():
    """The documented rule: more than 10 robust standard deviations from the running median.

    A battery temperature (a slow signal, spike-checked) with Gaussian noise
    of 0.1 K (robust estimate from the sample differences, about 0.1 K): an
    outlier of 15 deviations is masked, one of 5 is kept as data, and no
    noise sample is masked (P(|z| > 10) ~ 1e-23).
    """
    rng = np.random.default_rng(7)
    temp = 25.0 + 0.1 * rng.standard_normal(300)
    temp[100] += 1.5
    temp[200] += 0.5
    rows = [(k, 1.0, 80.0 + 0.01 * k, c) for k, c in enumerate(temp)]
    data = parse_measured_text(_csv(rows, "time_s,speed_mps,battery_voltage_v,battery_temp_c"))
    valid = data.valid["battery_temp_c"]
    assert not valid[100]
    assert valid[200] and valid.sum() == 299
