"""Ageing in the convex bound: an under-estimate of the ageing law, so the bound stays below
the ageing DP's objective."""

from __future__ import annotations

import numpy as np
import pytest

from ems.ageing import battery_life_rate_hull
from ems.components.ageing import SeverityParams, battery_step_life_fraction
from ems.ageing import AgeingParams
from ems.convex import solve_convex
from ems.dp import solve
from ems.objective import objective_kg
from ems.presets import load_vehicle

PHEV = load_vehicle("series_phev")


@pytest.mark.parametrize("params", [AgeingParams(), AgeingParams(battery=SeverityParams(
    soc_points=(0.2, 0.8), soc_factors=(0.7, 1.6)))])
def test_hull_lies_under_the_law_and_rises(params):
    """At 20 000 random currents and SOCs: max(pieces, 0) <= the life rate (any SOC: the
    hull is at the least SOC factor), and the envelope is nondecreasing in |I|."""
    b = PHEV.battery
    a, c = battery_life_rate_hull(b, params)
    rng = np.random.default_rng(0)
    i = rng.uniform(0, max(b.max_discharge_current_a, b.max_charge_current_a), 20000)
    soc = rng.uniform(b.soc_min, b.soc_max, i.size)
    law = battery_step_life_fraction(i, soc, b.ambient_temp_k, 1.0, b.capacity_ah,
                                     params.battery)
    envelope = np.maximum(np.max(a[:, None] * i[None, :] + c[:, None], axis=0), 0.0)
    assert np.all(envelope <= law * (1 + 1e-12))
    assert np.all(np.diff(a) >= 0) and a[0] >= 0
    # Not vacuous: at the nominal SOC from 2C on, where the law is convex, the envelope is
    # the law within 0.1 % (below 2C the law is concave, B falling from C/2 to 2C: the
    # envelope drops to 83 % of it at 1C, docs/ageing.md).
    at = i > 2.0 * b.capacity_ah
    neutral = battery_step_life_fraction(i[at], 0.5, b.ambient_temp_k, 1.0, b.capacity_ah)
    if params == AgeingParams():
        assert np.all(envelope[at] >= 0.999 * neutral)


def test_convex_bound_with_ageing_is_below_the_ageing_dp():
    """ECE-15 at w = 10: the convex optimum of fuel + w x ageing is a lower bound of the
    DP's (re-simulated) objective, and it prices some ageing (above its own fuel)."""
    w = 10.0
    sol = solve_convex(PHEV, "ECE15", ageing_weight=w)
    assert sol.optimal
    dp = solve(PHEV, "ECE15", ageing_weight=w)
    assert sol.fuel_kg + sol.ageing_kg <= objective_kg(dp.result.kpis, PHEV, w)
    assert sol.ageing_kg > 0.0
    assert solve_convex(PHEV, "ECE15").ageing_kg == 0.0
