"""Real data: the camry_2018 preset calibrated on one ANL D3 dynamometer test, judged on the other.

Data: Argonne D3, 2018 Toyota Camry 2.5 L, hot UDDS (61811012) and HWFET twice
(61811013), shipped in ems/data/measured/anl_d3_camry_2018 with their README.
Figures measured on this commit (docs/diagnosis.md, "Real data"):

| calibrated on | judged on | total fuel as given | calibrated | fuel-rate RMSE ratio |
|---|---|---|---|---|
| UDDS | HWFET | +16.2 % | -2.5 % | 0.75 |
| HWFET | UDDS | +11.1 % | -7.0 % | 0.90 |

Tolerances: the issue's 5 % on total fuel; the RMSE gain is asserted at what is
reached (at least 20 % lower, measured 25 %); the issue's "halved" and the
reverse direction are not reached and are strict xfails, so they report when
a better model reaches them.
"""

import numpy as np
import pytest

from ems.diagnosis.calibrate import validation_rows
from ems.diagnosis.conventional import replay_model
from ems.diagnosis.fitting import diagnose
from ems.diagnosis.loggers import read_any
from ems.presets import bundled_data_path, load_vehicle

pytestmark = pytest.mark.validation
UDDS, HWFET = "61811012", "61811013"


def _model(test):
    data = read_any(bundled_data_path(f"measured/anl_d3_camry_2018/{test} Test Data.txt"))
    return replay_model(load_vehicle("camry_2018"), data)


@pytest.fixture(scope="module")
def udds_calibration():
    fitted, held_out = _model(UDDS), _model(HWFET)
    diag = diagnose(fitted)
    return diag, validation_rows([held_out], diag.calibrated_knobs, fitted=False)[0]


@pytest.fixture(scope="module")
def hwfet_calibration():
    fitted, held_out = _model(HWFET), _model(UDDS)
    diag = diagnose(fitted)
    return diag, validation_rows([held_out], diag.calibrated_knobs, fitted=False)[0]


def test_udds_calibration_predicts_hwfet_total_fuel_within_5_percent(udds_calibration):
    diag, hwfet = udds_calibration
    # Real data never comes within the noise floor of a quasi-static model: the fit is
    # applied as a calibration, and the verdict says what is left unexplained (or that
    # engine efficiency and friction cannot be told apart on one urban run).
    assert diag.calibration is not None and diag.outcome in ("explained", "unexplained",
                                                             "indistinguishable")
    assert abs(hwfet["fuel_error_as_given_percent"]) > 5       # the model as given is off
    assert abs(hwfet["fuel_error_calibrated_percent"]) <= 5.0   # issue 13 target


def test_udds_calibration_lowers_the_hwfet_fuel_rate_rmse(udds_calibration):
    _, hwfet = udds_calibration
    assert hwfet["rmse_ratio"] <= 0.8


@pytest.mark.xfail(strict=True, reason="issue 13 target not reached: RMSE ratio 0.75, not 0.5, "
                   "and not reachable by a model of the speed trace: half the as-given RMSE "
                   "lies below the test-retest floor of the file's two HWFET runs (next test)")
def test_udds_calibration_halves_the_hwfet_fuel_rate_rmse(udds_calibration):
    _, hwfet = udds_calibration
    assert hwfet["rmse_ratio"] <= 0.5


@pytest.fixture(scope="module")
def hwfet_retest():
    """The HWFET file drives the cycle twice: the fuel-rate scatter between its two runs."""
    from ems.diagnosis.repeatability import align_repeat, retest_floor
    m = _model(HWFET)
    speed, fuel = np.asarray(m.cycle.speed_mps), np.asarray(m.targets["fuel_rate_gps"])
    length = 765  # HWFET: 765 s at 1 Hz
    offset, speed_rms = align_repeat(speed, length)
    return speed_rms, retest_floor(fuel[:length], fuel[offset:offset + length])


def test_calibrated_hwfet_rmse_is_at_the_test_retest_floor(udds_calibration, hwfet_retest):
    """Why "halved" is out of reach (docs/diagnosis.md, "Real data").

    The two HWFET runs of one file (same car, same day, speed traces within
    0.2 m/s RMS of each other) differ in fuel rate by a retest RMSE r; under
    independent, equal scatter either run lies r/sqrt(2) from the car's mean
    response, which no model of the speed trace is expected to beat. It is an
    estimate, not a strict bound: the model replays each run's own speed, so
    the part of the scatter that follows the 0.14 m/s speed differences is
    open to it. Measured: the floor is
    0.14 g/s, the UDDS-calibrated model's HWFET RMSE 0.14 g/s, and half the
    as-given RMSE 0.09 g/s. Tolerance: the calibrated RMSE within 15 % of the
    floor (the floor itself comes from one pair of runs: with about 765
    correlated samples its own spread is of that order).
    """
    speed_rms, floor = hwfet_retest
    _, hwfet = udds_calibration
    assert speed_rms < 0.2                       # the same trace, driven twice
    assert 0.5 * hwfet["fuel_rate_rmse_as_given_gps"] < 0.8 * floor["floor_rmse"]
    assert hwfet["fuel_rate_rmse_calibrated_gps"] <= 1.15 * floor["floor_rmse"]


def test_warm_up_is_never_named_on_the_hot_tests(udds_calibration, hwfet_calibration):
    for diag, _ in (udds_calibration, hwfet_calibration):
        assert "engine_warmup" not in diag.named


@pytest.mark.xfail(strict=True, reason="issue 13 target not reached in reverse: calibrated on "
                   "the HWFET the UDDS total is -7.0 % (as given +11.1 %): the urban "
                   "deceleration and low-load fuel is not learnt from a highway run")
def test_hwfet_calibration_predicts_udds_total_fuel_within_5_percent(hwfet_calibration):
    _, udds = hwfet_calibration
    assert abs(udds["fuel_error_calibrated_percent"]) <= 5.0
