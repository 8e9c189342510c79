"""Compiled 1-D and 2-D table interpolation (linear, with linear extrapolation).

Linear interpolation and extrapolation is what the QSS-Toolbox's Simulink
Lookup blocks do; the maps of ems follow it so that QSS maps give the same
numbers here.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def segment_in(x, a, lo, n):
    """Segment ``i`` (0 .. n - 2) of the grid ``a[lo:lo + n]`` where ``x`` falls, clamped.

    The ``*_in`` functions read a table inside a larger (packed) array by
    its start and length: no view is made, which in a compiled step loop
    costs more than the interpolation (each view is reference-counted).
    """
    if x <= a[lo]:
        return 0
    if x >= a[lo + n - 1]:
        return n - 2
    i, j = 0, n - 1
    while j - i > 1:
        mid = (i + j) >> 1
        if a[lo + mid] <= x:
            i = mid
        else:
            j = mid
    return i


@njit(cache=True, error_model="numpy", inline="always")
def _segment(x, grid):
    return segment_in(x, grid, 0, grid.size)


@njit(cache=True, error_model="numpy", inline="always")
def interp1_in(x, a, grid_lo, values_lo, n):
    """:func:`interp1` of the table at ``a[values_lo:]`` on the grid at ``a[grid_lo:]`` (n points)."""
    i = segment_in(x, a, grid_lo, n)
    g = grid_lo + i
    v = values_lo + i
    w = (x - a[g]) / (a[g + 1] - a[g])
    return a[v] + w * (a[v + 1] - a[v])


@njit(cache=True, error_model="numpy", inline="always")
def interp1(x, grid, values):
    """Linear interpolation of ``values`` on increasing ``grid`` at ``x``, extrapolating."""
    i = _segment(x, grid)
    w = (x - grid[i]) / (grid[i + 1] - grid[i])
    return values[i] + w * (values[i + 1] - values[i])


@njit(cache=True, error_model="numpy", inline="always")
def interp1_clamped_in(x, a, grid_lo, values_lo, n):
    """:func:`interp1_clamped` of the table at ``a[values_lo:]`` on the grid at ``a[grid_lo:]``."""
    if x <= a[grid_lo]:
        return a[values_lo]
    if x >= a[grid_lo + n - 1]:
        return a[values_lo + n - 1]
    return interp1_in(x, a, grid_lo, values_lo, n)


@njit(cache=True, error_model="numpy", inline="always")
def interp1_clamped(x, grid, values):
    """Linear interpolation that holds the end values outside the grid."""
    if x <= grid[0]:
        return values[0]
    if x >= grid[grid.size - 1]:
        return values[values.size - 1]
    return interp1(x, grid, values)


@njit(cache=True, error_model="numpy", inline="always")
def clamped_place_in(x, a, grid_lo, n):
    """:func:`clamped_place` on the grid at ``a[grid_lo:grid_lo + n]``."""
    if x <= a[grid_lo]:
        return -1, 0.0
    if x >= a[grid_lo + n - 1]:
        return n - 1, 0.0
    i = segment_in(x, a, grid_lo, n)
    g = grid_lo + i
    return i, (x - a[g]) / (a[g + 1] - a[g])


@njit(cache=True, error_model="numpy", inline="always")
def clamped_place(x, grid):
    """Where ``x`` falls on ``grid`` for :func:`interp1_clamped_at`: (segment, weight).

    Several tables on one grid (the genset's operating line) are then read
    with one search; segment -1 stands for below the grid, ``grid.size - 1``
    for above it.
    """
    return clamped_place_in(x, grid, 0, grid.size)


@njit(cache=True, error_model="numpy", inline="always")
def interp1_clamped_at_in(place, a, values_lo, n):
    """:func:`interp1_clamped_at` of the table at ``a[values_lo:values_lo + n]``."""
    i, w = place
    if i < 0:
        return a[values_lo]
    if i >= n - 1:
        return a[values_lo + n - 1]
    v = values_lo + i
    return a[v] + w * (a[v + 1] - a[v])


@njit(cache=True, error_model="numpy", inline="always")
def interp1_clamped_at(place, values):
    """:func:`interp1_clamped` at a :func:`clamped_place` (the same value, bit for bit)."""
    return interp1_clamped_at_in(place, values, 0, values.size)


@njit(cache=True, error_model="numpy", inline="always")
def interp2(x, y, xgrid, ygrid, table):
    """Bilinear interpolation of ``table[ix, iy]`` at (x, y), extrapolating linearly."""
    i = _segment(x, xgrid)
    j = _segment(y, ygrid)
    wx = (x - xgrid[i]) / (xgrid[i + 1] - xgrid[i])
    wy = (y - ygrid[j]) / (ygrid[j + 1] - ygrid[j])
    a = table[i, j] + wy * (table[i, j + 1] - table[i, j])
    b = table[i + 1, j] + wy * (table[i + 1, j + 1] - table[i + 1, j])
    return a + wx * (b - a)


@njit(cache=True, error_model="numpy", inline="always")
def _interp2_many(xs, ys, xgrid, ygrid, table, out):
    for k in range(xs.size):
        out[k] = interp2(xs[k], ys[k], xgrid, ygrid, table)


def interp2_array(x, y, xgrid, ygrid, table):
    """:func:`interp2` over arrays ``x`` and ``y`` (broadcast), returning an array."""
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    out = np.empty(x.size)
    _interp2_many(np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(),
                  np.asarray(xgrid, float), np.asarray(ygrid, float),
                  np.ascontiguousarray(table, dtype=float), out)
    return out.reshape(x.shape)
