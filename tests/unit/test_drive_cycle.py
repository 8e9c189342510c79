import numpy as np
import pytest

from ems import cycles
from ems.cycles import DriveCycle, concatenate
from ems.errors import EmsInputError


def trapezoid():
    t = np.arange(0.0, 11.0)
    v = np.array([0, 1, 2, 3, 3, 3, 3, 2, 1, 0, 0], float)
    return DriveCycle("trap", t, v)


def test_derived_signals_of_a_trapezoid():
    c = trapezoid()
    assert c.duration_s == 10.0
    # Trapezoid rule on a piecewise-linear trace is exact: 1.5 + 9 + 4.5 + 0 m.
    assert c.distance_m == pytest.approx(0.5 * 3 * 3 + 3 * 3 + 0.5 * 3 * 3)
    assert c.mean_speed_mps == pytest.approx(c.distance_m / 10.0)
    np.testing.assert_allclose(c.acceleration_mps2("backward")[:5], [0, 1, 1, 1, 0])
    np.testing.assert_allclose(c.acceleration_mps2("forward")[:4], [1, 1, 1, 0])
    np.testing.assert_allclose(c.acceleration_mps2("central")[1:3], [1, 1])
    with pytest.raises(EmsInputError, match="scheme"):
        c.acceleration_mps2("upwind")


def test_cycle_is_immutable():
    c = trapezoid()
    with pytest.raises(ValueError):
        c.speed_mps[0] = 5.0
    with pytest.raises(AttributeError):
        c.name = "other"


@pytest.mark.parametrize("bad", [
    dict(time_s=[0, 1, 1], speed_mps=[0, 1, 0]),
    dict(time_s=[0, 1, 2], speed_mps=[0, -1, 0]),
    dict(time_s=[0, 1, 2], speed_mps=[0, np.nan, 0]),
    dict(time_s=[0, 1, 2], speed_mps=[0, 1]),
    dict(time_s=[0], speed_mps=[0]),
])
def test_invalid_traces_are_rejected(bad):
    with pytest.raises(EmsInputError):
        DriveCycle("bad", **bad)


def test_concatenation_joins_at_standstill_and_keeps_durations():
    c = trapezoid()
    twice = concatenate([c, c.with_name("again")])
    assert twice.duration_s == 20.0
    assert twice.n_samples == 2 * c.n_samples - 1
    assert twice.distance_m == pytest.approx(2 * c.distance_m)
    assert [p[0] for p in twice.phases()] == ["trap", "again"]
    assert twice.phases()[1][1] == 10.0


def test_concatenation_without_common_speed_adds_one_step():
    moving = DriveCycle("m", [0.0, 1.0], [2.0, 2.0])
    faster = DriveCycle("f", [0.0, 1.0], [3.0, 3.0])
    joined = concatenate([moving, faster])
    np.testing.assert_allclose(joined.time_s, [0, 1, 2, 3])


def test_repeat_and_repeat_until():
    c = trapezoid()
    assert c.repeat(3).duration_s == 30.0
    assert c.repeat(3).name == "3xtrap"
    cut = c.repeat_until(25.0)
    assert cut.duration_s == 25.0
    with pytest.raises(EmsInputError):
        c.repeat(0)


def test_slice_and_resample():
    c = trapezoid()
    part = c.slice(2.0, 6.0)
    assert part.time_s[0] == 0.0 and part.duration_s == 4.0
    np.testing.assert_allclose(part.speed_mps, [2, 3, 3, 3, 3])
    fine = c.resample(0.25)
    assert fine.n_samples == 41
    # Linear interpolation of a piecewise-linear trace keeps its distance.
    assert fine.distance_m == pytest.approx(c.distance_m)
    coarse = c.resample(2.0)
    np.testing.assert_allclose(coarse.time_s, np.arange(0, 11, 2.0))
    with pytest.raises(EmsInputError):
        c.slice(20, 30)
    with pytest.raises(EmsInputError):
        c.resample(-1)


def test_resample_holds_gear_and_phase():
    c = cycles.load("NEDC")
    fine = c.resample(0.5)
    assert fine.gear is not None and set(np.unique(fine.gear)) == set(np.unique(c.gear))
    assert [p[0] for p in fine.phases()] == [p[0] for p in c.phases()]


def test_agv_repeated_for_18_hours():
    day = cycles.load("AGV").repeat_until(18 * 3600.0)
    assert day.duration_s == pytest.approx(18 * 3600.0)
    # Seed 000 section 1: "operate uninterruptedly for 18 hours, covering over 300 km".
    assert day.distance_m > 300e3


def test_load_aliases_and_repetition():
    assert cycles.load("udc").name == "ECE15"
    assert cycles.load("FTP-Highway").name == "HWFET"
    assert cycles.canonical_name("wltc") == "WLTC3b"
    eight = cycles.load("8xUDC")
    assert eight.duration_s == pytest.approx(8 * 195.0)
    with pytest.raises(EmsInputError, match="Did you mean 'NEDC'"):
        cycles.load("NEDCC")
