"""Data problems found before any fit: units, stuck sensors, the imposed input, the time base.

The reader (:mod:`ems.diagnosis.measured`) masks what it can judge sample by
sample (gaps, out-of-range values, spikes, frozen runs). The checks here
judge a whole column: a value that is physically possible sample by sample
can still be impossible as a signal (a city cycle logged in km/h under
``speed_mps`` reaches "25 m/s" at "5 m/s^2"; a fuel cell logged in kW under
``fc_power_w`` delivers "6 W").

Each finding is an :class:`~ems.diagnosis.measured.Issue`. Some are
*blocking* (:data:`BLOCKING`): the run cannot be compared with any model
until the user fixes the file, and :func:`ems.diagnosis.fitting.diagnose`
then names no physical cause (outcome ``data_problem``). The others are
resolved by the reader (the column masked and left out of the comparison)
and reported.

Rules (thresholds and why):

* ``units`` on the speed: a road vehicle above 70 m/s (252 km/h), or a
  trace whose 99th-percentile acceleration exceeds 4.5 m/s^2 (beyond the
  grip of road tyres, about 0.45 g sustained), is speed in km/h (or mph)
  under ``speed_mps``; blocking (everything is driven by the speed).
* ``units`` on a power (``*_power_w``, ``*_command_w``): its 99th
  percentile of |P| below :data:`KW_SUSPECT_W` while the signal is not
  constant, or (battery) |P| about 1/1000 of the measured V x I: kilowatts
  under a watt column. Blocking on the imposed input; a compared column is
  masked (it would otherwise be "explained" by a physical effect).
* ``units`` on the SOC (values in (1, 100]: percent) and on temperatures
  (values above 200 under ``*_temp_c``: kelvin): the reader's range check
  already masks them; reported here with the likely cause.
* ``stuck``: a compared signal with a single value over the whole run
  while the vehicle moves (a frozen or disconnected sensor): masked.
* ``impose_empty``: the imposed input wholly or mostly (> 50 %) unusable:
  an error (:class:`~ems.errors.EmsInputError`), since the model would be
  driven by an invented input.
"""

from __future__ import annotations

import numpy as np

from ems.diagnosis.issue import Issue
from ems.errors import EmsInputError

#: The columns that may drive the APU (header ``impose``; ``none`` drives nothing).
IMPOSE_COLUMNS = ("fc_power_w", "apu_power_w", "fc_command_w", "apu_command_w")
#: Issue kinds that forbid naming a physical cause until the file is fixed.
BLOCKING = ("units_speed", "units_imposed")
#: Fastest plausible road vehicle [m/s] and plausible acceleration (99th percentile) [m/s^2].
MAX_SPEED_MPS = 70.0
MAX_ACCEL_P99_MPS2 = 4.5
#: A watt column whose 99th percentile of |P| stays below this is suspected to be in kW [W].
KW_SUSPECT_W = 150.0
#: Imposed input: largest unusable share before it is an error [-].
IMPOSE_MAX_UNUSABLE = 0.5
#: Signals checked for being constant over the whole run (sensors of moving quantities).
STUCK_CONSTANT = ("battery_voltage_v", "battery_current_a", "battery_power_w", "soc",
                  "fc_power_w", "fc_current_a", "fc_voltage_v", "h2_rate_gps",
                  "fuel_rate_gps", "apu_power_w")


def check_impose_name(name: str | None, *, source: str = "<text>") -> None:
    """Refuse an ``impose`` column that is not one of :data:`IMPOSE_COLUMNS` (or 'none')."""
    if name is None or name.lower() == "none" or name in IMPOSE_COLUMNS:
        return
    raise EmsInputError(f"impose: '{name}' cannot drive the model; allowed: "
                        f"{', '.join(IMPOSE_COLUMNS)} or none", source=source,
                        parameter="impose")


def parse_sample_time(meta: dict, *, source: str = "<text>") -> float | None:
    """The header's ``sample_time_s`` [s] (None when absent); <= 0 or not a number is an error."""
    text = meta.get("sample_time_s")
    if text is None or str(text).strip() == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise EmsInputError(f"sample_time_s must be a number of seconds, got {text!r}",
                            source=source, parameter="sample_time_s") from None
    if not (np.isfinite(value) and value > 0):
        raise EmsInputError(f"sample_time_s must be > 0, got {text}", source=source,
                            parameter="sample_time_s")
    return value


def _issue(kind, column, count, first_time_s, message):
    return Issue(kind, column, int(count), float(first_time_s), message)


def speed_units(time_s, speed_mps, column: str = "speed_mps") -> list:
    """A speed trace that cannot be m/s (km/h or mph logged under ``speed_mps``)."""
    if column != "speed_mps" or speed_mps.size < 3:
        return []
    vmax = float(np.max(speed_mps))
    dt = np.diff(time_s)
    acc = np.abs(np.diff(speed_mps)) / np.where(dt > 0, dt, np.inf)
    moving = acc[speed_mps[1:] > 0.5]
    a99 = float(np.percentile(moving, 99)) if moving.size > 20 else 0.0
    if vmax > MAX_SPEED_MPS or a99 > MAX_ACCEL_P99_MPS2:
        return [_issue("units_speed", column, speed_mps.size, 0.0,
                       f"speed_mps reaches {vmax:.1f} m/s ({3.6 * vmax:.0f} km/h) with a 99th-"
                       f"percentile acceleration of {a99:.1f} m/s^2: not a road vehicle in m/s; "
                       f"the column is probably km/h (rename it speed_kmh) or mph. No cause is "
                       f"named until it is fixed")]
    return []


