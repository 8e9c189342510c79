"""Test-retest repeatability: how close any model of the speed trace can come to a signal.

A dynamometer test that drives the same cycle twice (the ANL D3 HWFET files
hold two back-to-back runs) measures the signal's own scatter: the same car,
the same speed trace, two different fuel-rate traces. If each run is the
car's mean response plus independent scatter of equal size, the RMSE between
the two runs is sqrt(2) times the RMSE of either run against that mean
response, and no model driven by the speed trace (quasi-static or forward)
can be expected to do better than that on one run. It is an estimate, not a
strict bound: a replay follows each run's own measured speed, so scatter that
comes from the drivers' speed differences is open to it. It is the floor against
which a calibrated model's RMSE is judged (docs/diagnosis.md, "Real data").
"""

from __future__ import annotations

import math

import numpy as np

from ems.errors import EmsInputError


def align_repeat(speed_mps, length: int, min_offset: int | None = None) -> tuple[int, float]:
    """Where the first ``length`` samples of a speed trace repeat later in it.

    Parameters
    ----------
    speed_mps : array_like
        Speed trace [m/s] at a fixed sample time, holding the cycle twice.
    length : int
        Samples of one run of the cycle.
    min_offset : int, optional
        Earliest start of the repeat (default ``length // 2``).

    Returns
    -------
    offset : int
        Sample index where the repeat starts (least squared speed difference).
    speed_rms_difference_mps : float
        RMS speed difference [m/s] of the two aligned runs (the drivers' scatter).
    """
    v = np.asarray(speed_mps, dtype=float)
    if not 2 <= length <= v.size // 2 or not np.all(np.isfinite(v)):
        raise EmsInputError(f"a repeat of {length} samples needs a finite trace of at least "
                            f"{2 * length} samples, got {v.size}", parameter="length")
    start = length // 2 if min_offset is None else int(min_offset)
    first = v[:length]
    costs = [float(np.sum((first - v[k:k + length]) ** 2))
             for k in range(start, v.size - length + 1)]
    if not costs:
        raise EmsInputError(f"no room for a repeat after sample {start}", parameter="min_offset")
    k = int(np.argmin(costs))
    return start + k, math.sqrt(costs[k] / length)


def retest_floor(first, second) -> dict:
    """RMSE between two runs of one cycle, and the floor it sets for one run against a model.

    Parameters
    ----------
    first, second : array_like
        The same signal (e.g. fuel rate [g/s]) over two aligned runs, same length;
        NaN samples are left out.

    Returns
    -------
    dict
        ``samples``, ``retest_rmse`` (run against run, the signal's unit) and
        ``floor_rmse`` = ``retest_rmse / sqrt(2)``, the RMSE of either run against
        the car's mean response under independent, equal scatter.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise EmsInputError(f"the two runs have shapes {a.shape} and {b.shape}; align them "
                            "first (align_repeat)", parameter="second")
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 2:
        raise EmsInputError("fewer than two samples where both runs are finite",
                            parameter="second")
    rmse = float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2)))
    return {"samples": int(ok.sum()), "retest_rmse": rmse, "floor_rmse": rmse / math.sqrt(2)}
