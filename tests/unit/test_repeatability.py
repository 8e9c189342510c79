"""ems.diagnosis.repeatability: alignment of a repeated cycle and the test-retest floor."""

import numpy as np
import pytest

from ems import cycles
from ems.diagnosis.repeatability import align_repeat, retest_floor
from ems.errors import EmsInputError


def test_floor_recovers_the_scatter_of_two_noisy_runs():
    """Two runs = the same response + independent noise of sigma 0.1: the floor is sigma.

    Tolerance 5 %: the sample standard deviation of 20,000 normal samples has a
    relative spread of 1/sqrt(2 n) = 0.5 %.
    """
    rng = np.random.default_rng(3)
    truth = np.sin(np.linspace(0, 60, 20000)) + 1.0
    runs = truth + rng.normal(0.0, 0.1, (2, truth.size))
    floor = retest_floor(runs[0], runs[1])
    assert floor["samples"] == truth.size
    assert floor["floor_rmse"] == pytest.approx(0.1, rel=0.05)
    assert floor["retest_rmse"] == pytest.approx(0.1 * np.sqrt(2), rel=0.05)


def test_align_repeat_finds_the_second_run_after_a_pause():
    v = cycles.load("ECE15").speed_mps
    trace = np.concatenate([v, np.zeros(17), v + 0.05])
    offset, speed_rms = align_repeat(trace, v.size)
    assert offset == v.size + 17
    assert speed_rms == pytest.approx(0.05)


def test_bad_inputs_name_the_parameter():
    with pytest.raises(EmsInputError, match="length"):
        align_repeat(np.ones(10), 8)
    with pytest.raises(EmsInputError, match="align them"):
        retest_floor(np.ones(5), np.ones(6))
    with pytest.raises(EmsInputError, match="fewer than two"):
        retest_floor(np.array([np.nan, 1.0]), np.array([1.0, np.nan]))