def power_units(data) -> list:
    """Watt columns whose values are those of kilowatts."""
    out = []
    imposed = data.impose
    sig = data.signals
    for name, x in sig.items():
        if not (name.endswith("_power_w") or name.endswith("_command_w")):
            continue
        ok = data.valid[name] if name != imposed else np.isfinite(x)
        if ok.sum() < 20:
            continue
        values = np.abs(x[ok])
        p99 = float(np.percentile(values, 99))
        suspect = 0.0 < p99 < KW_SUSPECT_W and np.ptp(values) > 0
        if name == "battery_power_w" and "battery_voltage_v" in sig and \
                "battery_current_a" in sig:
            both = ok & data.valid["battery_voltage_v"] & data.valid["battery_current_a"]
            vi = np.abs(sig["battery_voltage_v"][both] * sig["battery_current_a"][both])
            if both.sum() > 20 and np.median(vi) > 0:
                ratio = float(np.median(np.abs(x[both])) / np.median(vi))
                suspect = 3e-4 < ratio < 3e-3
        if not suspect:
            continue
        kind = "units_imposed" if name == imposed else "units_power"
        what = ("it drives the model, so no cause is named until it is fixed" if
                kind == "units_imposed" else "masked and left out of the comparison")
        out.append(_issue(kind, name, int(ok.sum()), 0.0,
                          f"{name} stays below {p99:.3g} (99th percentile of |value|): watts "
                          f"that small cannot be this signal; it is probably logged in kW "
                          f"(multiply by 1000); {what}"))
    return out


def scale_units(data, raw_range: dict) -> list:
    """SOC in percent, temperatures in kelvin (the reader masked them as out of range).

    ``raw_range``: column -> (min, max) of the values as logged.
    """
    out = []
    for issue in data.issues:
        if issue.kind != "broken_sensor":
            continue
        raw = raw_range.get(issue.column)
        if raw is None:
            continue
        lo, hi = raw
        if issue.column == "soc" and 1.0 < hi <= 100.0:
            out.append(_issue("units_soc", "soc", issue.count, 0.0,
                              f"soc reaches {hi:g}: percent, not a fraction (divide by 100)"))
        if issue.column.endswith("_temp_c") and lo > 200.0:
            out.append(_issue("units_temperature", issue.column, issue.count, 0.0,
                              f"{issue.column} is about {lo:.0f}-{hi:.0f}: kelvin, not degC "
                              "(subtract 273.15)"))
    return out


def stuck_constant(data) -> list:
    """Signals with one value over the whole run while the vehicle moves."""
    if data.speed_mps.size < 60 or np.ptp(data.speed_mps) < 1.0:
        return []
    out = []
    for name in STUCK_CONSTANT:
        if name not in data.signals or name == data.impose:
            continue
        ok = data.valid[name]
        if ok.sum() < 60:
            continue
        x = data.signals[name][ok]
        if np.ptp(x) == 0.0:
            out.append(_issue("stuck", name, int(ok.sum()), 0.0,
                              f"{name} reads {x[0]:g} over the whole run while the vehicle "
                              "moves: a frozen or disconnected sensor; masked"))
    return out


def impose_usable(data) -> None:
    """Raise when the imposed input is wholly or mostly unusable (the model would be
    driven by an invented input)."""
    name = data.impose
    if name is None:
        return
    ok = data.valid.get(name)
    if ok is None:
        return
    unusable = 1.0 - float(np.mean(ok))
    if unusable > IMPOSE_MAX_UNUSABLE:
        raise EmsInputError(f"the imposed input {name} is {100 * unusable:.0f} % empty or "
                            f"unusable (more than {100 * IMPOSE_MAX_UNUSABLE:.0f} %): the model "
                            "cannot be driven by it; impose another column or 'none'",
                            source=data.source, column=name, parameter="impose")


def run_checks(data, *, speed_column: str = "speed_mps", raw_range: dict | None = None) -> list:
    """Every whole-column check on a read run; masks what it resolves, returns new issues.

    Called by the reader after resampling (and safe to call again: an issue
    already reported is not repeated).

    Parameters
    ----------
    speed_column : str
        The speed column as logged (``speed_mps`` or ``speed_kmh``).
    raw_range : dict, optional
        Column -> (min, max) as logged, before the range check masked anything.
    """
    found = (speed_units(data.time_s, data.speed_mps, speed_column)
             + power_units(data) + scale_units(data, raw_range or {}) + stuck_constant(data))
    have = {(i.kind, i.column) for i in data.issues}
    new = []
    for issue in found:
        if (issue.kind, issue.column) in have:
            continue
        if issue.kind in ("units_power", "stuck") and issue.column in data.valid:
            data.valid[issue.column][:] = False
            data.signals[issue.column][:] = np.nan
        data.issues.append(issue)
        new.append(issue)
    return new


def blocking_issues(data) -> list:
    """The issues of ``data`` that forbid naming a physical cause."""
    return [i for i in data.issues if i.kind in BLOCKING]
