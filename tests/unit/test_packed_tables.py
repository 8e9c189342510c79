"""The plant step reads its tables inside the packed array (no views): the same numbers.

``ems.components.interpolation``'s ``*_in`` functions read a table by its
start and length inside a larger array, and ``plant_step`` uses them with
``battery_response`` (the scalar core of ``battery_step``) so that a compiled
loop makes no array view per step. These tests hold both against the array
forms on tables placed at an offset, bit for bit (the batched sweep and the
DP's forward pass must equal the one-by-one simulation to the last bit).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numba import njit

from ems import cycles
from ems.components.battery import BatteryParams, battery_step
from ems.components.interpolation import (clamped_place, clamped_place_in, interp1_clamped,
                                          interp1_clamped_at, interp1_clamped_at_in,
                                          interp1_clamped_in)
from ems.layout import (BATTERY_OUT_CURRENT, BATTERY_OUT_OCV, BATTERY_OUT_SOC, BATTERY_OUT_TEMP,
                        BATTERY_OUT_V_RC, BATTERY_OUT_VOLTAGE, CONTROL_MODE, CONTROL_POWER,
                        N_CONTROL, ApuMode)
from ems.powertrains import build_plant
from ems.powertrains.plant import (APU_POWER_RANGE, N_SIGNALS, N_STATE, S_IBATT, S_OCV, S_UBATT,
                                   SIGNALS, SOC, TEMP, V_RC, plant_step, plant_step_values)
from ems.presets import load_vehicle


@njit(cache=True)
def _both(xs, grid, values, pack, grid_lo, values_lo):
    out = np.empty((xs.size, 4))
    n = grid.size
    for k in range(xs.size):
        x = xs[k]
        out[k, 0] = interp1_clamped(x, grid, values)
        out[k, 1] = interp1_clamped_in(x, pack, grid_lo, values_lo, n)
        out[k, 2] = interp1_clamped_at(clamped_place(x, grid), values)
        out[k, 3] = interp1_clamped_at_in(clamped_place_in(x, pack, grid_lo, n), pack,
                                          values_lo, n)
    return out


def test_packed_interpolation_equals_array_interpolation_bit_for_bit():
    rng = np.random.default_rng(18)
    grid = np.cumsum(rng.uniform(0.01, 1.0, 37))          # non-uniform, increasing
    values = rng.normal(size=grid.size) * 1e3
    pack = np.concatenate([rng.normal(size=5), grid, rng.normal(size=3), values,
                           rng.normal(size=4)])
    grid_lo, values_lo = 5, 5 + grid.size + 3
    xs = np.concatenate([rng.uniform(grid[0] - 1, grid[-1] + 1, 500), grid,
                         [grid[0], grid[-1], np.nextafter(grid[0], -1), np.nextafter(grid[-1], 9)]])
    out = _both(xs, grid, values, pack, grid_lo, values_lo)
    assert out[:, 0].tobytes() == out[:, 1].tobytes()
    assert out[:, 2].tobytes() == out[:, 3].tobytes()
    # And they interpolate: np.interp holds the ends the same way (equal to round-off).
    np.testing.assert_allclose(out[:, 0], np.interp(xs, grid, values), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("level", ["rint", "thevenin", "thermal"])
def test_plant_step_battery_equals_battery_step(level):
    """The packed battery inside plant_step = battery_step on the battery's own arrays."""
    vehicle = load_vehicle("series_phev")
    soc_grid = np.linspace(0.0, 1.0, 11)
    battery = BatteryParams(level=level, capacity_ah=vehicle.battery.capacity_ah,
                            soc_grid=soc_grid, ocv_v=300.0 + 60.0 * soc_grid ** 0.7,
                            r_discharge_ohm=0.12 + 0.05 * (1 - soc_grid),
                            r_charge_ohm=0.10 + 0.04 * (1 - soc_grid), r1_ohm=0.03, c1_f=900.0,
                            resistance_temp_coefficient_per_k=0.02, soc_min=0.2, soc_max=0.9)
    vehicle = dataclasses.replace(vehicle, battery=battery)
    plant = build_plant(vehicle, cycles.load("NEDC"))
    arrays = battery.packed()
    u = np.zeros(N_CONTROL)
    sig = np.empty(N_SIGNALS)
    x_next = np.empty(N_STATE)
    out = np.empty(8)
    work = np.empty((2, 8))
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = np.zeros(N_STATE)
        x[SOC], x[V_RC], x[TEMP] = rng.uniform(0.0, 1.0), rng.uniform(-2.0, 2.0), rng.uniform(260, 320)
        p_bus = rng.uniform(-6e4, 6e4)
        code = plant_step(x, u, p_bus, 1.0, *plant.arrays, sig, x_next, work)
        bcode = battery_step(p_bus, x[SOC], x[V_RC], x[TEMP], 1.0, *arrays, out)
        assert code == bcode
        got = [x_next[SOC], x_next[V_RC], x_next[TEMP], sig[S_IBATT], sig[S_UBATT], sig[S_OCV]]
        want = [out[BATTERY_OUT_SOC], out[BATTERY_OUT_V_RC], out[BATTERY_OUT_TEMP],
                out[BATTERY_OUT_CURRENT], out[BATTERY_OUT_VOLTAGE], out[BATTERY_OUT_OCV]]
        assert np.array(got).tobytes() == np.array(want).tobytes()


@njit(cache=True)
def _values_row(x, u, p_bus, dt, pack, offs, shp, dc, x_next, work):
    code, values = plant_step_values(x, u, p_bus, dt, pack, offs, shp, dc, x_next, work)
    row = np.empty(len(values))
    for i in range(len(values)):
        row[i] = values[i]
    return code, row


def test_plant_step_values_are_the_signal_row():
    plant = build_plant(load_vehicle("series_phev"), cycles.load("NEDC"))
    sig = np.empty(N_SIGNALS)
    x_next = np.empty(N_STATE)
    x_next2 = np.empty(N_STATE)
    work = np.empty((2, 8))
    x = plant.initial_state(0.45)
    assert len(SIGNALS) == N_SIGNALS
    for power in (0.0, 5e3, 2e4, 1e9):                   # off, on the line, beyond its top
        u = np.zeros(N_CONTROL)
        if power > 0:
            u[CONTROL_MODE], u[CONTROL_POWER] = ApuMode.AT_POWER, power
        code = plant_step(x, u, 1.2e4, 1.0, *plant.arrays, sig, x_next, work)
        code2, row = _values_row(x, u, 1.2e4, 1.0, *plant.arrays, x_next2, work)
        assert code == code2
        assert sig.tobytes() == row.tobytes()
        assert x_next.tobytes() == x_next2.tobytes()
    assert code == APU_POWER_RANGE                        # the last power: beyond the line's top
