"""Error metrics of model against measurement, as the field reports them (seed 001).

Per signal: RMSE, bias (model minus measurement), largest error; for powers
and flows the end-of-cycle energy (or mass) error in percent; for SOC the
final SOC error; and the steady-state error, the mean error over the
longest window in which the measured signal is steady (seed 001 reports
the fuel-cell current and voltage that way). :func:`residual_correlates`
says what an unexplained residual goes with.
"""

from __future__ import annotations

import numpy as np

#: Signals whose time integral is an energy or a mass: name -> (integral name, unit).
INTEGRALS = {
    "battery_power_w": ("battery_energy", "j"), "fc_power_w": ("fuel_cell_energy", "j"),
    "apu_power_w": ("apu_energy", "j"), "aux_power_w": ("auxiliary_energy", "j"),
    "battery_current_a": ("battery_charge", "c"), "fc_current_a": ("stack_charge", "c"),
    "h2_rate_gps": ("hydrogen_mass", "g"), "fuel_rate_gps": ("fuel_mass", "g"),
}
STEADY_MIN_SAMPLES = 20
STEADY_TOLERANCE = 0.02


def signal_metrics(name, measured, model, mask, dt_s) -> dict:
    """Metrics of one signal over the samples in ``mask`` (units in the keys' suffixes)."""
    m = mask & np.isfinite(measured) & np.isfinite(model)
    out = {"signal": name, "samples": int(m.sum())}
    if not m.any():
        return out
    err = model[m] - measured[m]
    out["rmse"] = float(np.sqrt(np.mean(err ** 2)))
    out["bias"] = float(np.mean(err))
    out["max_abs_error"] = float(np.max(np.abs(err)))
    spread = float(np.std(measured[m]))
    out["nrmse_percent"] = 100 * out["rmse"] / spread if spread > 0 else float("nan")
    if name in INTEGRALS:
        label, unit = INTEGRALS[name]
        e_meas = float(np.sum(measured[m] * dt_s[m]))
        e_model = float(np.sum(model[m] * dt_s[m]))
        out[f"{label}_measured_{unit}"] = e_meas
        out[f"{label}_model_{unit}"] = e_model
        out["end_of_cycle_error_percent"] = (100 * (e_model - e_meas) / abs(e_meas)
                                             if abs(e_meas) > 0 else float("nan"))
    if name in ("h2_mass_g", "fuel_mass_g"):
        last = np.flatnonzero(m)[-1]
        out["end_of_cycle_error_percent"] = (100 * (model[last] - measured[last])
                                             / abs(measured[last]) if measured[last] else
                                             float("nan"))
    if name == "soc":
        last = np.flatnonzero(m)[-1]
        out["final_soc_error"] = float(model[last] - measured[last])
    window = steady_window(measured, m)
    if window is not None:
        a, b = window
        out["steady_window_steps"] = [int(a), int(b)]
        level = float(np.mean(measured[a:b][m[a:b]]))
        steady_err = float(np.mean(model[a:b][m[a:b]] - measured[a:b][m[a:b]]))
        out["steady_state_error"] = steady_err
        out["steady_state_error_percent"] = 100 * steady_err / abs(level) if level else \
            float("nan")
    return out


def steady_window(measured, mask, min_samples: int = STEADY_MIN_SAMPLES,
                  tolerance: float = STEADY_TOLERANCE):
    """(start, stop) of the longest run where the signal stays within ``tolerance`` of its range.

    Returns None when no run is at least ``min_samples`` long (or the signal
    never moves: then every window is "steady" and none is informative).
    """
    x = np.where(mask, measured, np.nan)
    finite = x[np.isfinite(x)]
    if finite.size < min_samples or np.ptp(finite) == 0:
        return None
    band = tolerance * np.ptp(finite)
    best, start = None, 0
    lo = hi = x[0]
    for k in range(x.size):
        v = x[k]
        if not np.isfinite(v):
            start, lo, hi = k + 1, np.inf, -np.inf
            continue
        lo, hi = min(lo, v), max(hi, v)
        while hi - lo > band and start < k:
            start += 1
            seg = x[start:k + 1]
            lo, hi = np.nanmin(seg), np.nanmax(seg)
        if k + 1 - start >= min_samples and (best is None or k + 1 - start > best[1] - best[0]):
            best = (start, k + 1)
    return best


def all_metrics(model, outputs: dict, samples: np.ndarray) -> list[dict]:
    """:func:`signal_metrics` of every compared signal of a replay model."""
    dt = np.diff(model.data.time_s)
    return [signal_metrics(name, model.targets[name], outputs[name],
                           model.masks[name] & samples, dt) for name in model.compared]


def regressors(model, outputs: dict) -> dict:
    """Candidate explanatory variables per step (speed, acceleration, power sign, ...)."""
    d = model.data
    t = d.time_s[1:]
    v = 0.5 * (d.speed_mps[1:] + d.speed_mps[:-1])
    a = np.diff(d.speed_mps) / np.diff(d.time_s)
    out = {"time_s": t, "speed_mps": v, "acceleration_mps2": a}
    tg = model.targets
    if "battery_current_a" in tg:
        out["battery_current_a"] = tg["battery_current_a"]
        out["power_sign"] = np.sign(tg["battery_current_a"])
    elif "battery_power_w" in tg:
        out["power_sign"] = np.sign(tg["battery_power_w"])
    if "soc" in tg:
        out["soc"] = tg["soc"]
    for name in ("battery_temp_c", "ambient_temp_c"):
        if name in d.signals and d.valid[name].any():
            x = d.signals[name]
            out[name] = 0.5 * (x[1:] + x[:-1])
    return out


def residual_correlates(model, outputs: dict, samples: np.ndarray, top: int = 3) -> dict:
    """For each compared signal, the regressors its residual correlates with most (Pearson r)."""
    regs = regressors(model, outputs)
    result = {}
    for name in model.compared:
        m = model.masks[name] & samples
        r = outputs[name] - model.targets[name]
        rows = []
        for reg, x in regs.items():
            ok = m & np.isfinite(x)
            if ok.sum() < 10 or np.std(x[ok]) == 0 or np.std(r[ok]) == 0:
                continue
            rows.append((reg, float(np.corrcoef(r[ok], x[ok])[0, 1])))
        rows.sort(key=lambda p: -abs(p[1]))
        result[name] = [{"regressor": reg, "pearson_r": c} for reg, c in rows[:top]]
    return result
