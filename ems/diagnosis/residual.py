"""The battery-power residual of a replay against its measurement (:func:`power_residual`).

Its own module so that the candidate effects (:mod:`ems.diagnosis.candidates`,
whose start values read it) and their fitting (:mod:`ems.diagnosis.fitting`)
both use it without importing each other; ``ems.diagnosis.fitting.power_residual``
still works.
"""

from __future__ import annotations

import numpy as np

from ems.diagnosis.replay import NOMINAL, ReplayModel


def power_residual(model: ReplayModel):
    """Measured minus modelled battery power [W] per step (None without V and I or P), and t [s]."""
    t = model.data.time_s[1:]
    out = model.outputs(NOMINAL) if not hasattr(model, "_nominal_cache") else \
        model._nominal_cache
    tg, mk = model.targets, model.masks
    if "battery_power_w" in tg:
        r = np.where(mk["battery_power_w"], tg["battery_power_w"] - out["battery_power_w"], 0.0)
        return r, t
    if "battery_voltage_v" in tg and "battery_current_a" in tg:
        ok = mk["battery_voltage_v"] & mk["battery_current_a"]
        p_meas = tg["battery_voltage_v"] * tg["battery_current_a"]
        p_sim = out["battery_voltage_v"] * out["battery_current_a"]
        return np.where(ok, p_meas - p_sim, 0.0), t
    return None, t
